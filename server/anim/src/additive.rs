//! Additive layers: a pose stored as its difference to a reference pose, added on top of
//! another pose with a weight (a limp over a walk, breathing over anything).

use glam::Quat;

use crate::{AnimError, Transform};

/// Computes `delta` so that applying it to `reference` with weight 1 gives `pose`:
/// translation `p − r`, rotation `r⁻¹·p`, scale `p / r` (component-wise).
///
/// # Errors
/// [`AnimError::LengthMismatch`] when the three slices differ in length.
pub fn make_additive(
    pose: &[Transform],
    reference: &[Transform],
    delta: &mut [Transform],
) -> Result<(), AnimError> {
    lengths(pose.len(), reference.len(), delta.len())?;
    for ((d, p), r) in delta.iter_mut().zip(pose).zip(reference) {
        let safe = glam::Vec3::select(r.scale.cmpne(glam::Vec3::ZERO), r.scale, glam::Vec3::ONE);
        *d = Transform {
            translation: p.translation - r.translation,
            rotation: (r.rotation.conjugate() * p.rotation).normalize(),
            scale: p.scale / safe,
        };
    }
    Ok(())
}

/// Adds `delta` to `pose` in place with `weight` (per joint multiplied by `mask` if given):
/// translation `+= w·Δt`, rotation `= r · nlerp(identity, Δq, w)`, scale `*= lerp(1, Δs, w)`.
///
/// # Errors
/// [`AnimError::LengthMismatch`] when the slices differ in length.
pub fn apply_additive(
    pose: &mut [Transform],
    delta: &[Transform],
    weight: f32,
    mask: Option<&[f32]>,
) -> Result<(), AnimError> {
    lengths(
        pose.len(),
        delta.len(),
        mask.map_or(pose.len(), <[f32]>::len),
    )?;
    let weight = if weight.is_finite() { weight } else { 0.0 };
    for (j, (p, d)) in pose.iter_mut().zip(delta).enumerate() {
        let w = weight * mask.map_or(1.0, |m| m[j]);
        if w == 0.0 {
            continue;
        }
        let dq = if d.rotation.w < 0.0 {
            -d.rotation
        } else {
            d.rotation
        };
        let q = Quat::IDENTITY.lerp(dq, w).normalize();
        p.translation += d.translation * w;
        p.rotation = (p.rotation * q).normalize();
        p.scale *= glam::Vec3::ONE.lerp(d.scale, w);
    }
    Ok(())
}

fn lengths(a: usize, b: usize, c: usize) -> Result<(), AnimError> {
    for got in [b, c] {
        if got != a {
            return Err(AnimError::LengthMismatch {
                what: "additive pose",
                expected: a,
                got,
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    #[test]
    fn full_weight_additive_reproduces_source_on_reference() {
        let reference = vec![Transform {
            translation: Vec3::new(1.0, 2.0, 3.0),
            rotation: Quat::from_rotation_x(0.3),
            scale: Vec3::ONE,
        }];
        let limp = vec![Transform {
            translation: Vec3::new(1.0, 1.9, 3.0),
            rotation: Quat::from_rotation_x(0.3) * Quat::from_rotation_z(0.2),
            scale: Vec3::ONE,
        }];
        let mut delta = vec![Transform::IDENTITY];
        make_additive(&limp, &reference, &mut delta).unwrap();
        let mut p = reference.clone();
        apply_additive(&mut p, &delta, 1.0, None).unwrap();
        assert!((p[0].translation - limp[0].translation).length() < 1e-6);
        assert!(p[0].rotation.angle_between(limp[0].rotation) < 1e-5);
    }

    #[test]
    fn half_weight_is_half_the_offset_and_mask_zero_is_untouched() {
        let delta = vec![
            Transform {
                translation: Vec3::new(0.0, -0.2, 0.0),
                rotation: Quat::from_rotation_z(0.4),
                scale: Vec3::ONE,
            };
            2
        ];
        let mut p = vec![Transform::IDENTITY; 2];
        apply_additive(&mut p, &delta, 0.5, Some(&[1.0, 0.0])).unwrap();
        assert!((p[0].translation.y + 0.1).abs() < 1e-6);
        assert!(p[0].rotation.angle_between(Quat::from_rotation_z(0.2)) < 2e-3);
        assert_eq!(p[1], Transform::IDENTITY);
    }
}
