//! Evaluating a whole asset at one time: sample a clip, FK, morph and skin every mesh
//! instance. This is the reference the `rigstream asset pose` command prints and the
//! three.js comparison checks; the simulation uses the same jobs per character.

use rigstream_anim::glam::{Affine3A, Vec3, Vec4};
use rigstream_anim::{
    AnimError, DualQuat, SamplingCursor, SkinningMethod, Transform, apply_morph_targets,
    dual_quat_palette, local_to_model, sample_clip, skin_dual_quat, skin_linear, skin_rigid,
    skinning_palette,
};

use crate::Asset;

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
    let mut used_time = 0.0;
    // Stage 1: sample.
    if let Some(c) = clip.and_then(|c| asset.clips.get(c)) {
        used_time = if time.is_finite() {
            time.clamp(0.0, c.duration())
        } else {
            0.0
        };
        let mut cursor = SamplingCursor::new(c);
        sample_clip(
            c,
            sk,
            used_time,
            &mut cursor,
            &mut local,
            &mut morph_weights,
        )?;
    }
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
    let mut meshes = Vec::with_capacity(asset.meshes.len());
    for (i, m) in asset.meshes.iter().enumerate() {
        let prim = &m.primitive;
        let n = prim.vertex_count();
        let mut pos = vec![Vec3::ZERO; n];
        let mut nrm = vec![Vec3::ZERO; if prim.normals.is_some() { n } else { 0 }];
        let mut tan = vec![Vec4::ZERO; if prim.tangents.is_some() { n } else { 0 }];
        let weights = match m.morph_slot {
            Some(s) => {
                let slot = &sk.morph_slots()[s];
                let w = &morph_weights[slot.offset..slot.offset + slot.defaults.len()];
                let mut w = w.to_vec();
                w.resize(prim.morph_targets.len(), 0.0);
                w
            }
            None => vec![0.0; prim.morph_targets.len()],
        };
        apply_morph_targets(prim, &weights, &mut pos, &mut nrm, &mut tan)?;
        let mut out_pos = vec![Vec3::ZERO; n];
        let mut out_nrm = vec![Vec3::ZERO; nrm.len()];
        match (m.skin, &prim.influences) {
            (Some(s), Some(inf)) => match method {
                SkinningMethod::Linear => {
                    skin_linear(inf, &palettes[s], &pos, &nrm, &mut out_pos, &mut out_nrm)?
                }
                SkinningMethod::Rigid => {
                    skin_rigid(inf, &palettes[s], &pos, &nrm, &mut out_pos, &mut out_nrm)?
                }
                SkinningMethod::DualQuaternion => {
                    let mut dq = vec![DualQuat::IDENTITY; asset.skins[s].joints.len()];
                    dual_quat_palette(&asset.skins[s], &world, &mut dq)?;
                    skin_dual_quat(inf, &dq, &pos, &nrm, &mut out_pos, &mut out_nrm)?
                }
            },
            _ => {
                let m4 = world[m.joint as usize];
                let normal_m = m4.matrix3.inverse().transpose();
                for (o, p) in out_pos.iter_mut().zip(&pos) {
                    *o = m4.transform_point3(*p);
                }
                for (o, v) in out_nrm.iter_mut().zip(&nrm) {
                    *o = (normal_m * *v).normalize_or_zero();
                }
            }
        }
        meshes.push(DeformedMesh {
            instance: i,
            positions: out_pos,
            normals: out_nrm,
        });
    }
    Ok(EvaluatedPose {
        time: used_time,
        local,
        world,
        morph_weights,
        meshes,
    })
}
