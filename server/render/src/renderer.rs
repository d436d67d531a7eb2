//! The headless renderer: assets uploaded once, then frames of many characters drawn into
//! an offscreen target (4× MSAA) and read back as RGBA8. Characters that share an asset are
//! drawn instanced: one draw per primitive, instance i reading palette i.

use std::sync::Arc;

use rigstream_anim::glam::{Affine3A, Mat4, Vec3};
use rigstream_anim::{DualQuat, dual_quat_palette, skinning_palette};
use rigstream_assets::Asset;
use wgpu::util::DeviceExt;

use crate::gpu_asset::{GpuAsset, Shared, material_bind_group, material_bytes, texture_rgba};
use crate::{Camera, Gpu, Image, RenderError, shaders};

/// The largest image side a render may ask for.
pub const MAX_IMAGE_SIDE: u32 = 4096;
/// The most character instances in one frame.
pub const MAX_INSTANCES: usize = 4096;
/// Sample counts: [`Frame::msaa`] picks 4, else 1.
const SAMPLE_COUNTS: [u32; 2] = [1, 4];
const COLOR: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8UnormSrgb;
const DEPTH: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;

/// How surfaces are shaded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Shading {
    /// glTF base colour (factor × texture), Lambert + ambient.
    #[default]
    Lit,
    /// Team Fortress 2-style illustrative shading: half-Lambert through a warp ramp, rim
    /// light, and outlines when [`Frame::outline`] is set.
    Toon,
    /// One flat unlit colour ([`Frame::flat_color`]): silhouettes.
    Flat,
}

impl Shading {
    /// Parses `lit`, `toon` or `flat`.
    pub fn from_name(s: &str) -> Option<Self> {
        match s {
            "lit" => Some(Self::Lit),
            "toon" => Some(Self::Toon),
            "flat" => Some(Self::Flat),
            _ => None,
        }
    }
}

/// How the vertex stage skins.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Skinning {
    /// Linear blend skinning.
    #[default]
    Linear,
    /// Dual quaternion skinning.
    DualQuaternion,
}

/// A handle to an uploaded asset.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct AssetHandle(pub usize);

/// One character to draw: its asset, every skeleton joint's scene-space matrix, and its
/// flat morph weights (the skeleton's morph slots; may be empty).
#[derive(Debug, Clone)]
pub struct Instance {
    /// The asset.
    pub asset: AssetHandle,
    /// Scene-space joint matrices, one per skeleton joint.
    pub joints: Vec<Affine3A>,
    /// Flat morph weights.
    pub morph_weights: Vec<f32>,
}

/// What to draw and how.
#[derive(Debug, Clone)]
pub struct Frame<'a> {
    /// Width in pixels (1..=[`MAX_IMAGE_SIDE`]).
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// The camera.
    pub camera: Camera,
    /// Shading.
    pub shading: Shading,
    /// Skinning method.
    pub skinning: Skinning,
    /// Toon outlines (toon shading only).
    pub outline: bool,
    /// 4× multisampling (smoother edges; about half the frame rate on lavapipe).
    pub msaa: bool,
    /// Clear colour (linear RGBA).
    pub background: [f32; 4],
    /// The colour of flat shading (linear RGBA).
    pub flat_color: [f32; 4],
    /// The characters.
    pub instances: &'a [Instance],
}

impl<'a> Frame<'a> {
    /// A lit, LBS-skinned frame with a grey background.
    pub fn new(width: u32, height: u32, camera: Camera, instances: &'a [Instance]) -> Self {
        Self {
            width,
            height,
            camera,
            shading: Shading::Lit,
            skinning: Skinning::Linear,
            outline: true,
            msaa: true,
            background: [0.18, 0.2, 0.24, 1.0],
            flat_color: [1.0; 4],
            instances,
        }
    }
}

/// The pipelines of one sample count.
#[derive(Debug)]
struct Pipelines {
    /// Lit, toon, flat; each [single-sided (back faces culled), double-sided].
    shaded: [[wgpu::RenderPipeline; 2]; 3],
    /// The toon outline (front faces culled).
    outline: wgpu::RenderPipeline,
}

