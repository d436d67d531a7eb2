//! Blending poses by weight, with optional per-joint weights from subtree masks.

use glam::{Quat, Vec3};

use crate::error::check;
use crate::transform::normalize_quat;
use crate::{AnimError, Skeleton, Transform};

/// Per-joint weights in `[0, 1]`, usually built from subtree roots named on the skeleton
/// (e.g. `["LeftShoulder", "RightShoulder"]` to wave the arms over a walk).
#[derive(Debug, Clone, PartialEq)]
pub struct JointMask {
    weights: Vec<f32>,
}

impl JointMask {
    /// A mask with weight 1 on every joint at or below any of `roots`, 0 elsewhere.
    ///
    /// # Errors
    /// [`MaskError::UnknownJoint`] naming the first root that is not a joint.
    pub fn from_subtrees(skeleton: &Skeleton, roots: &[&str]) -> Result<Self, MaskError> {
        let mut root_ids = Vec::with_capacity(roots.len());
        for name in roots {
            match skeleton.find(name) {
                Some(i) => root_ids.push(i),
                None => return Err(MaskError::UnknownJoint((*name).to_string())),
            }
        }
        let mut weights = vec![0.0; skeleton.joint_count()];
        // Parents come first, so one pass propagates membership down the tree.
        for j in 0..skeleton.joint_count() {
            let inherited = skeleton.parent(j).map(|p| weights[p]).unwrap_or(0.0);
            weights[j] = if root_ids.contains(&j) {
                1.0
            } else {
                inherited
            };
        }
        Ok(Self { weights })
    }

    /// A mask from explicit weights (one per joint, clamped to `[0, 1]`).
    pub fn from_weights(weights: Vec<f32>) -> Self {
        Self {
            weights: weights
                .into_iter()
                .map(|w| {
                    if w.is_finite() {
                        w.clamp(0.0, 1.0)
                    } else {
                        0.0
                    }
                })
                .collect(),
        }
    }

    /// The weight of each joint.
    pub fn weights(&self) -> &[f32] {
        &self.weights
    }
}

/// A mask named a joint the skeleton does not have.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum MaskError {
    /// To fix: use a joint name from `rigstream asset inspect`.
    #[error("mask names joint `{0}`, which the skeleton does not have")]
    UnknownJoint(String),
}

/// One input of [`blend_poses`].
#[derive(Debug, Clone, Copy)]
pub struct BlendLayer<'a> {
    /// The local pose to blend in.
    pub pose: &'a [Transform],
    /// The layer's weight (≥ 0).
    pub weight: f32,
    /// Optional per-joint weights multiplied with `weight`.
    pub mask: Option<&'a JointMask>,
}

/// Weight below which the rest pose fills in, so a joint never ends up undefined.
pub const BLEND_THRESHOLD: f32 = 0.1;

