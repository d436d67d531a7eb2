//! Mesh data the CPU skinning reference works on: positions, normals, tangents, joint
//! influences and morph targets of one primitive.

use glam::{Vec3, Vec4};

use crate::AnimError;

/// The most influences per vertex (`JOINTS_0`/`WEIGHTS_0` plus `JOINTS_1`/`WEIGHTS_1`).
pub const MAX_INFLUENCES: usize = 8;

/// Per-vertex joint influences, `per_vertex` (4 or 8) slots each, weights normalised to sum
/// to 1 when built.
#[derive(Debug, Clone, PartialEq)]
pub struct Influences {
    per_vertex: usize,
    joints: Vec<u16>,
    weights: Vec<f32>,
}

impl Influences {
    /// Builds influences for `vertex_count` vertices from flat joint and weight arrays
    /// (`per_vertex` entries per vertex). Weights are renormalised to sum to 1; a vertex whose
    /// weights are all zero is bound fully to its first joint (what three.js does).
    ///
    /// # Errors
    /// [`AnimError::LengthMismatch`] for arrays of the wrong size or a `per_vertex` other than
    /// 1..=8, [`AnimError::IndexOutOfRange`] for a joint index past `skin_joint_count`,
    /// [`AnimError::NonFinite`] for a NaN or negative weight.
    pub fn new(
        per_vertex: usize,
        joints: Vec<u16>,
        mut weights: Vec<f32>,
        vertex_count: usize,
        skin_joint_count: usize,
    ) -> Result<Self, AnimError> {
        if per_vertex == 0 || per_vertex > MAX_INFLUENCES {
            return Err(AnimError::LengthMismatch {
                what: "influences per vertex (1..=8)",
                expected: 4,
                got: per_vertex,
            });
        }
        for (what, got) in [("joint indices", joints.len()), ("weights", weights.len())] {
            if got != vertex_count * per_vertex {
                return Err(AnimError::LengthMismatch {
                    what,
                    expected: vertex_count * per_vertex,
                    got,
                });
            }
        }
        if weights.iter().any(|w| !w.is_finite() || *w < 0.0) {
            return Err(AnimError::NonFinite {
                what: "skin weights (NaN, infinite or negative)".into(),
            });
        }
        for (j, w) in joints.iter().zip(&weights) {
            if *w > 0.0 && *j as usize >= skin_joint_count {
                return Err(AnimError::IndexOutOfRange {
                    what: "vertex joint",
                    index: *j as usize,
                    len: skin_joint_count,
                });
            }
        }
        for v in weights.chunks_mut(per_vertex) {
            let sum: f32 = v.iter().sum();
            if sum > 0.0 {
                v.iter_mut().for_each(|w| *w /= sum);
            } else {
                v.fill(0.0);
                v[0] = 1.0;
            }
        }
        // Zero-weight slots may hold any index; point them at joint 0 so skinning never
        // reads out of range.
        let mut joints = joints;
        for (j, w) in joints.iter_mut().zip(&weights) {
            if *w == 0.0 && *j as usize >= skin_joint_count {
                *j = 0;
            }
        }
        if skin_joint_count == 0 && vertex_count > 0 {
            return Err(AnimError::IndexOutOfRange {
                what: "vertex joint",
                index: 0,
                len: 0,
            });
        }
        Ok(Self {
            per_vertex,
            joints,
            weights,
        })
    }

    /// Influence slots per vertex.
    #[inline]
    pub fn per_vertex(&self) -> usize {
        self.per_vertex
    }

    /// Flat joint indices (into the skin's joints), `per_vertex` per vertex.
    pub fn joints(&self) -> &[u16] {
        &self.joints
    }

    /// Flat normalised weights, `per_vertex` per vertex.
    pub fn weights(&self) -> &[f32] {
        &self.weights
    }

    /// Number of vertices.
    pub fn vertex_count(&self) -> usize {
        self.joints.len() / self.per_vertex
    }
}

/// One morph target's per-vertex deltas (any attribute may be absent).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MorphTarget {
    /// Name from the source (glTF `mesh.extras.targetNames`), if any.
    pub name: Option<String>,
    /// Position deltas.
    pub positions: Option<Vec<Vec3>>,
    /// Normal deltas.
    pub normals: Option<Vec<Vec3>>,
    /// Tangent deltas (xyz; the handedness `w` is not morphed).
    pub tangents: Option<Vec<Vec3>>,
}

/// One drawable primitive: vertex attributes, optional skin influences and morph targets.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MeshPrimitive {
    /// Vertex positions in the mesh's bind space.
    pub positions: Vec<Vec3>,
    /// Vertex normals, if present.
    pub normals: Option<Vec<Vec3>>,
    /// Vertex tangents (xyz and handedness w), if present.
    pub tangents: Option<Vec<Vec4>>,
    /// Texture coordinates (`TEXCOORD_0`), if present.
    pub uvs: Option<Vec<glam::Vec2>>,
    /// Triangle indices, if indexed.
    pub indices: Option<Vec<u32>>,
    /// Skin influences, if skinned.
    pub influences: Option<Influences>,
    /// Morph targets.
    pub morph_targets: Vec<MorphTarget>,
}

impl MeshPrimitive {
    /// Number of vertices.
    pub fn vertex_count(&self) -> usize {
        self.positions.len()
    }

    /// Checks that every attribute has one entry per vertex.
    ///
    /// # Errors
    /// [`AnimError::LengthMismatch`] naming the attribute.
    pub fn validate(&self) -> Result<(), AnimError> {
        let n = self.positions.len();
        let mut lens = vec![
            ("normals", self.normals.as_ref().map(Vec::len)),
            ("tangents", self.tangents.as_ref().map(Vec::len)),
            ("uvs", self.uvs.as_ref().map(Vec::len)),
            (
                "influences",
                self.influences.as_ref().map(Influences::vertex_count),
            ),
        ];
        for t in &self.morph_targets {
            lens.push(("morph position deltas", t.positions.as_ref().map(Vec::len)));
            lens.push(("morph normal deltas", t.normals.as_ref().map(Vec::len)));
            lens.push(("morph tangent deltas", t.tangents.as_ref().map(Vec::len)));
        }
        for (what, len) in lens {
            if let Some(got) = len
                && got != n
            {
                return Err(AnimError::LengthMismatch {
                    what,
                    expected: n,
                    got,
                });
            }
        }
        if let Some(idx) = &self.indices
            && let Some(&bad) = idx.iter().find(|&&i| i as usize >= n)
        {
            return Err(AnimError::IndexOutOfRange {
                what: "vertex index",
                index: bad as usize,
                len: n,
            });
        }
        Ok(())
    }
}
