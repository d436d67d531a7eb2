//! Stages 3 to 5: the node forest (one parent per node, no cycles, under [`MAX_JOINTS`]),
//! the skeleton it becomes (every node a joint, parents first) with a morph slot per node
//! whose mesh has morph targets, and the skins that index into it.

use gltf::accessor::{DataType, Dimensions};
use rigstream_anim::glam::{Mat4, Quat, Vec3};
use rigstream_anim::{MAX_JOINTS, NO_PARENT, Skeleton, Skin, Transform};

use crate::AssetError;

use super::{Importer, Scene};

/// The morph slots of a skeleton as [`Skeleton::with_morph_slots`] takes them (joint,
/// default weights), and each slot's target names.
struct MorphSlots {
    slots: Vec<(u16, Vec<f32>)>,
    target_names: Vec<Vec<String>>,
}

impl Importer<'_> {
    /// Stage 3: checks every accessor against `buffers`, then orders the nodes parents first.
    pub(super) fn scene<'d>(
        &self,
        doc: &'d gltf::Document,
        buffers: Vec<Vec<u8>>,
    ) -> Result<Scene<'d>, AssetError> {
        for acc in doc.accessors() {
            self.check_accessor(&acc, &buffers)?;
        }
        let (order, parent_of) = self.node_order(doc)?;
        let mut joint_of_node = vec![0u16; doc.nodes().len()];
        for (j, &n) in order.iter().enumerate() {
            joint_of_node[n] = j as u16;
        }
        let nodes: Vec<gltf::Node<'_>> = doc.nodes().collect();
        Ok(Scene {
            doc,
            buffers,
            slot_of_node: vec![None; nodes.len()],
            nodes,
            order,
            parent_of,
            joint_of_node,
        })
    }

    /// Nodes depth first from each root (roots in index order), and each node's parent.
    fn node_order(
        &self,
        doc: &gltf::Document,
    ) -> Result<(Vec<usize>, Vec<Option<usize>>), AssetError> {
        let n = doc.nodes().len();
        if n > MAX_JOINTS {
            return Err(self.too_large("node count", MAX_JOINTS as u64, n as u64));
        }
        let mut parent_of = vec![None; n];
        for node in doc.nodes() {
            for child in node.children() {
                if parent_of[child.index()].is_some() || child.index() == node.index() {
                    return Err(AssetError::Hierarchy {
                        file: self.file.clone(),
                        detail: format!("node {} has more than one parent", child.index()),
                    });
                }
                parent_of[child.index()] = Some(node.index());
            }
        }
        let nodes: Vec<_> = doc.nodes().collect();
        let mut order = Vec::with_capacity(n);
        let mut stack: Vec<usize> = (0..n).rev().filter(|&i| parent_of[i].is_none()).collect();
        while let Some(i) = stack.pop() {
            order.push(i);
            let children: Vec<usize> = nodes[i].children().map(|c| c.index()).collect();
            stack.extend(children.into_iter().rev());
            if order.len() > n {
                break;
            }
        }
        if order.len() != n {
            return Err(AssetError::Hierarchy {
                file: self.file.clone(),
                detail: "the node graph has a cycle".into(),
            });
        }
        Ok((order, parent_of))
    }

    /// Stage 4: the skeleton (names, parents, rest transforms of the nodes in `scene.order`)
    /// with its morph slots, and each slot's target names. Fills `scene.slot_of_node`.
    pub(super) fn read_skeleton(
        &self,
        scene: &mut Scene<'_>,
    ) -> Result<(Skeleton, Vec<Vec<String>>), AssetError> {
        let nodes = &scene.nodes;
        let names = scene
            .order
            .iter()
            .map(|&n| {
                nodes[n]
                    .name()
                    .map(str::to_string)
                    .unwrap_or_else(|| format!("node{n}"))
            })
            .collect();
        let parents = scene
            .order
            .iter()
            .map(|&n| {
                scene.parent_of[n]
                    .map(|p| scene.joint_of_node[p])
                    .unwrap_or(NO_PARENT)
            })
            .collect();
        let rest = scene
            .order
            .iter()
            .map(|&n| {
                let (t, r, s) = nodes[n].transform().decomposed();
                Transform {
                    translation: Vec3::from(t),
                    rotation: Quat::from_array(r).normalize(),
                    scale: Vec3::from(s),
                }
            })
            .collect();
        let skeleton = Skeleton::new(names, parents, rest).map_err(|e| self.anim(e))?;
        let morphs = self.morph_slots(scene)?;
        let skeleton = skeleton
            .with_morph_slots(morphs.slots)
            .map_err(|e| self.anim(e))?;
        Ok((skeleton, morphs.target_names))
    }

    /// One morph slot per node whose mesh has morph targets (the most of any primitive),
    /// with the node's or the mesh's default weights, and the slot's target names.
    fn morph_slots(&self, scene: &mut Scene<'_>) -> Result<MorphSlots, AssetError> {
        let mut slots = Vec::new();
        let mut morph_target_names = Vec::new();
        for &n in &scene.order {
            let node = &scene.nodes[n];
            let Some(mesh) = node.mesh() else {
                continue;
            };
            let count = mesh
                .primitives()
                .map(|p| p.morph_targets().len())
                .max()
                .unwrap_or(0);
            if count == 0 {
                continue;
            }
            if count as u64 > self.limits.max_morph_targets {
                return Err(self.too_large(
                    "morph targets",
                    self.limits.max_morph_targets,
                    count as u64,
                ));
            }
            let mut defaults = node
                .weights()
                .or_else(|| mesh.weights())
                .map(<[f32]>::to_vec)
                .unwrap_or_default();
            defaults.resize(count, 0.0);
            scene.slot_of_node[n] = Some(slots.len());
            slots.push((scene.joint_of_node[n], defaults));
            morph_target_names.push(target_names(&mesh, count));
        }
        Ok(MorphSlots {
            slots,
            target_names: morph_target_names,
        })
    }

    /// Stage 5: every skin, its joints mapped to skeleton joints and its inverse bind
    /// matrices read (identity where the file has none), each validated against `skeleton`.
    pub(super) fn read_skins(
        &self,
        scene: &Scene<'_>,
        skeleton: &Skeleton,
    ) -> Result<Vec<Skin>, AssetError> {
        let mut skins = Vec::new();
        for skin in scene.doc.skins() {
            let joints: Vec<u16> = skin
                .joints()
                .map(|j| scene.joint_of_node[j.index()])
                .collect();
            if joints.len() > MAX_JOINTS {
                return Err(self.too_large("skin joints", MAX_JOINTS as u64, joints.len() as u64));
            }
            let inverse_bind = match skin.inverse_bind_matrices() {
                Some(acc) => {
                    self.expect(
                        &acc,
                        &[Dimensions::Mat4],
                        &[DataType::F32],
                        "inverse bind matrices",
                    )?;
                    let reader = skin.reader(|b| scene.buffers.get(b.index()).map(Vec::as_slice));
                    reader
                        .read_inverse_bind_matrices()
                        .map(|it| it.map(|m| Mat4::from_cols_array_2d(&m)).collect())
                        .unwrap_or_default()
                }
                None => vec![Mat4::IDENTITY; joints.len()],
            };
            let skin = Skin {
                name: skin.name().map(str::to_string),
                joints,
                inverse_bind,
            };
            skin.validate(skeleton).map_err(|e| self.anim(e))?;
            skins.push(skin);
        }
        Ok(skins)
    }
}

/// A mesh's morph target names from its `extras.targetNames`, cut or padded (`target<i>`)
/// to `count`.
fn target_names(mesh: &gltf::Mesh<'_>, count: usize) -> Vec<String> {
    let from_extras = mesh
        .extras()
        .as_ref()
        .and_then(|raw| serde_json::from_str::<serde_json::Value>(raw.get()).ok())
        .and_then(|v| v.get("targetNames").cloned())
        .and_then(|v| serde_json::from_value::<Vec<String>>(v).ok());
    let mut names = from_extras.unwrap_or_default();
    names.truncate(count);
    while names.len() < count {
        names.push(format!("target{}", names.len()));
    }
    names
}
