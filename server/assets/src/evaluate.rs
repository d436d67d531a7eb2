//! Evaluating a whole asset at one time: sample a clip, FK, morph and skin every mesh
//! instance. This is the reference the `rigstream asset pose` command prints and the
//! three.js comparison checks; the simulation uses the same jobs per character.

use rigstream_anim::glam::{Affine3A, Vec3, Vec4};
use rigstream_anim::{
    AnimError, DualQuat, Influences, SamplingCursor, SkinningMethod, Transform,
    apply_morph_targets, dual_quat_palette, local_to_model, sample_clip, skin_dual_quat,
    skin_linear, skin_rigid, skinning_palette,
};

use crate::{Asset, MeshInstance};

/// Deformed vertices of one mesh instance, in scene space.
#[derive(Debug, Clone, PartialEq)]
pub struct DeformedMesh {
    /// Index into [`Asset::meshes`].
    pub instance: usize,
    /// Positions after morphing and skinning (or the node transform, unskinned).
    pub positions: Vec<Vec3>,
    /// Normals likewise (empty when the mesh has none).
    pub normals: Vec<Vec3>,
}

/// An asset evaluated at one time.
#[derive(Debug, Clone, PartialEq)]
pub struct EvaluatedPose {
    /// The clip time used (clamped to the clip).
    pub time: f32,
    /// Local joint transforms.
    pub local: Vec<Transform>,
    /// Scene-space joint matrices.
    pub world: Vec<Affine3A>,
    /// Flat morph weights (see `Skeleton::morph_slots`).
    pub morph_weights: Vec<f32>,
    /// Every mesh instance deformed.
    pub meshes: Vec<DeformedMesh>,
}

/// Evaluates `asset` with clip `clip` (or the rest pose) at `time` seconds (clamped to
/// the clip), skinning with `method`.
///
/// # Errors
/// [`AnimError`] if a job rejects the data (which import has already validated).
pub fn evaluate(
    asset: &Asset,
    clip: Option<usize>,
    time: f32,
    method: SkinningMethod,
) -> Result<EvaluatedPose, AnimError> {
    let sk = &asset.skeleton;
    let mut local = sk.rest_pose().to_vec();
    let mut morph_weights = sk.default_morph_weights();
    // Stage 1: sample.
    let used_time = sample(asset, clip, time, &mut local, &mut morph_weights)?;
    // Stage 2: forward kinematics in scene space.
    let mut world = vec![Affine3A::IDENTITY; sk.joint_count()];
    local_to_model(sk, &local, &Affine3A::IDENTITY, &mut world)?;
    // Stage 3: palettes per skin.
    let palettes: Vec<Vec<Affine3A>> = asset
        .skins
        .iter()
        .map(|s| {
            let mut p = vec![Affine3A::IDENTITY; s.joints.len()];
            skinning_palette(s, &world, &mut p).map(|_| p)
        })
        .collect::<Result<_, _>>()?;
    // Stage 4: morph then skin each mesh instance.
    let posed = Posed {
        asset,
        method,
        world: &world,
        palettes: &palettes,
        morph_weights: &morph_weights,
    };
    let meshes = (0..asset.meshes.len())
        .map(|i| posed.deform(i))
        .collect::<Result<_, _>>()?;
    Ok(EvaluatedPose {
        time: used_time,
        local,
        world,
        morph_weights,
        meshes,
    })
}

/// Samples clip `clip` (when the asset has it) at `time` clamped to the clip (0 when not
/// finite) into `local` and `morph_weights`; returns the time used (0 without a clip).
fn sample(
    asset: &Asset,
    clip: Option<usize>,
    time: f32,
    local: &mut [Transform],
    morph_weights: &mut [f32],
) -> Result<f32, AnimError> {
    let Some(c) = clip.and_then(|c| asset.clips.get(c)) else {
        return Ok(0.0);
    };
    let used_time = if time.is_finite() {
        time.clamp(0.0, c.duration())
    } else {
        0.0
    };
    let mut cursor = SamplingCursor::new(c);
    sample_clip(
        c,
        &asset.skeleton,
        used_time,
        &mut cursor,
        local,
        morph_weights,
    )?;
    Ok(used_time)
}

/// What deforming the mesh instances shares: the posed skeleton and its skin palettes.
struct Posed<'a> {
    asset: &'a Asset,
    method: SkinningMethod,
    world: &'a [Affine3A],
    palettes: &'a [Vec<Affine3A>],
    morph_weights: &'a [f32],
}

impl Posed<'_> {
    /// Mesh instance `i` morphed by its slot's weights, then skinned by `method` (or moved
    /// by its node's matrix when unskinned).
    fn deform(&self, i: usize) -> Result<DeformedMesh, AnimError> {
        let m = &self.asset.meshes[i];
        let prim = &m.primitive;
        let n = prim.vertex_count();
        let mut pos = vec![Vec3::ZERO; n];
        let mut nrm = vec![Vec3::ZERO; if prim.normals.is_some() { n } else { 0 }];
        let mut tan = vec![Vec4::ZERO; if prim.tangents.is_some() { n } else { 0 }];
        let weights = self.weights_of(m);
        apply_morph_targets(prim, &weights, &mut pos, &mut nrm, &mut tan)?;
        let mut out_pos = vec![Vec3::ZERO; n];
        let mut out_nrm = vec![Vec3::ZERO; nrm.len()];
        match (m.skin, &prim.influences) {
            (Some(s), Some(inf)) => {
                self.skin(s, inf, &pos, &nrm, &mut out_pos, &mut out_nrm)?;
            }
            _ => {
                let m4 = self.world[m.joint as usize];
                let normal_m = m4.matrix3.inverse().transpose();
                for (o, p) in out_pos.iter_mut().zip(&pos) {
                    *o = m4.transform_point3(*p);
                }
                for (o, v) in out_nrm.iter_mut().zip(&nrm) {
                    *o = (normal_m * *v).normalize_or_zero();
                }
            }
        }
        Ok(DeformedMesh {
            instance: i,
            positions: out_pos,
            normals: out_nrm,
        })
    }

    /// One weight per morph target of `m`: its slot's weights, padded with zeros (all zero
    /// without a slot).
    fn weights_of(&self, m: &MeshInstance) -> Vec<f32> {
        let targets = m.primitive.morph_targets.len();
        match m.morph_slot {
            Some(s) => {
                let slot = &self.asset.skeleton.morph_slots()[s];
                let w = &self.morph_weights[slot.offset..slot.offset + slot.defaults.len()];
                let mut w = w.to_vec();
                w.resize(targets, 0.0);
                w
            }
            None => vec![0.0; targets],
        }
    }

    /// Skins morphed `pos`/`nrm` by skin `s`'s palette with `method`.
    fn skin(
        &self,
        s: usize,
        inf: &Influences,
        pos: &[Vec3],
        nrm: &[Vec3],
        out_pos: &mut [Vec3],
        out_nrm: &mut [Vec3],
    ) -> Result<(), AnimError> {
        let palette = &self.palettes[s];
        match self.method {
            SkinningMethod::Linear => skin_linear(inf, palette, pos, nrm, out_pos, out_nrm),
            SkinningMethod::Rigid => skin_rigid(inf, palette, pos, nrm, out_pos, out_nrm),
            SkinningMethod::DualQuaternion => {
                let skin = &self.asset.skins[s];
                let mut dq = vec![DualQuat::IDENTITY; skin.joints.len()];
                dual_quat_palette(skin, self.world, &mut dq)?;
                skin_dual_quat(inf, &dq, pos, nrm, out_pos, out_nrm)
            }
        }
    }
}
