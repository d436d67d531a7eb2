//! An asset's meshes, materials and textures uploaded once: vertex buffers (with joints and
//! weights widened to 8 slots), index buffers, every morph target's deltas in one storage
//! buffer per primitive, and one texture per base-colour image. An asset without a mesh (a
//! BVH take) is drawn as its skeleton's bones (`rigstream_assets::bone_mesh`).

use rigstream_anim::glam::{Vec2, Vec3};
use rigstream_anim::{MeshPrimitive, Skin};
use rigstream_assets::{Asset, MeshInstance};
use wgpu::util::DeviceExt;

use crate::RenderError;

/// One primitive on the GPU.
#[derive(Debug)]
pub(crate) struct GpuMesh {
    /// Positions, normals, uvs, joints0, weights0, joints1, weights1.
    pub vertex_buffers: [wgpu::Buffer; 7],
    pub index: Option<(wgpu::Buffer, u32)>,
    pub vertex_count: u32,
    /// Position and normal deltas, target-major, and the target count.
    pub morph: Option<(wgpu::Buffer, wgpu::Buffer, u32)>,
    /// Index into [`GpuAsset::materials`].
    pub material: usize,
    pub skin: Option<usize>,
    pub joint: u16,
    pub morph_slot: Option<usize>,
    /// 4 or 8.
    pub influences: u32,
    /// Bind-space bounding radius around the origin.
    pub radius: f32,
}

/// One material: its uniform and its bind group (base texture, sampler, warp ramp).
#[derive(Debug)]
pub(crate) struct GpuMaterial {
    pub base_color: [f32; 4],
    pub double_sided: bool,
    pub uniform: wgpu::Buffer,
    pub bind_group: wgpu::BindGroup,
}

/// What the renderer keeps of one uploaded asset.
#[derive(Debug)]
pub(crate) struct GpuAsset {
    pub name: String,
    pub meshes: Vec<GpuMesh>,
    pub materials: Vec<GpuMaterial>,
    pub skins: Vec<Skin>,
    pub joint_count: usize,
    /// Per morph slot: (offset into the flat weights, target count).
    pub morph_slots: Vec<(usize, usize)>,
    /// Bind-pose bounding sphere radius (for outline widths and framing).
    pub radius: f32,
}

pub(crate) struct Shared<'a> {
    pub device: &'a wgpu::Device,
    pub queue: &'a wgpu::Queue,
    pub material_layout: &'a wgpu::BindGroupLayout,
    pub white: &'a wgpu::TextureView,
    pub warp: &'a wgpu::TextureView,
    pub sampler: &'a wgpu::Sampler,
    pub max_texture: u32,
}

/// The bytes of the material uniform (base colour, light, rim), see lit.frag.wgsl.
pub(crate) fn material_bytes(base: [f32; 4], light: [f32; 4], rim: [f32; 4]) -> Vec<u8> {
    let mut v = Vec::with_capacity(48);
    for f in base.iter().chain(&light).chain(&rim) {
        v.extend_from_slice(&f.to_le_bytes());
    }
    v
}

pub(crate) fn material_bind_group(
    s: &Shared<'_>,
    uniform: &wgpu::Buffer,
    texture: &wgpu::TextureView,
) -> wgpu::BindGroup {
    s.device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("material"),
        layout: s.material_layout,
        entries: &[
            wgpu::BindGroupEntry {
                binding: 0,
                resource: uniform.as_entire_binding(),
            },
            wgpu::BindGroupEntry {
                binding: 1,
                resource: wgpu::BindingResource::TextureView(texture),
            },
            wgpu::BindGroupEntry {
                binding: 2,
                resource: wgpu::BindingResource::Sampler(s.sampler),
            },
            wgpu::BindGroupEntry {
                binding: 3,
                resource: wgpu::BindingResource::TextureView(s.warp),
            },
        ],
    })
}

/// An RGBA8 sRGB texture from tightly packed pixels.
pub(crate) fn texture_rgba(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    label: &str,
    width: u32,
    height: u32,
    rgba: &[u8],
) -> wgpu::TextureView {
    let tex = device.create_texture_with_data(
        queue,
        &wgpu::TextureDescriptor {
            label: Some(label),
            size: wgpu::Extent3d {
                width,
                height,
                depth_or_array_layers: 1,
            },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: wgpu::TextureFormat::Rgba8UnormSrgb,
            usage: wgpu::TextureUsages::TEXTURE_BINDING,
            view_formats: &[],
        },
        wgpu::util::TextureDataOrder::LayerMajor,
        rgba,
    );
    tex.create_view(&wgpu::TextureViewDescriptor::default())
}

fn buffer(
    device: &wgpu::Device,
    label: &str,
    bytes: &[u8],
    usage: wgpu::BufferUsages,
) -> wgpu::Buffer {
    // wgpu refuses empty bindings; a 16-byte zero buffer stands in.
    let padded;
    let contents = if bytes.is_empty() {
        padded = [0u8; 16];
        &padded[..]
    } else {
        bytes
    };
    device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some(label),
        contents,
        usage,
    })
}

