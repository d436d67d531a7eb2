//! Morph targets: `v' = v + Σ wᵢ·Δᵢ`, applied before skinning.

use glam::{Vec3, Vec4};

use crate::error::check;
use crate::{AnimError, MeshPrimitive};

/// Applies the primitive's morph targets with `weights` (one per target) to its positions,
/// normals and tangents, writing into the outputs. Only targets with a non-zero weight are
/// touched. Outputs for attributes the primitive lacks may be empty.
///
/// # Errors
/// [`AnimError::LengthMismatch`] for a weight count other than the target count or an output
/// of the wrong size.
pub fn apply_morph_targets(
    mesh: &MeshPrimitive,
    weights: &[f32],
    out_positions: &mut [Vec3],
    out_normals: &mut [Vec3],
    out_tangents: &mut [Vec4],
) -> Result<(), AnimError> {
    let n = mesh.vertex_count();
    check("morph weights", mesh.morph_targets.len(), weights.len())?;
    check("morphed positions", n, out_positions.len())?;
    out_positions.copy_from_slice(&mesh.positions);
    if let Some(normals) = &mesh.normals {
        check("morphed normals", n, out_normals.len())?;
        out_normals.copy_from_slice(normals);
    }
    if let Some(tangents) = &mesh.tangents {
        check("morphed tangents", n, out_tangents.len())?;
        out_tangents.copy_from_slice(tangents);
    }
    for (target, &w) in mesh.morph_targets.iter().zip(weights) {
        if w == 0.0 || !w.is_finite() {
            continue;
        }
        if let Some(d) = &target.positions {
            out_positions
                .iter_mut()
                .zip(d)
                .for_each(|(o, d)| *o += *d * w);
        }
        if let (Some(d), Some(_)) = (&target.normals, &mesh.normals) {
            out_normals
                .iter_mut()
                .zip(d)
                .for_each(|(o, d)| *o += *d * w);
        }
        if let (Some(d), Some(_)) = (&target.tangents, &mesh.tangents) {
            out_tangents
                .iter_mut()
                .zip(d)
                .for_each(|(o, d)| *o += (*d * w).extend(0.0));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::MorphTarget;

    #[test]
    fn weighted_sum_of_deltas() {
        let mesh = MeshPrimitive {
            positions: vec![Vec3::ZERO, Vec3::X],
            normals: Some(vec![Vec3::Y; 2]),
            morph_targets: vec![
                MorphTarget {
                    positions: Some(vec![Vec3::Y, Vec3::Y]),
                    normals: Some(vec![Vec3::X, Vec3::ZERO]),
                    ..Default::default()
                },
                MorphTarget {
                    positions: Some(vec![Vec3::Z, Vec3::ZERO]),
                    ..Default::default()
                },
            ],
            ..Default::default()
        };
        let mut p = vec![Vec3::ZERO; 2];
        let mut n = vec![Vec3::ZERO; 2];
        apply_morph_targets(&mesh, &[0.5, 2.0], &mut p, &mut n, &mut []).unwrap();
        assert_eq!(p[0], Vec3::new(0.0, 0.5, 2.0));
        assert_eq!(p[1], Vec3::new(1.0, 0.5, 0.0));
        assert_eq!(n[0], Vec3::new(0.5, 1.0, 0.0));
        assert!(apply_morph_targets(&mesh, &[0.5], &mut p, &mut n, &mut []).is_err());
    }
}