/// Blends `layers` into `out` by normalised weight.
///
/// Translations and scales are weighted averages; rotations are a weighted sum of
/// quaternions flipped into the first layer's hemisphere and normalised (nlerp blending, as
/// ozz and most engines do). Where a joint's total weight is below [`BLEND_THRESHOLD`] the
/// rest pose makes up the difference. `weights_scratch` holds one float per joint (caller
/// owned, so the job does not allocate).
///
/// # Errors
/// [`AnimError::LengthMismatch`] when a pose, mask, `out` or the scratch does not match the
/// rest pose's length.
pub fn blend_poses(
    layers: &[BlendLayer<'_>],
    rest: &[Transform],
    weights_scratch: &mut [f32],
    out: &mut [Transform],
) -> Result<(), AnimError> {
    validate(layers, rest.len(), weights_scratch.len(), out.len())?;
    clear(out, weights_scratch);
    for layer in layers {
        accumulate_layer(layer, weights_scratch, out);
    }
    finish(rest, weights_scratch, out);
    Ok(())
}

/// A blend weight as [`blend_poses`] takes it: not finite or negative counts as 0 (the
/// plane and batched blends share the rule).
#[inline]
pub(crate) fn usable_weight(weight: f32) -> f32 {
    if weight.is_finite() {
        weight.max(0.0)
    } else {
        0.0
    }
}

/// Every pose, mask, the scratch and `out` hold one entry per joint of the rest pose.
fn validate(
    layers: &[BlendLayer<'_>],
    n: usize,
    scratch_len: usize,
    out_len: usize,
) -> Result<(), AnimError> {
    check("blend output", n, out_len)?;
    check("blend weight scratch", n, scratch_len)?;
    for layer in layers {
        check("blend layer pose", n, layer.pose.len())?;
        if let Some(m) = layer.mask {
            check("blend layer mask", n, m.weights.len())?;
        }
    }
    Ok(())
}

/// Zero sums and zero weights, before any layer is added.
fn clear(out: &mut [Transform], weights: &mut [f32]) {
    out.fill(Transform {
        translation: Vec3::ZERO,
        rotation: Quat::from_xyzw(0.0, 0.0, 0.0, 0.0),
        scale: Vec3::ZERO,
    });
    weights.fill(0.0);
}

/// One layer into the sums: each joint at the layer's weight times its mask weight, joints
/// the mask leaves at 0 untouched.
fn accumulate_layer(layer: &BlendLayer<'_>, weights: &mut [f32], out: &mut [Transform]) {
    let w = usable_weight(layer.weight);
    if w == 0.0 {
        return;
    }
    let mask = layer.mask.map(JointMask::weights);
    for (j, ((o, acc), p)) in out
        .iter_mut()
        .zip(weights.iter_mut())
        .zip(layer.pose)
        .enumerate()
    {
        // Without a mask every joint takes `w` (positive, so always added).
        let jw = mask.map_or(w, |m| w * m[j]);
        if jw > 0.0 {
            accumulate(o, acc, p, jw);
        }
    }
}

/// The rest pose fills in where a joint's weight is short of [`BLEND_THRESHOLD`]; then the
/// sums are divided by the weight and rotations normalised.
fn finish(rest: &[Transform], weights: &[f32], out: &mut [Transform]) {
    for ((o, &acc), r) in out.iter_mut().zip(weights).zip(rest) {
        let mut total = acc;
        if total < BLEND_THRESHOLD {
            accumulate(o, &mut total, r, BLEND_THRESHOLD - acc);
        }
        let inv = 1.0 / total;
        o.translation *= inv;
        o.scale *= inv;
        o.rotation = normalize_quat(o.rotation);
    }
}

#[inline]
fn accumulate(o: &mut Transform, acc: &mut f32, p: &Transform, w: f32) {
    let q = if *acc > 0.0 && o.rotation.dot(p.rotation) < 0.0 {
        -p.rotation
    } else {
        p.rotation
    };
    o.translation += p.translation * w;
    o.scale += p.scale * w;
    o.rotation += q * w;
    *acc += w;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::NO_PARENT;

    fn pose(x: f32, angle: f32) -> Vec<Transform> {
        vec![
            Transform {
                translation: Vec3::new(x, 0.0, 0.0),
                rotation: Quat::from_rotation_y(angle),
                scale: Vec3::ONE,
            };
            3
        ]
    }

    #[test]
    fn equal_weights_average_translation_and_rotation() {
        let (a, b) = (pose(0.0, 0.0), pose(2.0, 1.0));
        let rest = vec![Transform::IDENTITY; 3];
        let mut out = rest.clone();
        let mut scratch = vec![0.0; 3];
        let layers = equal_layers(&a, &b);
        blend_poses(&layers, &rest, &mut scratch, &mut out).unwrap();
        assert!((out[0].translation.x - 1.0).abs() < 1e-6);
        assert!(out[0].rotation.angle_between(Quat::from_rotation_y(0.5)) < 1e-5);
    }

    /// Two unmasked layers of weight 1.
    fn equal_layers<'a>(a: &'a [Transform], b: &'a [Transform]) -> [BlendLayer<'a>; 2] {
        [a, b].map(|pose| BlendLayer {
            pose,
            weight: 1.0,
            mask: None,
        })
    }

    #[test]
    fn opposite_hemisphere_quaternions_blend_shortest_way() {
        let a = pose(0.0, 0.2);
        let mut b = pose(0.0, 0.4);
        for t in &mut b {
            t.rotation = -t.rotation;
        }
        let rest = vec![Transform::IDENTITY; 3];
        let (mut out, mut scratch) = (rest.clone(), vec![0.0; 3]);
        let layers = equal_layers(&a, &b);
        blend_poses(&layers, &rest, &mut scratch, &mut out).unwrap();
        assert!(out[1].rotation.angle_between(Quat::from_rotation_y(0.3)) < 1e-5);
    }

    #[test]
    fn mask_limits_overlay_to_subtree() {
        let sk = Skeleton::new(
            vec!["hips".into(), "arm".into(), "leg".into()],
            vec![NO_PARENT, 0, 0],
            vec![Transform::IDENTITY; 3],
        )
        .unwrap();
        let mask = JointMask::from_subtrees(&sk, &["arm"]).unwrap();
        assert_eq!(mask.weights(), &[0.0, 1.0, 0.0]);
        let (walk, wave) = (pose(0.0, 0.0), pose(5.0, 0.0));
        let (mut out, mut scratch) = (vec![Transform::IDENTITY; 3], vec![0.0; 3]);
        let layers = [
            BlendLayer {
                pose: &walk,
                weight: 0.0001,
                mask: None,
            },
            BlendLayer {
                pose: &wave,
                weight: 1.0,
                mask: Some(&mask),
            },
        ];
        blend_poses(&layers, sk.rest_pose(), &mut scratch, &mut out).unwrap();
        assert!(
            (out[1].translation.x - 5.0).abs() < 1e-3,
            "arm follows the overlay"
        );
        assert!(out[2].translation.x.abs() < 1e-6, "leg keeps the base");
        assert!(matches!(
            JointMask::from_subtrees(&sk, &["tail"]),
            Err(MaskError::UnknownJoint(_))
        ));
    }

    #[test]
    fn zero_weight_falls_back_to_rest() {
        let a = pose(3.0, 1.0);
        let rest = vec![Transform::IDENTITY; 3];
        let (mut out, mut scratch) = (rest.clone(), vec![0.0; 3]);
        let layers = [BlendLayer {
            pose: &a,
            weight: 0.0,
            mask: None,
        }];
        blend_poses(&layers, &rest, &mut scratch, &mut out).unwrap();
        assert_eq!(out[0].translation, Vec3::ZERO);
    }

    #[test]
    fn mismatched_lengths_are_errors() {
        let a = pose(0.0, 0.0);
        let rest = vec![Transform::IDENTITY; 2];
        let (mut out, mut scratch) = (rest.clone(), vec![0.0; 2]);
        let layers = [BlendLayer {
            pose: &a,
            weight: 1.0,
            mask: None,
        }];
        assert!(blend_poses(&layers, &rest, &mut scratch, &mut out).is_err());
    }
}
