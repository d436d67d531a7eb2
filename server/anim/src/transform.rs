//! A joint's local transform: translation, rotation, scale.

use glam::{Affine3A, Quat, Vec3};

/// A local joint transform (TRS), applied as scale, then rotation, then translation.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Transform {
    /// Translation relative to the parent joint.
    pub translation: Vec3,
    /// Rotation relative to the parent joint (unit quaternion).
    pub rotation: Quat,
    /// Non-uniform scale in the joint's own frame.
    pub scale: Vec3,
}

impl Default for Transform {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl Transform {
    /// The identity transform.
    pub const IDENTITY: Self = Self {
        translation: Vec3::ZERO,
        rotation: Quat::IDENTITY,
        scale: Vec3::ONE,
    };

    /// The transform as a 3×4 affine matrix (`T · R · S`).
    #[inline]
    pub fn to_affine(&self) -> Affine3A {
        Affine3A::from_scale_rotation_translation(self.scale, self.rotation, self.translation)
    }

    /// Whether every component is finite.
    pub fn is_finite(&self) -> bool {
        self.translation.is_finite() && self.rotation.is_finite() && self.scale.is_finite()
    }
}

/// `q / |q|` in `glam`'s scalar operation order, so the result equals `Quat::normalize` bit
/// for bit, with the square root inlined (glam's `libm` build calls out for every one).
#[inline]
pub fn normalize_quat(q: Quat) -> Quat {
    let inv = 1.0 / (q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w).sqrt();
    Quat::from_xyzw(q.x * inv, q.y * inv, q.z * inv, q.w * inv)
}

/// `glam`'s `Quat::lerp` (shortest-path normalised lerp, `(a·(1 − s) + ±b·s) / |…|`), bit for
/// bit, with the square root inlined.
#[inline]
pub fn lerp_quat(a: Quat, b: Quat, s: f32) -> Quat {
    let bias = if a.dot(b) >= 0.0 { 1.0 } else { -1.0 };
    normalize_quat(a * (1.0 - s) + (b * bias) * s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_quaternion_helpers_equal_glam_bit_for_bit() {
        let a = Quat::from_xyzw(0.3, -0.2, 0.9, 0.1);
        let b = Quat::from_euler(glam::EulerRot::YXZ, 2.0, -0.7, 0.3);
        assert_eq!(normalize_quat(a).to_array(), a.normalize().to_array());
        for s in [0.0, 0.1, 0.5, 0.77, 1.0] {
            let (a, b) = (a.normalize(), -b);
            assert_eq!(lerp_quat(a, b, s).to_array(), a.lerp(b, s).to_array());
        }
    }
}
