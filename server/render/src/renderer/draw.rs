//! Drawing one frame: the camera uniform, the frame's light and rim written into every
//! used material, the draw groups, the targets (multisampled colour and depth, a resolved
//! colour target), one render pass (the shaded pass, then the outline pass for toon
//! outlines), and readback of the resolved target as tightly packed RGBA8.

use wgpu::util::DeviceExt;

use crate::gpu_asset::{material_bind_group, material_bytes};
use crate::{Image, RenderError};

use super::draw_groups::DrawGroup;
use super::pipelines::Pipelines;
use super::{COLOR, DEPTH, Frame, Renderer, SAMPLE_COUNTS, Shading, bytes_of};

/// The textures one frame draws into.
struct Targets {
    size: wgpu::Extent3d,
    samples: u32,
    /// Kept alive with their views for the whole frame.
    _msaa: wgpu::Texture,
    _depth: wgpu::Texture,
    msaa_view: wgpu::TextureView,
    resolved: wgpu::Texture,
    resolved_view: wgpu::TextureView,
    depth_view: wgpu::TextureView,
}

/// What the pass of one frame binds.
struct FrameBindings {
    /// Group 0.
    camera: wgpu::BindGroup,
    /// Group 2 of flat shading (every material replaced by the flat colour).
    flat: wgpu::BindGroup,
    /// Group 1 and the buffers of each draw.
    draws: Vec<DrawGroup>,
}

impl Renderer {
    /// Draws `frame` (already checked) and reads it back.
    pub(super) fn draw(&self, frame: &Frame<'_>) -> Result<Image, RenderError> {
        // Stage 1: the camera, the frame's material settings, the draw groups.
        let bindings = FrameBindings {
            camera: self.camera_group(frame),
            flat: self.frame_materials(frame),
            draws: self.draw_groups(frame)?,
        };
        // Stage 2: targets.
        let targets = Targets::new(&self.gpu.device, frame);
        // Stage 3: the pass.
        let mut encoder = self.gpu.device.create_command_encoder(&Default::default());
        self.encode_pass(&mut encoder, frame, &targets, &bindings);
        // Stage 4: readback.
        self.read_back(encoder, frame, &targets)
    }

    /// Group 0: the view-projection matrix and the camera position.
    fn camera_group(&self, frame: &Frame<'_>) -> wgpu::BindGroup {
        let device = &self.gpu.device;
        let aspect = frame.width as f32 / frame.height as f32;
        let view_proj = frame.camera.view_proj(aspect);
        let mut cam = view_proj.to_cols_array().to_vec();
        cam.extend(frame.camera.position.extend(1.0).to_array());
        let camera_buf = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("camera"),
            contents: &bytes_of(&cam),
            usage: wgpu::BufferUsages::UNIFORM,
        });
        device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("camera"),
            layout: &self.camera_layout,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: camera_buf.as_entire_binding(),
            }],
        })
    }

    /// Writes the frame's light (toon shading has less ambient) and rim into the materials of
    /// every asset the frame uses; returns the flat-colour material group.
    fn frame_materials(&self, frame: &Frame<'_>) -> wgpu::BindGroup {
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
                let bytes = material_bytes(m.base_color, light, rim);
                self.gpu.queue.write_buffer(&m.uniform, 0, &bytes);
            }
        }
        let flat_uniform = self
            .gpu
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("flat colour"),
                contents: &material_bytes(frame.flat_color, light, rim),
                usage: wgpu::BufferUsages::UNIFORM,
            });
        material_bind_group(&self.shared(), &flat_uniform, &self.white)
    }

    /// Records the frame's render pass: cleared targets, the shaded pass over every draw,
    /// then (toon with outlines) the outline pass over every draw.
    fn encode_pass(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        frame: &Frame<'_>,
        targets: &Targets,
        bindings: &FrameBindings,
    ) {
        let set = &self.pipelines[usize::from(frame.msaa)];
        let mut pass = targets.begin_pass(encoder, frame.background);
        pass.set_bind_group(0, &bindings.camera, &[]);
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
            for d in &bindings.draws {
                self.record_draw(&mut pass, frame, set, pipelines, d, &bindings.flat);
            }
        }
    }

    /// One draw group in `pass`: the pipeline (`pipelines`, single- or double-sided, or the
    /// outline when `None`), its groups 1 and 2, vertex and index buffers, instanced draw.
    fn record_draw(
        &self,
        pass: &mut wgpu::RenderPass<'_>,
        frame: &Frame<'_>,
        set: &Pipelines,
        pipelines: Option<&[wgpu::RenderPipeline; 2]>,
        d: &DrawGroup,
        flat_group: &wgpu::BindGroup,
    ) {
        let asset = &self.assets[d.asset];
        let mesh = &asset.meshes[d.mesh];
        let double_sided = asset.materials[mesh.material].double_sided || d.mirrored;
        pass.set_pipeline(match pipelines {
            Some(p) => &p[usize::from(double_sided)],
            None => &set.outline,
        });
        pass.set_bind_group(1, &d.group, &[]);
        let material = if frame.shading == Shading::Flat {
            flat_group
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

    /// Copies the resolved target into a mapped buffer (rows padded to wgpu's alignment),
    /// submits, and strips the padding.
    fn read_back(
        &self,
        mut encoder: wgpu::CommandEncoder,
        frame: &Frame<'_>,
        targets: &Targets,
    ) -> Result<Image, RenderError> {
        let row = frame.width * 4;
        let padded =
            row.div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT) * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
        let readback = self.gpu.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size: padded as u64 * frame.height as u64,
            usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
            mapped_at_creation: false,
        });
        encoder.copy_texture_to_buffer(
            targets.resolved.as_image_copy(),
            wgpu::TexelCopyBufferInfo {
                buffer: &readback,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(padded),
                    rows_per_image: Some(frame.height),
                },
            },
            targets.size,
        );
        self.gpu.queue.submit([encoder.finish()]);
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
}

impl Targets {
    /// The frame's colour (multisampled when [`Frame::msaa`]), resolved colour and depth
    /// targets.
    fn new(device: &wgpu::Device, frame: &Frame<'_>) -> Self {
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
        Self {
            size,
            samples,
            msaa_view: msaa.create_view(&Default::default()),
            resolved_view: resolved.create_view(&Default::default()),
            depth_view: depth.create_view(&Default::default()),
            _msaa: msaa,
            _depth: depth,
            resolved,
        }
    }

    /// A pass that clears colour to `background` and depth to 1, resolving the multisampled
    /// target (and discarding it) when there is one.
    fn begin_pass<'e>(
        &self,
        encoder: &'e mut wgpu::CommandEncoder,
        background: [f32; 4],
    ) -> wgpu::RenderPass<'e> {
        let [r, g, b, a] = background.map(f64::from);
        let multisampled = self.samples > 1;
        encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("frame"),
            color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                view: if multisampled {
                    &self.msaa_view
                } else {
                    &self.resolved_view
                },
                depth_slice: None,
                resolve_target: multisampled.then_some(&self.resolved_view),
                ops: wgpu::Operations {
                    load: wgpu::LoadOp::Clear(wgpu::Color { r, g, b, a }),
                    store: if multisampled {
                        wgpu::StoreOp::Discard
                    } else {
                        wgpu::StoreOp::Store
                    },
                },
            })],
            depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                view: &self.depth_view,
                depth_ops: Some(wgpu::Operations {
                    load: wgpu::LoadOp::Clear(1.0),
                    store: wgpu::StoreOp::Discard,
                }),
                stencil_ops: None,
            }),
            ..Default::default()
        })
    }
}