/// The headless renderer.
#[derive(Debug)]
pub struct Renderer {
    gpu: Arc<Gpu>,
    camera_layout: wgpu::BindGroupLayout,
    draw_layout: wgpu::BindGroupLayout,
    material_layout: wgpu::BindGroupLayout,
    /// Per sample count of [`SAMPLE_COUNTS`].
    pipelines: [Pipelines; 2],
    white: wgpu::TextureView,
    warp: wgpu::TextureView,
    sampler: wgpu::Sampler,
    assets: Vec<GpuAsset>,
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

fn bytes_of(values: &[f32]) -> Vec<u8> {
    values.iter().flat_map(|f| f.to_le_bytes()).collect()
}

impl Renderer {
    /// Builds the pipelines on `gpu` (validating every stage with naga first).
    ///
    /// # Errors
    /// A shader's [`RenderError`], or [`RenderError::Gpu`] when the device refuses a pipeline.
    pub fn new(gpu: Arc<Gpu>) -> Result<Self, RenderError> {
        let g = gpu.clone();
        g.scoped(|| Self::build(gpu))
    }

    fn build(gpu: Arc<Gpu>) -> Result<Self, RenderError> {
        let device = &gpu.device;
        let vs_fs = wgpu::ShaderStages::VERTEX | wgpu::ShaderStages::FRAGMENT;
        let vs = wgpu::ShaderStages::VERTEX;
        let fs = wgpu::ShaderStages::FRAGMENT;
        let camera_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("camera"),
            entries: &[entry(0, vs_fs, uniform())],
        });
        let draw_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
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
        let material_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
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
        let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("skinned"),
            bind_group_layouts: &[
                Some(&camera_layout),
                Some(&draw_layout),
                Some(&material_layout),
            ],
            immediate_size: 0,
        });
        let vert = module(device, "skinned.vert.wgsl")?;
        let lit_fs = module(device, "lit.frag.wgsl")?;
        let toon_fs = module(device, "toon.frag.wgsl")?;
        let flat_fs = module(device, "flat.frag.wgsl")?;
        let buffers = vertex_layouts();
        let pipeline = |samples: u32,
                        vs_entry: &str,
                        fs_module: &wgpu::ShaderModule,
                        fs_entry: &str,
                        cull: Option<wgpu::Face>| {
            device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some(fs_entry),
                layout: Some(&layout),
                vertex: wgpu::VertexState {
                    module: &vert,
                    entry_point: Some(vs_entry),
                    compilation_options: Default::default(),
                    buffers: &buffers,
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
        };
        // glTF: back faces are culled unless the material is double-sided.
        let pipelines = SAMPLE_COUNTS.map(|n| {
            let sides = |fs_module, fs_entry| {
                [
                    pipeline(n, "vs_main", fs_module, fs_entry, Some(wgpu::Face::Back)),
                    pipeline(n, "vs_main", fs_module, fs_entry, None),
                ]
            };
            Pipelines {
                shaded: [
                    sides(&lit_fs, "fs_lit"),
                    sides(&toon_fs, "fs_toon"),
                    sides(&flat_fs, "fs_flat"),
                ],
                outline: pipeline(
                    n,
                    "vs_outline",
                    &toon_fs,
                    "fs_outline",
                    Some(wgpu::Face::Front),
                ),
            }
        });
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
            camera_layout,
            draw_layout,
            material_layout,
            pipelines,
            white,
            warp,
            sampler,
            assets: Vec::new(),
        })
    }

    /// The GPU this renderer draws on.
    pub fn gpu(&self) -> &Arc<Gpu> {
        &self.gpu
    }

    fn shared(&self) -> Shared<'_> {
        Shared {
            device: &self.gpu.device,
            queue: &self.gpu.queue,
            material_layout: &self.material_layout,
            white: &self.white,
            warp: &self.warp,
            sampler: &self.sampler,
            max_texture: self.gpu.limits.max_texture_dimension_2d,
        }
    }

    /// Uploads an asset's meshes, materials and textures (once; frames refer to the handle).
    ///
    /// # Errors
    /// [`RenderError::Texture`] for an image that does not decode, [`RenderError::Gpu`].
    pub fn upload(&mut self, asset: &Asset) -> Result<AssetHandle, RenderError> {
        let gpu = self.gpu.clone();
        let uploaded = gpu.scoped(|| GpuAsset::upload(&self.shared(), asset))?;
        self.assets.push(uploaded);
        Ok(AssetHandle(self.assets.len() - 1))
    }

    /// The bind-pose radius of an uploaded asset's meshes (what framing cameras use).
    pub fn asset_radius(&self, asset: AssetHandle) -> Option<f32> {
        self.assets.get(asset.0).map(|a| a.radius)
    }

    /// Draws a frame and reads it back.
    ///
    /// # Errors
    /// [`RenderError::BadRequest`] for a size, camera or instance the renderer cannot draw,
    /// [`RenderError::UnknownAsset`], [`RenderError::Gpu`].
    pub fn render(&self, frame: &Frame<'_>) -> Result<Image, RenderError> {
        self.check(frame)?;
        self.gpu.scoped(|| self.draw(frame))
    }

    fn check(&self, frame: &Frame<'_>) -> Result<(), RenderError> {
        let max = MAX_IMAGE_SIDE.min(self.gpu.limits.max_texture_dimension_2d);
        if frame.width == 0 || frame.height == 0 || frame.width > max || frame.height > max {
            return Err(RenderError::BadRequest(format!(
                "image size {}×{} must be 1..={max} on each side",
                frame.width, frame.height
            )));
        }
        frame.camera.validate()?;
        if frame.instances.len() > MAX_INSTANCES {
            return Err(RenderError::BadRequest(format!(
                "{} characters in one frame; at most {MAX_INSTANCES}",
                frame.instances.len()
            )));
        }
        for (i, inst) in frame.instances.iter().enumerate() {
            let a = self
                .assets
                .get(inst.asset.0)
                .ok_or(RenderError::UnknownAsset(inst.asset.0))?;
            if inst.joints.len() != a.joint_count {
                return Err(RenderError::BadRequest(format!(
                    "instance {i}: {} joint matrices for `{}`, which has {} joints",
                    inst.joints.len(),
                    a.name,
                    a.joint_count
                )));
            }
            if !inst.joints.iter().all(|m| m.is_finite())
                || !inst.morph_weights.iter().all(|w| w.is_finite())
            {
                return Err(RenderError::BadRequest(format!(
                    "instance {i}: joint matrices and morph weights must be finite"
                )));
            }
        }
        Ok(())
    }

    fn draw(&self, frame: &Frame<'_>) -> Result<Image, RenderError> {
        let device = &self.gpu.device;
        let queue = &self.gpu.queue;
        let aspect = frame.width as f32 / frame.height as f32;
        let view_proj = frame.camera.view_proj(aspect);
        let mut cam = view_proj.to_cols_array().to_vec();
        cam.extend(frame.camera.position.extend(1.0).to_array());
        let camera_buf = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("camera"),
            contents: &bytes_of(&cam),
            usage: wgpu::BufferUsages::UNIFORM,
        });
        let camera_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("camera"),
            layout: &self.camera_layout,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: camera_buf.as_entire_binding(),
            }],
        });
        // Per-frame material settings.
        let light = [
            -0.4f32,
            -0.8,
            -0.45,
            if frame.shading == Shading::Toon {
                0.08
            } else {
                0.25
            },
        ];
        let rim = [0.35f32, 4.0, 0.85, 0.0];
        let mut used = vec![false; self.assets.len()];
        for inst in frame.instances {
            used[inst.asset.0] = true;
        }
        for (a, _) in self.assets.iter().zip(&used).filter(|(_, u)| **u) {
            for m in &a.materials {
                queue.write_buffer(&m.uniform, 0, &material_bytes(m.base_color, light, rim));
            }
        }
        let flat_uniform = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("flat colour"),
            contents: &material_bytes(frame.flat_color, light, rim),
            usage: wgpu::BufferUsages::UNIFORM,
        });
        let flat_group = material_bind_group(&self.shared(), &flat_uniform, &self.white);
        // Draw groups: (asset, primitive) with every instance of that asset.
        let draws = self.draw_groups(frame)?;
        // Targets.
        let size = wgpu::Extent3d {
            width: frame.width,
            height: frame.height,
            depth_or_array_layers: 1,
        };
        let target = |format, samples, usage, label| {
            device.create_texture(&wgpu::TextureDescriptor {
                label: Some(label),
                size,
                mip_level_count: 1,
                sample_count: samples,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage,
                view_formats: &[],
            })
        };
        let samples = SAMPLE_COUNTS[usize::from(frame.msaa)];
        let set = &self.pipelines[usize::from(frame.msaa)];
        let msaa = target(
            COLOR,
            samples,
            wgpu::TextureUsages::RENDER_ATTACHMENT,
            "msaa",
        );
        let resolved = target(
            COLOR,
            1,
            wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
            "resolved",
        );
        let depth = target(
            DEPTH,
            samples,
            wgpu::TextureUsages::RENDER_ATTACHMENT,
            "depth",
        );
        let msaa_view = msaa.create_view(&Default::default());
        let resolved_view = resolved.create_view(&Default::default());
        let depth_view = depth.create_view(&Default::default());
        let mut encoder = device.create_command_encoder(&Default::default());
        {
            let [r, g, b, a] = frame.background.map(f64::from);
            let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("frame"),
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view: if samples > 1 {
                        &msaa_view
                    } else {
                        &resolved_view
                    },
                    depth_slice: None,
                    resolve_target: (samples > 1).then_some(&resolved_view),
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Clear(wgpu::Color { r, g, b, a }),
                        store: if samples > 1 {
                            wgpu::StoreOp::Discard
                        } else {
                            wgpu::StoreOp::Store
                        },
                    },
                })],
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &depth_view,
                    depth_ops: Some(wgpu::Operations {
                        load: wgpu::LoadOp::Clear(1.0),
                        store: wgpu::StoreOp::Discard,
                    }),
                    stencil_ops: None,
                }),
                ..Default::default()
            });
            pass.set_bind_group(0, &camera_group, &[]);
            let main = &set.shaded[match frame.shading {
                Shading::Lit => 0,
                Shading::Toon => 1,
                Shading::Flat => 2,
            }];
            let mut passes = vec![Some(main)];
            if frame.shading == Shading::Toon && frame.outline {
                passes.push(None);
            }
            for pipelines in passes {
                for d in &draws {
                    let asset = &self.assets[d.asset];
                    let mesh = &asset.meshes[d.mesh];
                    let double_sided = asset.materials[mesh.material].double_sided || d.mirrored;
                    pass.set_pipeline(match pipelines {
                        Some(p) => &p[usize::from(double_sided)],
                        None => &set.outline,
                    });
                    pass.set_bind_group(1, &d.group, &[]);
                    let material = if frame.shading == Shading::Flat {
                        &flat_group
                    } else {
                        &asset.materials[mesh.material].bind_group
                    };
                    pass.set_bind_group(2, material, &[]);
                    for (slot, b) in mesh.vertex_buffers.iter().enumerate() {
                        pass.set_vertex_buffer(slot as u32, b.slice(..));
                    }
                    match &mesh.index {
                        Some((ib, count)) => {
                            pass.set_index_buffer(ib.slice(..), wgpu::IndexFormat::Uint32);
                            pass.draw_indexed(0..*count, 0, 0..d.instances);
                        }
                        None => pass.draw(0..mesh.vertex_count, 0..d.instances),
                    }
                }
            }
        }
        let row = frame.width * 4;
        let padded =
            row.div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT) * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
        let readback = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size: padded as u64 * frame.height as u64,
            usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
            mapped_at_creation: false,
        });
        encoder.copy_texture_to_buffer(
            resolved.as_image_copy(),
            wgpu::TexelCopyBufferInfo {
                buffer: &readback,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(padded),
                    rows_per_image: Some(frame.height),
                },
            },
            size,
        );
        queue.submit([encoder.finish()]);
        let bytes = self.gpu.read_buffer(&readback)?;
        let mut rgba = Vec::with_capacity((row * frame.height) as usize);
        for y in 0..frame.height as usize {
            let start = y * padded as usize;
            rgba.extend_from_slice(&bytes[start..start + row as usize]);
        }
        Ok(Image {
            width: frame.width,
            height: frame.height,
            rgba,
        })
    }

    fn draw_groups(&self, frame: &Frame<'_>) -> Result<Vec<DrawGroup>, RenderError> {
        let device = &self.gpu.device;
        let mut out = Vec::new();
        let mut by_asset: Vec<Vec<&Instance>> = vec![Vec::new(); self.assets.len()];
        for inst in frame.instances {
            by_asset[inst.asset.0].push(inst);
        }
        let storage = wgpu::BufferUsages::STORAGE;
        let make = |label: &str, bytes: &[u8]| {
            let zeros = [0u8; 64];
            device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents: if bytes.is_empty() { &zeros } else { bytes },
                usage: storage,
            })
        };
        for (a, instances) in self.assets.iter().zip(&by_asset) {
            if instances.is_empty() {
                continue;
            }
            let ai = instances[0].asset.0;
            for (mi, mesh) in a.meshes.iter().enumerate() {
                let skin = mesh.skin.and_then(|s| a.skins.get(s));
                let joint_count = skin.map_or(1, |s| s.joints.len());
                let dqs = frame.skinning == Skinning::DualQuaternion && skin.is_some();
                let mut palette: Vec<f32> = Vec::new();
                let mut dual: Vec<f32> = Vec::new();
                let mut pal = vec![Affine3A::IDENTITY; joint_count];
                let mut dq = vec![DualQuat::IDENTITY; joint_count];
                for inst in instances {
                    match skin {
                        Some(s) if dqs => {
                            dual_quat_palette(s, &inst.joints, &mut dq)
                                .map_err(|e| RenderError::BadRequest(e.to_string()))?;
                            for d in &dq {
                                dual.extend(d.real.to_array());
                                dual.extend(d.dual.to_array());
                            }
                        }
                        Some(s) => {
                            skinning_palette(s, &inst.joints, &mut pal)
                                .map_err(|e| RenderError::BadRequest(e.to_string()))?;
                            for m in &pal {
                                palette.extend(Mat4::from(*m).to_cols_array());
                            }
                        }
                        None => palette
                            .extend(Mat4::from(inst.joints[mesh.joint as usize]).to_cols_array()),
                    }
                }
                // Active morph targets: only non-zero weights, padded to the longest list.
                let mut active: Vec<Vec<(u32, f32)>> = Vec::with_capacity(instances.len());
                if let (Some(slot), Some((_, _, targets))) = (mesh.morph_slot, &mesh.morph) {
                    let (offset, len) = a.morph_slots.get(slot).copied().unwrap_or((0, 0));
                    for inst in instances {
                        let w = inst.morph_weights.get(offset..offset + len).unwrap_or(&[]);
                        active.push(
                            w.iter()
                                .enumerate()
                                .filter(|(t, w)| **w != 0.0 && (*t as u32) < *targets)
                                .map(|(t, w)| (t as u32, *w))
                                .collect(),
                        );
                    }
                }
                let active_count = active.iter().map(Vec::len).max().unwrap_or(0);
                let mut active_bytes = Vec::new();
                for list in &active {
                    for k in 0..active_count {
                        let (t, w) = list.get(k).copied().unwrap_or((0, 0.0));
                        active_bytes.extend(t.to_le_bytes());
                        active_bytes.extend(w.to_le_bytes());
                    }
                }
                let skinning: u32 = match (skin.is_some(), dqs) {
                    (false, _) => 2,
                    (true, true) => 1,
                    (true, false) => 0,
                };
                let outline = a.radius.max(1e-3) * 0.012;
                let mut draw_bytes = Vec::with_capacity(32);
                for v in [
                    mesh.vertex_count,
                    joint_count as u32,
                    active_count as u32,
                    skinning,
                    mesh.influences,
                ] {
                    draw_bytes.extend(v.to_le_bytes());
                }
                draw_bytes.extend(outline.to_le_bytes());
                draw_bytes.extend([0u8; 8]);
                let draw_buf = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some("draw"),
                    contents: &draw_bytes,
                    usage: wgpu::BufferUsages::UNIFORM,
                });
                let palette_buf = make("palette", &bytes_of(&palette));
                let dual_buf = make("dual quaternions", &bytes_of(&dual));
                let active_buf = make("active morphs", &active_bytes);
                let dummy;
                let (pd, nd) = match &mesh.morph {
                    Some((p, n, _)) => (p, n),
                    None => {
                        dummy = make("no deltas", &[]);
                        (&dummy, &dummy)
                    }
                };
                let group = device.create_bind_group(&wgpu::BindGroupDescriptor {
                    label: Some("draw"),
                    layout: &self.draw_layout,
                    entries: &[
                        wgpu::BindGroupEntry {
                            binding: 0,
                            resource: draw_buf.as_entire_binding(),
                        },
                        wgpu::BindGroupEntry {
                            binding: 1,
                            resource: palette_buf.as_entire_binding(),
                        },
                        wgpu::BindGroupEntry {
                            binding: 2,
                            resource: dual_buf.as_entire_binding(),
                        },
                        wgpu::BindGroupEntry {
                            binding: 3,
                            resource: active_buf.as_entire_binding(),
                        },
                        wgpu::BindGroupEntry {
                            binding: 4,
                            resource: pd.as_entire_binding(),
                        },
                        wgpu::BindGroupEntry {
                            binding: 5,
                            resource: nd.as_entire_binding(),
                        },
                    ],
                });
                let mirrored = skin.is_none()
                    && instances
                        .iter()
                        .any(|i| i.joints[mesh.joint as usize].matrix3.determinant() < 0.0);
                out.push(DrawGroup {
                    asset: ai,
                    mesh: mi,
                    mirrored,
                    instances: instances.len() as u32,
                    group,
                });
            }
        }
        Ok(out)
    }
}

