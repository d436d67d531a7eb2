//! The imported asset: a skeleton, skins, mesh instances and clips, in core types.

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
    /// BVH: metres per file unit that was applied at import (1 for glTF).
    pub unit_scale: f32,
    /// Morph target names per morph slot (from `mesh.extras.targetNames`).
    pub morph_target_names: Vec<Vec<String>>,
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