fn f32_bytes(values: impl IntoIterator<Item = f32>) -> Vec<u8> {
    values.into_iter().flat_map(f32::to_le_bytes).collect()
}

fn u32_bytes(values: impl IntoIterator<Item = u32>) -> Vec<u8> {
    values.into_iter().flat_map(u32::to_le_bytes).collect()
}

/// Area-weighted vertex normals for a primitive without normals.
fn computed_normals(p: &MeshPrimitive) -> Vec<Vec3> {
    let n = p.vertex_count();
    let mut out = vec![Vec3::ZERO; n];
    let tri: Vec<u32> = match &p.indices {
        Some(i) => i.clone(),
        None => (0..n as u32).collect(),
    };
    for t in tri.chunks_exact(3) {
        let (a, b, c) = (t[0] as usize, t[1] as usize, t[2] as usize);
        let f = (p.positions[b] - p.positions[a]).cross(p.positions[c] - p.positions[a]);
        for v in [a, b, c] {
            out[v] += f;
        }
    }
    out.iter().map(|v| v.normalize_or(Vec3::Y)).collect()
}

impl GpuAsset {
    /// Uploads `asset`: textures, then materials (which bind them), then meshes.
    pub(crate) fn upload(s: &Shared<'_>, asset: &Asset) -> Result<Self, RenderError> {
        // Textures: every base-colour image decoded to RGBA8.
        let textures = upload_textures(s, asset)?;
        // Materials, plus the glTF default material last.
        let materials = upload_materials(s, asset, &textures);
        let default_material = materials.len() - 1;
        // Meshes: every primitive with vertices, or the skeleton as bones when there is none
        // (a BVH take), bound by a skin of its own after the asset's.
        let mut skins = asset.skins.clone();
        let mut meshes: Vec<GpuMesh> = asset
            .meshes
            .iter()
            .filter(|m| m.primitive.vertex_count() > 0)
            .map(|m| upload_mesh(s, m, default_material))
            .collect();
        if meshes.is_empty()
            && let Some((skin, bones)) = rigstream_assets::bone_mesh(asset, skins.len())
        {
            skins.push(skin);
            meshes.push(upload_mesh(s, &bones, default_material));
        }
        let radius = meshes.iter().map(|m| m.radius).fold(0.0, f32::max);
        let morph_slots = asset
            .skeleton
            .morph_slots()
            .iter()
            .map(|s| (s.offset, s.defaults.len()))
            .collect();
        Ok(Self {
            name: asset.name.clone(),
            meshes,
            materials,
            skins,
            joint_count: asset.skeleton.joint_count(),
            morph_slots,
            radius,
        })
    }
}

/// One texture per image, refused when it does not decode or is larger than the GPU allows.
fn upload_textures(s: &Shared<'_>, asset: &Asset) -> Result<Vec<wgpu::TextureView>, RenderError> {
    let mut textures = Vec::with_capacity(asset.images.len());
    for (i, img) in asset.images.iter().enumerate() {
        let decoded = image::load_from_memory(&img.bytes).map_err(|e| RenderError::Texture {
            asset: asset.name.clone(),
            image: i,
            message: e.to_string(),
        })?;
        let rgba = decoded.to_rgba8();
        if rgba.width() > s.max_texture || rgba.height() > s.max_texture {
            return Err(RenderError::Texture {
                asset: asset.name.clone(),
                image: i,
                message: format!(
                    "{}×{} is larger than the GPU's {} limit",
                    rgba.width(),
                    rgba.height(),
                    s.max_texture
                ),
            });
        }
        textures.push(texture_rgba(
            s.device,
            s.queue,
            &format!("{} image {i}", asset.name),
            rgba.width(),
            rgba.height(),
            rgba.as_raw(),
        ));
    }
    Ok(textures)
}

/// Every material's uniform (light and rim are written per frame) and bind group, its
/// base-colour texture or white; the glTF default material last.
fn upload_materials(
    s: &Shared<'_>,
    asset: &Asset,
    textures: &[wgpu::TextureView],
) -> Vec<GpuMaterial> {
    let mut mats: Vec<rigstream_assets::Material> = asset.materials.clone();
    mats.push(rigstream_assets::Material::default());
    mats.iter()
        .map(|m| {
            let uniform = buffer(
                s.device,
                "material",
                &material_bytes(m.base_color, [0.0; 4], [0.0; 4]),
                wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            );
            let tex = m
                .base_color_texture
                .and_then(|t| textures.get(t))
                .unwrap_or(s.white);
            let bind_group = material_bind_group(s, &uniform, tex);
            GpuMaterial {
                base_color: m.base_color,
                double_sided: m.double_sided,
                uniform,
                bind_group,
            }
        })
        .collect()
}

