//! The draw groups of a frame: for each asset primitive, every instance of its asset drawn
//! at once. Per group: one palette per instance (skinning matrices for LBS, dual
//! quaternions for DQS, the node's matrix for an unskinned mesh), each instance's active
//! morph targets (non-zero weights only, padded to the longest list), the draw uniform, and
//! the bind group (group 1) that holds them with the primitive's morph deltas.

use rigstream_anim::glam::{Affine3A, Mat4};
use rigstream_anim::{DualQuat, Skin, dual_quat_palette, skinning_palette};
use wgpu::util::DeviceExt;

use crate::RenderError;
use crate::gpu_asset::{GpuAsset, GpuMesh};

use super::{Frame, Instance, Renderer, Skinning, bytes_of};

/// One instanced draw: an asset primitive and its bind group.
pub(super) struct DrawGroup {
    pub(super) asset: usize,
    pub(super) mesh: usize,
    /// Some instance's transform mirrors the mesh (negative determinant): its winding flips,
    /// so it is drawn double-sided rather than culled wrongly.
    pub(super) mirrored: bool,
    pub(super) instances: u32,
    pub(super) group: wgpu::BindGroup,
}

/// Every instance's palette of one primitive, flattened as the vertex stage reads it.
struct Palettes {
    /// Joints per palette (1 for an unskinned mesh).
    joint_count: usize,
    /// Column-major 4×4 matrices (LBS, or the node's matrix unskinned).
    matrices: Vec<f32>,
    /// Real then dual parts (DQS).
    dual: Vec<f32>,
}

/// Each instance's active morph targets as (target, weight) pairs of u32 and f32.
struct ActiveMorphs {
    /// Pairs per instance (the longest list; shorter ones are padded with target 0, weight 0).
    count: usize,
    bytes: Vec<u8>,
}

impl Renderer {
    /// One group per primitive of every asset the frame uses, assets in upload order.
    pub(super) fn draw_groups(&self, frame: &Frame<'_>) -> Result<Vec<DrawGroup>, RenderError> {
        let mut out = Vec::new();
        let mut by_asset: Vec<Vec<&Instance>> = vec![Vec::new(); self.assets.len()];
        for inst in frame.instances {
            by_asset[inst.asset.0].push(inst);
        }
        for (a, instances) in self.assets.iter().zip(&by_asset) {
            if instances.is_empty() {
                continue;
            }
            let ai = instances[0].asset.0;
            for mi in 0..a.meshes.len() {
                out.push(self.draw_group(frame, ai, mi, instances)?);
            }
        }
        Ok(out)
    }

    /// The group of primitive `mi` of asset `ai`, drawn for `instances` (all of that asset).
    fn draw_group(
        &self,
        frame: &Frame<'_>,
        ai: usize,
        mi: usize,
        instances: &[&Instance],
    ) -> Result<DrawGroup, RenderError> {
        let a = &self.assets[ai];
        let mesh = &a.meshes[mi];
        let skin = mesh.skin.and_then(|s| a.skins.get(s));
        let dqs = frame.skinning == Skinning::DualQuaternion && skin.is_some();
        let palettes = Palettes::new(mesh, skin, dqs, instances)?;
        let active = ActiveMorphs::new(a, mesh, instances);
        let skinning: u32 = match (skin.is_some(), dqs) {
            (false, _) => 2,
            (true, true) => 1,
            (true, false) => 0,
        };
        let outline = a.radius.max(1e-3) * 0.012;
        let mut draw_bytes = Vec::with_capacity(32);
        for v in [
            mesh.vertex_count,
            palettes.joint_count as u32,
            active.count as u32,
            skinning,
            mesh.influences,
        ] {
            draw_bytes.extend(v.to_le_bytes());
        }
        draw_bytes.extend(outline.to_le_bytes());
        draw_bytes.extend([0u8; 8]);
        let group = self.draw_bind_group(mesh, &draw_bytes, &palettes, &active);
        let mirrored = skin.is_none()
            && instances
                .iter()
                .any(|i| i.joints[mesh.joint as usize].matrix3.determinant() < 0.0);
        Ok(DrawGroup {
            asset: ai,
            mesh: mi,
            mirrored,
            instances: instances.len() as u32,
            group,
        })
    }

    /// Bind group 1: the draw uniform, palettes, dual quaternions, active morphs, and the
    /// primitive's position and normal deltas (a zero buffer stands in for each when empty).
    fn draw_bind_group(
        &self,
        mesh: &GpuMesh,
        draw_bytes: &[u8],
        palettes: &Palettes,
        active: &ActiveMorphs,
    ) -> wgpu::BindGroup {
        let device = &self.gpu.device;
        let draw_buf = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("draw"),
            contents: draw_bytes,
            usage: wgpu::BufferUsages::UNIFORM,
        });
        let palette_buf = storage_buffer(device, "palette", &bytes_of(&palettes.matrices));
        let dual_buf = storage_buffer(device, "dual quaternions", &bytes_of(&palettes.dual));
        let active_buf = storage_buffer(device, "active morphs", &active.bytes);
        let dummy;
        let (pd, nd) = match &mesh.morph {
            Some((p, n, _)) => (p, n),
            None => {
                dummy = storage_buffer(device, "no deltas", &[]);
                (&dummy, &dummy)
            }
        };
        let buffers = [&draw_buf, &palette_buf, &dual_buf, &active_buf, pd, nd];
        let entries: Vec<wgpu::BindGroupEntry<'_>> = (0u32..)
            .zip(buffers)
            .map(|(binding, b)| wgpu::BindGroupEntry {
                binding,
                resource: b.as_entire_binding(),
            })
            .collect();
        device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("draw"),
            layout: &self.draw_layout,
            entries: &entries,
        })
    }
}

impl Palettes {
    /// Every instance's palette of `mesh` in instance order.
    fn new(
        mesh: &GpuMesh,
        skin: Option<&Skin>,
        dqs: bool,
        instances: &[&Instance],
    ) -> Result<Self, RenderError> {
        let joint_count = skin.map_or(1, |s| s.joints.len());
        let mut matrices: Vec<f32> = Vec::new();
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
                        matrices.extend(Mat4::from(*m).to_cols_array());
                    }
                }
                None => {
                    matrices.extend(Mat4::from(inst.joints[mesh.joint as usize]).to_cols_array())
                }
            }
        }
        Ok(Self {
            joint_count,
            matrices,
            dual,
        })
    }
}

impl ActiveMorphs {
    /// The non-zero weights of `mesh`'s morph slot per instance (none without morph targets).
    fn new(a: &GpuAsset, mesh: &GpuMesh, instances: &[&Instance]) -> Self {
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
        let count = active.iter().map(Vec::len).max().unwrap_or(0);
        let mut bytes = Vec::new();
        for list in &active {
            for k in 0..count {
                let (t, w) = list.get(k).copied().unwrap_or((0, 0.0));
                bytes.extend(t.to_le_bytes());
                bytes.extend(w.to_le_bytes());
            }
        }
        Self { count, bytes }
    }
}

/// A read-only storage buffer of `bytes` (64 zero bytes when empty: wgpu refuses empty
/// bindings).
fn storage_buffer(device: &wgpu::Device, label: &str, bytes: &[u8]) -> wgpu::Buffer {
    let zeros = [0u8; 64];
    device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some(label),
        contents: if bytes.is_empty() { &zeros } else { bytes },
        usage: wgpu::BufferUsages::STORAGE,
    })
}
