//! Stage 6: meshes placed on nodes. Each primitive's accessor types are checked before the
//! `gltf` readers see them, its vertex count capped, and its attributes read into a
//! [`MeshPrimitive`]; up to two JOINTS/WEIGHTS sets become 4 or 8 influences per vertex.

use gltf::accessor::{DataType, Dimensions};
use rigstream_anim::glam::{Vec2, Vec3, Vec4};
use rigstream_anim::{Influences, MeshPrimitive, MorphTarget, Skin};

use crate::{AssetError, MeshInstance};

use super::{Importer, Scene};

impl Importer<'_> {
    /// Every primitive of every node's mesh, nodes in skeleton order, under the instance cap.
    pub(super) fn read_meshes(
        &mut self,
        scene: &Scene<'_>,
        skins: &[Skin],
    ) -> Result<Vec<MeshInstance>, AssetError> {
        let mut meshes = Vec::new();
        for &n in &scene.order {
            let node = &scene.nodes[n];
            let Some(mesh) = node.mesh() else { continue };
            for prim in mesh.primitives() {
                if meshes.len() as u64 >= self.limits.max_mesh_instances {
                    return Err(self.too_large(
                        "mesh primitive instances",
                        self.limits.max_mesh_instances,
                        meshes.len() as u64 + 1,
                    ));
                }
                let skin = node.skin().map(|s| s.index());
                let skin_joints = skin.map(|s| skins[s].joints.len());
                let primitive = self.read_primitive(&prim, &scene.buffers, skin_joints)?;
                let skin = skin.filter(|_| primitive.influences.is_some());
                meshes.push(MeshInstance {
                    joint: scene.joint_of_node[n],
                    mesh_index: mesh.index(),
                    mesh_name: mesh.name().map(str::to_string),
                    primitive_index: prim.index(),
                    skin,
                    morph_slot: scene.slot_of_node[n],
                    primitive,
                    material: prim.material().index(),
                });
            }
        }
        Ok(meshes)
    }

    /// One primitive's attributes, indices, morph targets and (on a skinned node, with
    /// `skin_joints` joints) influences, validated.
    fn read_primitive(
        &mut self,
        prim: &gltf::Primitive<'_>,
        buffers: &[Vec<u8>],
        skin_joints: Option<usize>,
    ) -> Result<MeshPrimitive, AssetError> {
        self.check_primitive_types(prim)?;
        let reader = prim.reader(|b| buffers.get(b.index()).map(Vec::as_slice));
        let positions: Vec<Vec3> = reader
            .read_positions()
            .ok_or_else(|| self.gltf_err(format!("primitive {} has no POSITION", prim.index())))?
            .map(Vec3::from)
            .collect();
        let n = positions.len() as u64;
        if n > self.limits.max_vertices {
            return Err(self.too_large("vertex count", self.limits.max_vertices, n));
        }
        let targets = prim.morph_targets().len() as u64;
        self.count_decoded(n * (48 + 40 * targets))?;
        let normals = reader.read_normals().map(|it| it.map(Vec3::from).collect());
        let tangents = reader
            .read_tangents()
            .map(|it| it.map(Vec4::from).collect());
        let uvs = reader
            .read_tex_coords(0)
            .map(|it| it.into_f32().map(Vec2::from).collect());
        let indices = reader.read_indices().map(|it| it.into_u32().collect());
        let morph_targets = reader
            .read_morph_targets()
            .map(|(p, nrm, t)| MorphTarget {
                name: None,
                positions: p.map(|it| it.map(Vec3::from).collect()),
                normals: nrm.map(|it| it.map(Vec3::from).collect()),
                tangents: t.map(|it| it.map(Vec3::from).collect()),
            })
            .collect();
        let influences = match skin_joints {
            Some(skin_joints) => self.read_influences(&reader, n as usize, skin_joints)?,
            None => None,
        };
        let prim = MeshPrimitive {
            positions,
            normals,
            tangents,
            uvs,
            indices,
            influences,
            morph_targets,
        };
        if prim.positions.iter().any(|p| !p.is_finite()) {
            return Err(self.anim(rigstream_anim::AnimError::NonFinite {
                what: "vertex positions".into(),
            }));
        }
        prim.validate().map_err(|e| self.anim(e))?;
        Ok(prim)
    }

    /// The element types every attribute, the indices and the morph deltas must have (the
    /// `gltf` readers assert them).
    fn check_primitive_types(&self, prim: &gltf::Primitive<'_>) -> Result<(), AssetError> {
        use gltf::Semantic;
        let f32_only = [DataType::F32];
        for (sem, acc) in prim.attributes() {
            match sem {
                Semantic::Positions | Semantic::Normals => {
                    self.expect(&acc, &[Dimensions::Vec3], &f32_only, "POSITION/NORMAL")?
                }
                Semantic::Tangents => {
                    self.expect(&acc, &[Dimensions::Vec4], &f32_only, "TANGENT")?
                }
                Semantic::Joints(_) => self.expect(
                    &acc,
                    &[Dimensions::Vec4],
                    &[DataType::U8, DataType::U16],
                    "JOINTS_n",
                )?,
                Semantic::Weights(_) => self.expect(
                    &acc,
                    &[Dimensions::Vec4],
                    &[DataType::F32, DataType::U8, DataType::U16],
                    "WEIGHTS_n",
                )?,
                Semantic::TexCoords(_) => self.expect(
                    &acc,
                    &[Dimensions::Vec2],
                    &[DataType::F32, DataType::U8, DataType::U16],
                    "TEXCOORD_n",
                )?,
                _ => {}
            }
        }
        if let Some(acc) = prim.indices() {
            self.expect(
                &acc,
                &[Dimensions::Scalar],
                &[DataType::U8, DataType::U16, DataType::U32],
                "indices",
            )?;
        }
        for target in prim.morph_targets() {
            for acc in [target.positions(), target.normals(), target.tangents()]
                .into_iter()
                .flatten()
            {
                self.expect(&acc, &[Dimensions::Vec3], &f32_only, "morph target deltas")?;
            }
        }
        Ok(())
    }

    /// JOINTS_0/WEIGHTS_0 and, where present, JOINTS_1/WEIGHTS_1 interleaved per vertex (4
    /// or 8 influences); `None` when the primitive has no complete set. Missing values (a
    /// set shorter than `n` vertices) read as joint 0 with weight 0.
    fn read_influences<'a, 's, F>(
        &self,
        reader: &gltf::mesh::Reader<'a, 's, F>,
        n: usize,
        skin_joints: usize,
    ) -> Result<Option<Influences>, AssetError>
    where
        F: Clone + Fn(gltf::Buffer<'a>) -> Option<&'s [u8]>,
    {
        let mut sets = Vec::new();
        for set in 0..2 {
            match (reader.read_joints(set), reader.read_weights(set)) {
                (Some(j), Some(w)) => sets.push((
                    j.into_u16().collect::<Vec<_>>(),
                    w.into_f32().collect::<Vec<_>>(),
                )),
                _ => break,
            }
        }
        if sets.is_empty() {
            return Ok(None);
        }
        let per_vertex = 4 * sets.len();
        let mut joints = Vec::with_capacity(n * per_vertex);
        let mut weights = Vec::with_capacity(n * per_vertex);
        for v in 0..n {
            for (j, w) in &sets {
                let (jv, wv) = (
                    j.get(v).copied().unwrap_or([0; 4]),
                    w.get(v).copied().unwrap_or([0.0; 4]),
                );
                joints.extend_from_slice(&jv);
                weights.extend_from_slice(&wv);
            }
        }
        Influences::new(per_vertex, joints, weights, n, skin_joints)
            .map(Some)
            .map_err(|e| self.anim(e))
    }
}
