//! The renderer's fixed state, built once: bind group layouts ordered by how often they
//! change (camera per frame = 0, draw per asset primitive = 1, material = 2), the shaded
//! pipelines (lit, toon, flat; single- and double-sided) and the toon outline pipeline for
//! each sample count, the white and warp-ramp textures, and the base-colour sampler.

use std::sync::Arc;

use crate::gpu_asset::texture_rgba;
use crate::{Gpu, RenderError, shaders};

use super::{COLOR, DEPTH, Renderer, SAMPLE_COUNTS};

/// The pipelines of one sample count.
#[derive(Debug)]
pub(super) struct Pipelines {
    /// Lit, toon, flat; each [single-sided (back faces culled), double-sided].
    pub(super) shaded: [[wgpu::RenderPipeline; 2]; 3],
    /// The toon outline (front faces culled).
    pub(super) outline: wgpu::RenderPipeline,
}

/// The bind group layouts, in group order.
struct Layouts {
    camera: wgpu::BindGroupLayout,
    draw: wgpu::BindGroupLayout,
    material: wgpu::BindGroupLayout,
}

/// What every pipeline shares: its layout, the skinned vertex stage and the vertex buffers.
struct PipelineParts<'a> {
    device: &'a wgpu::Device,
    layout: wgpu::PipelineLayout,
    vert: wgpu::ShaderModule,
    buffers: [Option<wgpu::VertexBufferLayout<'static>>; 7],
}

impl Renderer {
    /// The renderer's stages built in order: layouts, pipelines, shared textures.
    pub(super) fn build(gpu: Arc<Gpu>) -> Result<Self, RenderError> {
        let device = &gpu.device;
        // Bind group layouts.
        let layouts = Layouts::new(device);
        // Every pipeline of every sample count.
        let pipelines = all_pipelines(device, &layouts)?;
        // The textures and sampler materials bind.
        let white = texture_rgba(device, &gpu.queue, "white", 1, 1, &[255; 4]);
        let warp = texture_rgba(device, &gpu.queue, "warp", 256, 1, &warp_ramp());
        let sampler = device.create_sampler(&wgpu::SamplerDescriptor {
            label: Some("base colour"),
            address_mode_u: wgpu::AddressMode::Repeat,
            address_mode_v: wgpu::AddressMode::Repeat,
            mag_filter: wgpu::FilterMode::Linear,
            min_filter: wgpu::FilterMode::Linear,
            ..Default::default()
        });
        Ok(Self {
            gpu,
            camera_layout: layouts.camera,
            draw_layout: layouts.draw,
            material_layout: layouts.material,
            pipelines,
            white,
            warp,
            sampler,
            assets: Vec::new(),
        })
    }
}

impl Layouts {
    /// Camera (a uniform both stages read), draw (the draw uniform, palettes, dual
    /// quaternions, active morphs, position and normal deltas) and material (uniform, base
    /// texture, sampler, warp ramp).
    fn new(device: &wgpu::Device) -> Self {
        let vs_fs = wgpu::ShaderStages::VERTEX | wgpu::ShaderStages::FRAGMENT;
        let vs = wgpu::ShaderStages::VERTEX;
        let fs = wgpu::ShaderStages::FRAGMENT;
        let camera = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("camera"),
            entries: &[entry(0, vs_fs, uniform())],
        });
        let draw = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("draw"),
            entries: &[
                entry(0, vs, uniform()),
                entry(1, vs, storage(true)),
                entry(2, vs, storage(true)),
                entry(3, vs, storage(true)),
                entry(4, vs, storage(true)),
                entry(5, vs, storage(true)),
            ],
        });
        let material = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("material"),
            entries: &[
                entry(0, fs, uniform()),
                entry(1, fs, texture()),
                entry(
                    2,
                    fs,
                    wgpu::BindingType::Sampler(wgpu::SamplerBindingType::Filtering),
                ),
                entry(3, fs, texture()),
            ],
        });
        Self {
            camera,
            draw,
            material,
        }
    }
}

/// The pipelines of each of [`SAMPLE_COUNTS`], every shader stage validated with naga first.
fn all_pipelines(device: &wgpu::Device, layouts: &Layouts) -> Result<[Pipelines; 2], RenderError> {
    let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some("skinned"),
        bind_group_layouts: &[
            Some(&layouts.camera),
            Some(&layouts.draw),
            Some(&layouts.material),
        ],
        immediate_size: 0,
    });
    let parts = PipelineParts {
        device,
        layout,
        vert: module(device, "skinned.vert.wgsl")?,
        buffers: vertex_layouts(),
    };
    let lit_fs = module(device, "lit.frag.wgsl")?;
    let toon_fs = module(device, "toon.frag.wgsl")?;
    let flat_fs = module(device, "flat.frag.wgsl")?;
    // glTF: back faces are culled unless the material is double-sided.
    Ok(SAMPLE_COUNTS.map(|n| {
        let sides = |fs_module, fs_entry| {
            [
                parts.pipeline(n, "vs_main", fs_module, fs_entry, Some(wgpu::Face::Back)),
                parts.pipeline(n, "vs_main", fs_module, fs_entry, None),
            ]
        };
        Pipelines {
            shaded: [
                sides(&lit_fs, "fs_lit"),
                sides(&toon_fs, "fs_toon"),
                sides(&flat_fs, "fs_flat"),
            ],
            outline: parts.pipeline(
                n,
                "vs_outline",
                &toon_fs,
                "fs_outline",
                Some(wgpu::Face::Front),
            ),
        }
    }))
}

