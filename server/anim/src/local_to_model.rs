//! Local-to-model: combining each joint's local transform with its parent's (forward
//! kinematics), one pass over the parents-first joint order.

use glam::Affine3A;

use crate::columns::Columns;
use crate::{AnimError, NO_PARENT, Skeleton, Transform};

/// Computes model-space transforms: `model[j] = model[parent(j)] · local[j]`, roots
/// multiplied by `root` (the character's world transform, or identity for model space).
///
/// # Errors
/// [`AnimError::LengthMismatch`] when `local` or `out` does not have one entry per joint.
pub fn local_to_model(
    skeleton: &Skeleton,
    local: &[Transform],
    root: &Affine3A,
    out: &mut [Affine3A],
) -> Result<(), AnimError> {
    let n = skeleton.joint_count();
    for (what, got) in [("local pose", local.len()), ("model output", out.len())] {
        if got != n {
            return Err(AnimError::LengthMismatch {
                what,
                expected: n,
                got,
            });
        }
    }
    let parents = skeleton.parents();
    let root = Columns::from_affine(root);
    for j in 0..n {
        let l = Columns::from_affine(&local[j].to_affine());
        let p = parents[j];
        // Parents precede children (checked when the skeleton was built), so out[p] is ready.
        let parent = if p == NO_PARENT {
            root
        } else {
            Columns::from_affine(&out[p as usize])
        };
        out[j] = parent.mul(&l).to_affine();
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::{Quat, Vec3};

    #[test]
    fn chain_composes_parent_first() {
        let rest = vec![
            Transform {
                translation: Vec3::new(0.0, 1.0, 0.0),
                rotation: Quat::from_rotation_z(std::f32::consts::FRAC_PI_2),
                scale: Vec3::ONE,
            },
            Transform {
                translation: Vec3::new(1.0, 0.0, 0.0),
                ..Transform::IDENTITY
            },
        ];
        let sk = Skeleton::new(vec!["a".into(), "b".into()], vec![NO_PARENT, 0], rest).unwrap();
        let mut out = vec![Affine3A::IDENTITY; 2];
        local_to_model(&sk, sk.rest_pose(), &Affine3A::IDENTITY, &mut out).unwrap();
        // b is 1 along a's rotated x axis, i.e. +y from a.
        assert!((out[1].translation - glam::Vec3A::new(0.0, 2.0, 0.0)).length() < 1e-6);
        let mut short = vec![Affine3A::IDENTITY; 1];
        assert!(local_to_model(&sk, sk.rest_pose(), &Affine3A::IDENTITY, &mut short).is_err());
    }
}
