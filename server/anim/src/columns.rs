//! Affine transforms as four SIMD columns, for the matrix products of forward kinematics and
//! skinning palettes.
//!
//! The workspace builds `glam` with `scalar-math` (rapier's cross-platform determinism needs
//! it), which makes every `Affine3A` product scalar. [`Columns`] does the same products four
//! lanes at a time with `wide` (SSE2 on x86-64, NEON on arm64, scalar elsewhere), in exactly
//! `glam`'s operation order, so the results are bit-identical to `Affine3A * Affine3A`.

use glam::{Affine3A, Vec3A};
use wide::f32x4;

/// An affine transform as its three basis columns and its translation (the fourth lane of
/// each is unused).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Columns {
    x: f32x4,
    y: f32x4,
    z: f32x4,
    t: f32x4,
}

#[inline(always)]
fn lanes(v: Vec3A) -> f32x4 {
    f32x4::new([v.x, v.y, v.z, 0.0])
}

#[inline(always)]
fn vec3a(v: f32x4) -> Vec3A {
    let a = v.to_array();
    Vec3A::new(a[0], a[1], a[2])
}

impl Columns {
    /// From a `glam` affine.
    #[inline(always)]
    pub fn from_affine(m: &Affine3A) -> Self {
        Self {
            x: lanes(m.matrix3.x_axis),
            y: lanes(m.matrix3.y_axis),
            z: lanes(m.matrix3.z_axis),
            t: lanes(m.translation),
        }
    }

    /// From the three basis columns and the translation.
    #[inline(always)]
    pub fn from_cols(x: [f32; 3], y: [f32; 3], z: [f32; 3], t: [f32; 3]) -> Self {
        let c = |v: [f32; 3]| f32x4::new([v[0], v[1], v[2], 0.0]);
        Self {
            x: c(x),
            y: c(y),
            z: c(z),
            t: c(t),
        }
    }

    /// Back to a `glam` affine.
    #[inline(always)]
    pub fn to_affine(self) -> Affine3A {
        Affine3A::from_cols(vec3a(self.x), vec3a(self.y), vec3a(self.z), vec3a(self.t))
    }

    /// `self · v` for a direction (the 3×3 part), as `glam`'s `Mat3A * Vec3A`:
    /// `(x·v.x + y·v.y) + z·v.z`.
    #[inline(always)]
    fn rotate(&self, v: f32x4) -> f32x4 {
        let a = v.to_array();
        self.x * f32x4::splat(a[0]) + self.y * f32x4::splat(a[1]) + self.z * f32x4::splat(a[2])
    }

    /// The product `self · rhs` (apply `rhs`, then `self`), as `glam`'s `Affine3A * Affine3A`.
    #[inline(always)]
    pub fn mul(&self, rhs: &Self) -> Self {
        Self {
            x: self.rotate(rhs.x),
            y: self.rotate(rhs.y),
            z: self.rotate(rhs.z),
            t: self.rotate(rhs.t) + self.t,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::{Quat, Vec3};

    #[test]
    fn products_equal_glam_bit_for_bit() {
        let a = Affine3A::from_scale_rotation_translation(
            Vec3::new(1.1, 0.9, 1.3),
            Quat::from_euler(glam::EulerRot::XYZ, 0.3, -1.2, 2.1),
            Vec3::new(0.25, -3.0, 7.5),
        );
        let b = Affine3A::from_scale_rotation_translation(
            Vec3::new(0.7, 1.0, 2.0),
            Quat::from_euler(glam::EulerRot::ZYX, -0.8, 0.4, 0.05),
            Vec3::new(-1.0, 0.125, 3.3),
        );
        let ours = Columns::from_affine(&a)
            .mul(&Columns::from_affine(&b))
            .to_affine();
        let theirs = a * b;
        assert_eq!(ours.to_cols_array(), theirs.to_cols_array());
    }
}