impl PipelineParts<'_> {
    /// One pipeline: vertex entry `vs_entry` of the skinned stage, fragment entry `fs_entry`
    /// of `fs_module`, depth-tested, `samples` samples, culling `cull`.
    fn pipeline(
        &self,
        samples: u32,
        vs_entry: &str,
        fs_module: &wgpu::ShaderModule,
        fs_entry: &str,
        cull: Option<wgpu::Face>,
    ) -> wgpu::RenderPipeline {
        self.device
            .create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some(fs_entry),
                layout: Some(&self.layout),
                vertex: wgpu::VertexState {
                    module: &self.vert,
                    entry_point: Some(vs_entry),
                    compilation_options: Default::default(),
                    buffers: &self.buffers,
                },
                primitive: wgpu::PrimitiveState {
                    cull_mode: cull,
                    ..Default::default()
                },
                depth_stencil: Some(wgpu::DepthStencilState {
                    format: DEPTH,
                    depth_write_enabled: Some(true),
                    depth_compare: Some(wgpu::CompareFunction::Less),
                    stencil: Default::default(),
                    bias: Default::default(),
                }),
                multisample: wgpu::MultisampleState {
                    count: samples,
                    ..Default::default()
                },
                fragment: Some(wgpu::FragmentState {
                    module: fs_module,
                    entry_point: Some(fs_entry),
                    compilation_options: Default::default(),
                    targets: &[Some(wgpu::ColorTargetState {
                        format: COLOR,
                        blend: None,
                        write_mask: wgpu::ColorWrites::ALL,
                    })],
                }),
                multiview_mask: None,
                cache: None,
            })
    }
}

fn module(device: &wgpu::Device, file: &str) -> Result<wgpu::ShaderModule, RenderError> {
    shaders::validate(file)?;
    let source = shaders::source(file)?;
    Ok(device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some(file),
        source: wgpu::ShaderSource::Wgsl(source.into()),
    }))
}

fn entry(
    binding: u32,
    visibility: wgpu::ShaderStages,
    ty: wgpu::BindingType,
) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility,
        ty,
        count: None,
    }
}

fn uniform() -> wgpu::BindingType {
    wgpu::BindingType::Buffer {
        ty: wgpu::BufferBindingType::Uniform,
        has_dynamic_offset: false,
        min_binding_size: None,
    }
}

fn storage(read_only: bool) -> wgpu::BindingType {
    wgpu::BindingType::Buffer {
        ty: wgpu::BufferBindingType::Storage { read_only },
        has_dynamic_offset: false,
        min_binding_size: None,
    }
}

fn texture() -> wgpu::BindingType {
    wgpu::BindingType::Texture {
        sample_type: wgpu::TextureSampleType::Float { filterable: true },
        view_dimension: wgpu::TextureViewDimension::D2,
        multisampled: false,
    }
}

/// The toon warp ramp: cool and dark in shadow, a soft terminator, warm in the light.
fn warp_ramp() -> Vec<u8> {
    (0..256)
        .flat_map(|i| {
            let t = i as f32 / 255.0;
            let s = ((t - 0.35) / 0.3).clamp(0.0, 1.0);
            let s = s * s * (3.0 - 2.0 * s);
            let dark = [0.22, 0.2, 0.32];
            let lit = [1.0, 0.96, 0.9];
            let c: Vec<u8> = (0..3)
                .map(|k| {
                    let linear: f32 = dark[k] + (lit[k] - dark[k]) * s;
                    (linear.powf(1.0 / 2.2) * 255.0).round() as u8
                })
                .collect();
            [c[0], c[1], c[2], 255]
        })
        .collect()
}

fn vertex_layouts() -> [Option<wgpu::VertexBufferLayout<'static>>; 7] {
    const ATTRS: [[wgpu::VertexAttribute; 1]; 7] = [
        wgpu::vertex_attr_array![0 => Float32x3],
        wgpu::vertex_attr_array![1 => Float32x3],
        wgpu::vertex_attr_array![2 => Float32x2],
        wgpu::vertex_attr_array![3 => Uint32x4],
        wgpu::vertex_attr_array![4 => Float32x4],
        wgpu::vertex_attr_array![5 => Uint32x4],
        wgpu::vertex_attr_array![6 => Float32x4],
    ];
    const STRIDES: [u64; 7] = [12, 12, 8, 16, 16, 16, 16];
    std::array::from_fn(|i| {
        Some(wgpu::VertexBufferLayout {
            array_stride: STRIDES[i],
            step_mode: wgpu::VertexStepMode::Vertex,
            attributes: &ATTRS[i],
        })
    })
}
