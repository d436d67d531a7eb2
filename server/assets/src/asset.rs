//! The imported asset: a skeleton, skins, mesh instances and clips, in core types.

use rigstream_anim::glam;
use rigstream_anim::{Clip, MeshPrimitive, Skeleton, Skin};

/// Where an asset came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AssetFormat {
    /// glTF 2.0 (`.gltf` or `.glb`).
    Gltf,
    /// Biovision hierarchy mocap.
    Bvh,
}

/// One primitive of one mesh, placed on a skeleton joint (glTF node).
#[derive(Debug, Clone, PartialEq)]
pub struct MeshInstance {
    /// Skeleton joint of the node that holds the mesh.
    pub joint: u16,
    /// glTF mesh index.
    pub mesh_index: usize,
    /// glTF mesh name.
    pub mesh_name: Option<String>,
    /// Primitive index within the mesh.
    pub primitive_index: usize,
    /// Skin (index into [`Asset::skins`]) when the node is skinned.
    pub skin: Option<usize>,
    /// Morph slot (index into the skeleton's morph slots) when the mesh has morph targets.
    pub morph_slot: Option<usize>,
    /// The vertex data.
    pub primitive: MeshPrimitive,
    /// Material (index into [`Asset::materials`]); `None` draws the glTF default material.
    pub material: Option<usize>,
}

/// The parts of a glTF metallic-roughness material a renderer needs for base colour.
#[derive(Debug, Clone, PartialEq)]
pub struct Material {
    /// Name from the file, if any.
    pub name: Option<String>,
    /// `baseColorFactor` (linear RGBA).
    pub base_color: [f32; 4],
    /// `baseColorTexture`: index into [`Asset::images`] (sampled with `TEXCOORD_0`).
    pub base_color_texture: Option<usize>,
    /// `doubleSided`.
    pub double_sided: bool,
}

impl Default for Material {
    /// The glTF default material: white, no texture, single-sided.
    fn default() -> Self {
        Self {
            name: None,
            base_color: [1.0; 4],
            base_color_texture: None,
            double_sided: false,
        }
    }
}

/// An encoded image from the asset (PNG or JPEG bytes, decoded by the renderer).
#[derive(Debug, Clone, PartialEq)]
pub struct ImageData {
    /// `image/png` or `image/jpeg` (sniffed from the bytes when the file does not say).
    pub mime: String,
    /// The encoded bytes.
    pub bytes: Vec<u8>,
}

/// An imported asset in animation-core types.
#[derive(Debug, Clone, PartialEq)]
pub struct Asset {
    /// Display name (the file name).
    pub name: String,
    /// The source format.
    pub format: AssetFormat,
    /// Every node (glTF) or joint and End Site (BVH), parents first.
    pub skeleton: Skeleton,
    /// For each skeleton joint, the glTF node index (BVH: the joint's order in the file,
    /// End Sites included).
    pub source_index: Vec<usize>,
    /// For each skeleton joint, whether it is a BVH End Site (always false for glTF).
    pub end_site: Vec<bool>,
    /// Skins.
    pub skins: Vec<Skin>,
    /// Mesh primitive instances.
    pub meshes: Vec<MeshInstance>,
    /// Clips.
    pub clips: Vec<Clip>,
    /// Metres per file unit applied at import: a BVH's `unit_scale`, times the scale of an
    /// [`crate::ImportTransform`] (1 for a glTF as the file has it).
    pub unit_scale: f32,
    /// Morph target names per morph slot (from `mesh.extras.targetNames`).
    pub morph_target_names: Vec<Vec<String>>,
    /// Materials (glTF; empty for BVH).
    pub materials: Vec<Material>,
    /// Encoded base-colour images the materials refer to.
    pub images: Vec<ImageData>,
}

impl Asset {
    /// Finds a clip by name, or by index when `key` is a number.
    pub fn find_clip(&self, key: &str) -> Option<usize> {
        self.clips
            .iter()
            .position(|c| c.name == key)
            .or_else(|| key.parse::<usize>().ok().filter(|&i| i < self.clips.len()))
    }

    /// The skeleton joints that some skin uses, in skeleton order.
    pub fn skin_joints(&self) -> Vec<usize> {
        let mut used = vec![false; self.skeleton.joint_count()];
        for s in &self.skins {
            for &j in &s.joints {
                used[j as usize] = true;
            }
        }
        (0..used.len()).filter(|&j| used[j]).collect()
    }

