//! Posing an imported asset for a render without the simulation: sample one clip at a time,
//! forward kinematics, placed in the scene (what `rigstream render ASSET --clip` and the
//! tests draw).

use rigstream_anim::glam::Affine3A;
use rigstream_anim::{SamplingCursor, local_to_model, sample_clip};
use rigstream_assets::Asset;

use crate::{AssetHandle, Instance, RenderError};

/// `asset` with clip `clip` (or its rest pose) at `time` seconds (clamped to the clip),
/// placed by `place`.
///
/// # Errors
/// [`RenderError::BadRequest`] for a clip index past the asset's clips or a pose the core
/// refuses.
pub fn pose_instance(
    asset: &Asset,
    handle: AssetHandle,
    clip: Option<usize>,
    time: f32,
    place: Affine3A,
) -> Result<Instance, RenderError> {
    let sk = &asset.skeleton;
    let mut local = sk.rest_pose().to_vec();
    let mut morph_weights = sk.default_morph_weights();
    if let Some(c) = clip {
        let c = asset.clips.get(c).ok_or_else(|| {
            RenderError::BadRequest(format!(
                "clip {c}: `{}` has {} clips",
                asset.name,
                asset.clips.len()
            ))
        })?;
        let t = if time.is_finite() {
            time.clamp(0.0, c.duration())
        } else {
            0.0
        };
        let mut cursor = SamplingCursor::new(c);
        sample_clip(c, sk, t, &mut cursor, &mut local, &mut morph_weights)
            .map_err(|e| RenderError::BadRequest(e.to_string()))?;
    }
    let mut joints = vec![Affine3A::IDENTITY; sk.joint_count()];
    local_to_model(sk, &local, &place, &mut joints)
        .map_err(|e| RenderError::BadRequest(e.to_string()))?;
    Ok(Instance {
        asset: handle,
        joints,
        morph_weights,
    })
}

/// A character of the simulation as an instance: its local pose through forward kinematics,
/// placed by its world transform, with its morph weights.
///
/// # Errors
/// [`RenderError::BadRequest`] when the pose does not fit the skeleton.
pub fn instance_from_pose(
    handle: AssetHandle,
    skeleton: &rigstream_anim::Skeleton,
    local: &[rigstream_anim::Transform],
    place: Affine3A,
    morph_weights: &[f32],
) -> Result<Instance, RenderError> {
    let mut joints = vec![Affine3A::IDENTITY; skeleton.joint_count()];
    local_to_model(skeleton, local, &place, &mut joints)
        .map_err(|e| RenderError::BadRequest(e.to_string()))?;
    Ok(Instance {
        asset: handle,
        joints,
        morph_weights: morph_weights.to_vec(),
    })
}