struct DrawGroup {
    asset: usize,
    mesh: usize,
    /// Some instance's transform mirrors the mesh (negative determinant): its winding flips,
    /// so it is drawn double-sided rather than culled wrongly.
    mirrored: bool,
    instances: u32,
    group: wgpu::BindGroup,
}

impl Renderer {
    /// A bounding sphere of some characters: their joints' positions, widened to hold each
    /// asset's bind-pose mesh radius around its root (what a framing camera needs).
    pub fn bounds(&self, instances: &[Instance]) -> Option<(Vec3, f32)> {
        let mut lo = Vec3::splat(f32::INFINITY);
        let mut hi = Vec3::splat(f32::NEG_INFINITY);
        for inst in instances {
            for m in &inst.joints {
                let p = Vec3::from(m.translation);
                lo = lo.min(p);
                hi = hi.max(p);
            }
            // Unskinned meshes: their bind-space radius around their node.
            let Some(a) = self.assets.get(inst.asset.0) else {
                continue;
            };
            for mesh in a.meshes.iter().filter(|m| m.skin.is_none()) {
                let Some(m) = inst.joints.get(mesh.joint as usize) else {
                    continue;
                };
                let scale = Vec3::from(m.matrix3.x_axis)
                    .length()
                    .max(Vec3::from(m.matrix3.y_axis).length())
                    .max(Vec3::from(m.matrix3.z_axis).length());
                let p = Vec3::from(m.translation);
                let r = Vec3::splat(mesh.radius * scale);
                lo = lo.min(p - r);
                hi = hi.max(p + r);
            }
        }
        if !lo.is_finite() || !hi.is_finite() {
            return None;
        }
        let center = (lo + hi) * 0.5;
        let r = ((hi - lo).length() * 0.5).max(1e-3);
        Some((center, r * 1.4))
    }
}