    /// A standing pose to build ragdolls in: the rest pose of a glTF (its bind pose), the
    /// first frame of a BVH's clip (BVH rest poses need not stand: ACCAD's spine points
    /// along +x until the motion turns it).
    pub fn neutral_pose(&self) -> Vec<rigstream_anim::Transform> {
        let mut pose = self.skeleton.rest_pose().to_vec();
        if self.format == AssetFormat::Bvh
            && let Some(clip) = self.clips.first()
        {
            let mut cursor = rigstream_anim::SamplingCursor::new(clip);
            let mut morph = vec![0.0; self.skeleton.morph_weight_count()];
            if rigstream_anim::sample_clip(
                clip,
                &self.skeleton,
                0.0,
                &mut cursor,
                &mut pose,
                &mut morph,
            )
            .is_err()
            {
                return self.skeleton.rest_pose().to_vec();
            }
        }
        pose
    }

    /// Joints that may carry a ragdoll body: the skin joints of a skinned glTF (every node
    /// of an unskinned one), every joint but the End Sites of a BVH.
    pub fn body_candidates(&self) -> Vec<bool> {
        let n = self.skeleton.joint_count();
        let skin = self.skin_joints();
        if skin.is_empty() {
            return (0..n)
                .map(|j| !self.end_site.get(j).copied().unwrap_or(false))
                .collect();
        }
        let mut out = vec![false; n];
        for j in skin {
            out[j] = true;
        }
        out
    }

    /// Every skinned vertex at the rest pose in model space, with the joint that carries most
    /// of its weight (what sizes ragdoll bodies).
    pub fn rest_vertices(&self) -> Vec<(glam::Vec3, u16)> {
        let sk = &self.skeleton;
        let mut model = vec![glam::Affine3A::IDENTITY; sk.joint_count()];
        if rigstream_anim::local_to_model(sk, sk.rest_pose(), &glam::Affine3A::IDENTITY, &mut model)
            .is_err()
        {
            return Vec::new();
        }
        let mut out = Vec::new();
        for m in &self.meshes {
            let (Some(skin), Some(inf)) = (
                m.skin.and_then(|s| self.skins.get(s)),
                m.primitive.influences.as_ref(),
            ) else {
                continue;
            };
            let k = inf.per_vertex();
            for (v, p) in m.primitive.positions.iter().enumerate() {
                let mut skinned = glam::Vec3::ZERO;
                let (mut best, mut best_w) = (None, 0.0f32);
                for i in v * k..(v + 1) * k {
                    let (sj, w) = (inf.joints()[i] as usize, inf.weights()[i]);
                    let (Some(&j), Some(ib)) = (skin.joints.get(sj), skin.inverse_bind.get(sj))
                    else {
                        continue;
                    };
                    if w <= 0.0 {
                        continue;
                    }
                    let mat = glam::Mat4::from(model[j as usize]) * *ib;
                    skinned += mat.transform_point3(*p) * w;
                    if w > best_w {
                        (best, best_w) = (Some(j), w);
                    }
                }
                if let Some(j) = best
                    && skinned.is_finite()
                {
                    out.push((skinned, j));
                }
            }
        }
        out
    }
}

/// Caps on every size read from a file. The defaults suit characters and mocap; services
/// taking uploads may lower them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// Bytes of one file (and of each external buffer).
    pub max_file_bytes: u64,
    /// Elements in one accessor.
    pub max_accessor_elements: u64,
    /// Vertices in one primitive.
    pub max_vertices: u64,
    /// Morph targets on one primitive.
    pub max_morph_targets: u64,
    /// Animations in one file.
    pub max_clips: u64,
    /// Keys in one track (BVH: frames).
    pub max_keys: u64,
    /// Meshes × primitives instances in one file.
    pub max_mesh_instances: u64,
    /// Total decoded vertex + key data in bytes.
    pub max_decoded_bytes: u64,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_file_bytes: 256 << 20,
            max_accessor_elements: 16 << 20,
            max_vertices: 4 << 20,
            max_morph_targets: 256,
            max_clips: 4096,
            max_keys: 1 << 20,
            max_mesh_instances: 4096,
            max_decoded_bytes: 1 << 30,
        }
    }
}