/// One primitive's buffers (normals computed where it has none, uvs zero), its material
/// (the default for a missing or out-of-range index) and its bind-space radius.
fn upload_mesh(s: &Shared<'_>, m: &MeshInstance, default_material: usize) -> GpuMesh {
    let vtx = wgpu::BufferUsages::VERTEX;
    let p = &m.primitive;
    let n = p.vertex_count();
    let normals = p.normals.clone().unwrap_or_else(|| computed_normals(p));
    let uvs = p.uvs.clone().unwrap_or_else(|| vec![Vec2::ZERO; n]);
    let slots = InfluenceSlots::new(p);
    let vertex_buffers = [
        buffer(
            s.device,
            "positions",
            &f32_bytes(p.positions.iter().flat_map(|v| v.to_array())),
            vtx,
        ),
        buffer(
            s.device,
            "normals",
            &f32_bytes(normals.iter().flat_map(|v| v.to_array())),
            vtx,
        ),
        buffer(
            s.device,
            "uvs",
            &f32_bytes(uvs.iter().flat_map(|v| v.to_array())),
            vtx,
        ),
        buffer(s.device, "joints0", &u32_bytes(slots.joints0), vtx),
        buffer(s.device, "weights0", &f32_bytes(slots.weights0), vtx),
        buffer(s.device, "joints1", &u32_bytes(slots.joints1), vtx),
        buffer(s.device, "weights1", &f32_bytes(slots.weights1), vtx),
    ];
    let index = p.indices.as_ref().map(|idx| {
        (
            buffer(
                s.device,
                "indices",
                &u32_bytes(idx.iter().copied()),
                wgpu::BufferUsages::INDEX,
            ),
            idx.len() as u32,
        )
    });
    GpuMesh {
        vertex_buffers,
        index,
        vertex_count: n as u32,
        morph: morph_deltas(s.device, p),
        material: m
            .material
            .filter(|&k| k < default_material)
            .unwrap_or(default_material),
        skin: m.skin,
        joint: m.joint,
        morph_slot: m.morph_slot,
        influences: slots.influences,
        radius: p.positions.iter().map(|v| v.length()).fold(0.0, f32::max),
    }
}

/// A primitive's influences widened to two sets of 4 slots per vertex (unused slots joint 0
/// with weight 0; an unskinned vertex weighs 1 on slot 0).
struct InfluenceSlots {
    joints0: Vec<u32>,
    weights0: Vec<f32>,
    joints1: Vec<u32>,
    weights1: Vec<f32>,
    /// 4, or 8 when the primitive has more than 4 influences per vertex.
    influences: u32,
}

impl InfluenceSlots {
    fn new(p: &MeshPrimitive) -> Self {
        let n = p.vertex_count();
        let (mut j0, mut w0, mut j1, mut w1) = (
            vec![0u32; n * 4],
            vec![0f32; n * 4],
            vec![0u32; n * 4],
            vec![0f32; n * 4],
        );
        let mut influences = 4;
        match &p.influences {
            Some(inf) => {
                let k = inf.per_vertex();
                if k > 4 {
                    influences = 8;
                }
                for v in 0..n {
                    for slot in 0..k {
                        let (j, w) = (
                            inf.joints()[v * k + slot] as u32,
                            inf.weights()[v * k + slot],
                        );
                        if slot < 4 {
                            j0[v * 4 + slot] = j;
                            w0[v * 4 + slot] = w;
                        } else {
                            j1[v * 4 + slot - 4] = j;
                            w1[v * 4 + slot - 4] = w;
                        }
                    }
                }
            }
            None => (0..n).for_each(|v| w0[v * 4] = 1.0),
        }
        Self {
            joints0: j0,
            weights0: w0,
            joints1: j1,
            weights1: w1,
            influences,
        }
    }
}

/// Every morph target's position and normal deltas, target-major, one vec4 per vertex (zero
/// where a target has none), and the target count; `None` without morph targets.
fn morph_deltas(
    device: &wgpu::Device,
    p: &MeshPrimitive,
) -> Option<(wgpu::Buffer, wgpu::Buffer, u32)> {
    let storage = wgpu::BufferUsages::STORAGE;
    let n = p.vertex_count();
    (!p.morph_targets.is_empty()).then(|| {
        let mut pd = Vec::with_capacity(p.morph_targets.len() * n * 16);
        let mut nd = Vec::with_capacity(p.morph_targets.len() * n * 16);
        for t in &p.morph_targets {
            for v in 0..n {
                let d = t.positions.as_ref().map_or(Vec3::ZERO, |d| d[v]);
                pd.extend(f32_bytes([d.x, d.y, d.z, 0.0]));
                let d = t.normals.as_ref().map_or(Vec3::ZERO, |d| d[v]);
                nd.extend(f32_bytes([d.x, d.y, d.z, 0.0]));
            }
        }
        (
            buffer(device, "position deltas", &pd, storage),
            buffer(device, "normal deltas", &nd, storage),
            p.morph_targets.len() as u32,
        )
    })
}
