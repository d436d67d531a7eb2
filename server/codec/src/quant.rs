//! Quantisation and dequantisation of one value. The dequantisation formulas are the
//! format: every decoder evaluates them with the same f32 operations in the same order
//! (no fused multiply-add), so decoded values agree to the bit.

use rigstream_anim::glam::Quat;

use crate::layout::{HALF_RANGE, Layout};

/// Largest magnitude of a translation, scale or weight grid index.
pub const MAX_LINEAR_INDEX: i32 = 1 << 30;

/// Bits of the fine grid every coded rotation lives on: a component is
/// `f32(x) * rot_step(FINE_BITS) - 1/√2` with `x` in `0..2^24`.
pub const FINE_BITS: u8 = 24;

/// The component a smallest-three encoding of `q` drops, and the sign that makes it
/// non-negative. Keeps `prev` while its component is still ≥ 0.5 and the others fit the
/// grid (hysteresis, so the index rarely changes between frames).
#[inline]
pub fn rotation_index(q: Quat, prev: Option<u8>) -> (u8, f32) {
    let a = q.to_array();
    let mut idx = 0;
    for i in 1..4 {
        if a[i].abs() > a[idx].abs() {
            idx = i;
        }
    }
    if let Some(p) = prev {
        let p = p as usize;
        let mut fits = true;
        for (i, c) in a.iter().enumerate() {
            fits &= i == p || c.abs() <= HALF_RANGE;
        }
        if a[p].abs() >= 0.5 && fits {
            idx = p;
        }
    }
    (idx as u8, if a[idx] < 0.0 { -1.0 } else { 1.0 })
}

/// The kept components of `q` (dropping `idx`, times `sign`) as unrounded positions on the
/// grid of `bits` bits.
#[inline]
pub fn grid_position(q: Quat, idx: u8, sign: f32, bits: u8) -> [f32; 3] {
    let inv_step = Layout::inv_rot_step(bits);
    let a = q.to_array();
    let mut out = [0f32; 3];
    let mut o = 0;
    for (i, &c) in a.iter().enumerate() {
        if i != idx as usize {
            out[o] = (c * sign + HALF_RANGE) * inv_step;
            o += 1;
        }
    }
    out
}

/// Smallest-three quantisation of a unit quaternion on a grid of `bits` bits per
/// component: the dropped index ([`rotation_index`]) and the three rounded grid indices
/// (components in increasing index order).
pub fn quantise_rotation(q: Quat, prev: Option<u8>, bits: u8) -> (u8, [i32; 3]) {
    let (idx, sign) = rotation_index(q, prev);
    let g = grid_position(q, idx, sign, bits);
    let max = (1i32 << bits) - 1;
    // Non-negative before the clamp, so truncating `+ 0.5` rounds (and is cheaper than
    // `round`, a library call without SSE4.1).
    (idx, g.map(|v| ((v + 0.5) as i32).clamp(0, max)))
}

/// The decoded quaternion of a smallest-three triple: each component is
/// `f32(i) * step - 1/√2` and the dropped one `sqrt(max(0, 1 - ((a*a + b*b) + c*c)))`.
#[inline]
pub fn dequantise_rotation(idx: u8, ints: [i32; 3], bits: u8) -> Quat {
    let step = Layout::rot_step(bits);
    let c0 = ints[0] as f32 * step - HALF_RANGE;
    let c1 = ints[1] as f32 * step - HALF_RANGE;
    let c2 = ints[2] as f32 * step - HALF_RANGE;
    let w = (1.0 - ((c0 * c0 + c1 * c1) + c2 * c2)).max(0.0).sqrt();
    let q = match idx {
        0 => [w, c0, c1, c2],
        1 => [c0, w, c1, c2],
        2 => [c0, c1, w, c2],
        _ => [c0, c1, c2, w],
    };
    Quat::from_array(q)
}

/// Grid index of a linear value: `round((value - origin) / step)`, or `None` when it is not
/// finite or beyond ±[`MAX_LINEAR_INDEX`].
#[inline]
pub fn quantise_linear(value: f32, origin: f32, step: f32) -> Option<i32> {
    let x = (value - origin) / step;
    // NaN fails the comparison; `as` truncates toward zero, so add ±0.5 to round.
    (x.abs() <= MAX_LINEAR_INDEX as f32).then(|| (x + 0.5f32.copysign(x)) as i32)
}

/// The decoded linear value: `origin + f32(i) * step`.
#[inline]
pub fn dequantise_linear(i: i32, origin: f32, step: f32) -> f32 {
    origin + i as f32 * step
}

#[cfg(test)]
mod tests {
    use super::*;
    use rigstream_anim::glam::{DQuat, Vec3};

    /// Angle between two rotations, computed in f64 from the relative rotation's vector
    /// part (`acos` of a dot product near 1 is useless in f32).
    fn angle(a: Quat, b: Quat) -> f64 {
        let f =
            |q: Quat| DQuat::from_xyzw(q.x.into(), q.y.into(), q.z.into(), q.w.into()).normalize();
        let r = f(a).conjugate() * f(b);
        2.0 * r.xyz().length().atan2(r.w.abs())
    }

    #[test]
    fn rotation_error_is_within_the_step_model() {
        for bits in [8u8, 12, 16, 20] {
            let step = Layout::rot_step(bits);
            let mut worst = 0f32;
            for i in 0..2000 {
                let t = i as f32 * 0.37;
                let axis = Vec3::new(t.sin(), (t * 1.3).cos(), (t * 0.7).sin() + 0.1).normalize();
                let q = Quat::from_axis_angle(axis, t * 2.1);
                let (idx, ints) = quantise_rotation(q, None, bits);
                let d = dequantise_rotation(idx, ints, bits);
                worst = worst.max(angle(d, q) as f32);
            }
            assert!(
                worst <= 4.0 * step + 2e-6,
                "bits {bits}: {worst} vs step {step}"
            );
        }
    }

    #[test]
    fn hysteresis_keeps_the_dropped_index() {
        // x slightly larger than w: without hysteresis idx 0, with prev = 3 stays 3.
        let q = Quat::from_xyzw(0.70, 0.2, 0.0, 0.68).normalize();
        assert_eq!(quantise_rotation(q, None, 12).0, 0);
        assert_eq!(quantise_rotation(q, Some(3), 12).0, 3);
        let d = dequantise_rotation(3, quantise_rotation(q, Some(3), 12).1, 12);
        assert!(angle(d, q) < 1e-3);
    }

    #[test]
    fn linear_out_of_range_is_refused() {
        assert_eq!(quantise_linear(1.0, 0.0, 0.25), Some(4));
        assert_eq!(dequantise_linear(4, 0.5, 0.25), 1.5);
        assert_eq!(quantise_linear(f32::NAN, 0.0, 1.0), None);
        assert_eq!(quantise_linear(1e9, 0.0, 1e-4), None);
    }
}
