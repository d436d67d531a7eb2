//! Skinning palettes: per skin joint `model × inverse bind`, as 3×4 matrices and as dual
//! quaternions.

use glam::{Affine3A, Mat4, Quat, Vec3};

use crate::columns::Columns;
use crate::{AnimError, Skin};

/// Computes the 3×4 skinning matrices `model[skin.joints[i]] · inverse_bind[i]`.
///
/// # Errors
/// [`AnimError::LengthMismatch`] when `out` does not have one entry per skin joint,
/// [`AnimError::IndexOutOfRange`] when the skin names a joint past `model`.
pub fn skinning_palette(
    skin: &Skin,
    model: &[Affine3A],
    out: &mut [Affine3A],
) -> Result<(), AnimError> {
    validate(skin, model.len(), out.len())?;
    for ((o, &j), ibm) in out.iter_mut().zip(&skin.joints).zip(&skin.inverse_bind) {
        *o = Columns::from_affine(&model[j as usize])
            .mul(&Columns::from_affine(&affine_of(ibm)))
            .to_affine();
    }
    Ok(())
}

/// The 3×4 part of a 4×4 matrix (the last row of skinning matrices is `0 0 0 1`).
#[inline]
pub fn affine_of(m: &Mat4) -> Affine3A {
    Affine3A::from_mat4(*m)
}

/// A matrix as 12 floats, three rows of four (row-major 3×4): what GPUs take as
/// `array<vec4<f32>, 3>` per bone.
pub fn rows_3x4(m: &Affine3A) -> [f32; 12] {
    let c = m.to_cols_array();
    // cols: x(0..3) y(3..6) z(6..9) t(9..12)
    [
        c[0], c[3], c[6], c[9], c[1], c[4], c[7], c[10], c[2], c[5], c[8], c[11],
    ]
}

/// A rigid transform as a unit dual quaternion `real + ε·dual`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DualQuat {
    /// The rotation.
    pub real: Quat,
    /// Half the translation times the rotation: `0.5 · (t, 0) · real`.
    pub dual: Quat,
}

impl DualQuat {
    /// The identity.
    pub const IDENTITY: Self = Self {
        real: Quat::IDENTITY,
        dual: Quat::from_xyzw(0.0, 0.0, 0.0, 0.0),
    };

    /// From a rotation and a translation.
    pub fn from_rotation_translation(r: Quat, t: Vec3) -> Self {
        let tq = Quat::from_xyzw(t.x, t.y, t.z, 0.0);
        Self {
            real: r,
            dual: (tq * r) * 0.5,
        }
    }

    /// From the rigid part of an affine matrix (scale and shear are dropped: dual-quaternion
    /// skinning is for rigid joint transforms; use linear blend skinning for scaled rigs).
    pub fn from_affine(m: &Affine3A) -> Self {
        let (_, r, t) = m.to_scale_rotation_translation();
        Self::from_rotation_translation(r.normalize(), t)
    }

    /// The translation this dual quaternion encodes.
    pub fn translation(&self) -> Vec3 {
        let t = (self.dual * 2.0) * self.real.conjugate();
        Vec3::new(t.x, t.y, t.z)
    }

    /// Transforms a point (the dual quaternion must be normalised).
    #[inline]
    pub fn transform_point(&self, p: Vec3) -> Vec3 {
        self.real * p + self.translation()
    }
}

/// Computes the dual-quaternion palette from model-space joints (see
/// [`DualQuat::from_affine`] for scale handling).
///
/// # Errors
/// As [`skinning_palette`].
pub fn dual_quat_palette(
    skin: &Skin,
    model: &[Affine3A],
    out: &mut [DualQuat],
) -> Result<(), AnimError> {
    validate(skin, model.len(), out.len())?;
    for ((o, &j), ibm) in out.iter_mut().zip(&skin.joints).zip(&skin.inverse_bind) {
        *o = DualQuat::from_affine(&(model[j as usize] * affine_of(ibm)));
    }
    Ok(())
}

pub(crate) fn validate(skin: &Skin, model_len: usize, out_len: usize) -> Result<(), AnimError> {
    if out_len != skin.joints.len() || skin.inverse_bind.len() != skin.joints.len() {
        return Err(AnimError::LengthMismatch {
            what: "palette output",
            expected: skin.joints.len(),
            got: out_len.min(skin.inverse_bind.len()),
        });
    }
    if let Some(&j) = skin.joints.iter().find(|&&j| j as usize >= model_len) {
        return Err(AnimError::IndexOutOfRange {
            what: "skin joint",
            index: j as usize,
            len: model_len,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dual_quat_matches_matrix_for_rigid_transforms() {
        let r = Quat::from_euler(glam::EulerRot::YXZ, 0.3, -1.1, 2.0);
        let t = Vec3::new(1.0, -2.0, 0.5);
        let m = Affine3A::from_rotation_translation(r, t);
        let dq = DualQuat::from_affine(&m);
        let p = Vec3::new(0.2, 0.7, -3.0);
        assert!((dq.transform_point(p) - m.transform_point3(p)).length() < 1e-5);
    }

    #[test]
    fn palette_is_model_times_inverse_bind() {
        let bind = Mat4::from_translation(Vec3::new(0.0, 1.0, 0.0));
        let skin = Skin {
            name: None,
            joints: vec![0],
            inverse_bind: vec![bind.inverse()],
        };
        let model = vec![Affine3A::from_mat4(bind)];
        let mut out = vec![Affine3A::ZERO; 1];
        skinning_palette(&skin, &model, &mut out).unwrap();
        assert!(
            out[0].abs_diff_eq(Affine3A::IDENTITY, 1e-6),
            "bind pose gives identity"
        );
        let rows = rows_3x4(&Affine3A::from_translation(Vec3::new(1.0, 2.0, 3.0)));
        assert_eq!(rows[3], 1.0);
        assert_eq!(rows[7], 2.0);
        assert_eq!(rows[11], 3.0);
        let mut none: Vec<Affine3A> = vec![];
        assert!(skinning_palette(&skin, &[], &mut none).is_err());
    }
}
