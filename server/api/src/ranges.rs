//! The numbers an outsider sends: finite, and within the ranges a new call must keep.

use rigstream_anim::glam::{Quat, Vec3};
use rigstream_proto::v1 as pb;

use crate::Result;
use crate::error::bad;

/// How far from the origin a position a client sends may lie, in metres (the codec's
/// world grid covers several times this at every profile's step).
pub const MAX_POSITION_M: f32 = 10_000.0;
/// The range of each scale component a client sends, in magnitude.
pub const SCALE_RANGE: (f32, f32) = (1e-3, 1e3);
/// The largest magnitude of a morph weight a client sends (glTF weights are usually 0..=1;
/// over- and negative shoots are allowed).
pub const MAX_MORPH_WEIGHT: f32 = 10.0;

/// `v` when it is finite.
pub(crate) fn finite(what: &str, v: f32) -> Result<f32> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(bad(format!("{what} must be a finite number, got {v}")))
    }
}

/// A duration of 0..=3600 seconds.
pub(crate) fn duration(what: &str, v: f32) -> Result<f32> {
    if v.is_finite() && (0.0..=3600.0).contains(&v) {
        Ok(v)
    } else {
        Err(bad(format!("{what} must be 0..=3600 seconds, got {v}")))
    }
}

/// A wire vector whose components are finite.
pub(crate) fn from_vec3(what: &str, v: &pb::Vec3) -> Result<Vec3> {
    Ok(Vec3::new(
        finite(what, v.x)?,
        finite(what, v.y)?,
        finite(what, v.z)?,
    ))
}

/// The ranges a new transform must keep (checked when a call is accepted, not when the
/// journal replays: rows accepted before a range existed still replay as they ran).
///
/// # Errors
/// [`ApiError::InvalidField`](crate::ApiError::InvalidField) naming the field.
pub fn check_transform_ranges(t: &pb::Transform) -> Result<()> {
    if let Some(v) = &t.translation {
        position("world.translation", v)?;
    }
    if let Some(v) = &t.scale {
        scale("world.scale", v)?;
    }
    if let Some(q) = &t.rotation {
        let l = Quat::from_xyzw(q.x, q.y, q.z, q.w).length_squared();
        // Components whose squares overflow f32 cannot be normalised.
        if !l.is_finite() {
            return Err(bad(format!(
                "world.rotation must be a normalisable quaternion (each component within \
                 ±1e18), got ({}, {}, {}, {})",
                q.x, q.y, q.z, q.w
            )));
        }
    }
    Ok(())
}

/// The ranges a new command's values must keep (see [`check_transform_ranges`]).
///
/// # Errors
/// [`ApiError::InvalidField`](crate::ApiError::InvalidField) naming the field.
pub fn check_command_ranges(c: &pb::Command) -> Result<()> {
    use pb::command::Op;
    match &c.op {
        Some(Op::World(w)) => check_transform_ranges(w),
        Some(Op::MorphWeight(m)) => morph_weight("morph_weight.weight", m.weight).map(|_| ()),
        Some(Op::IkTarget(t)) => t
            .target
            .as_ref()
            .map_or(Ok(()), |v| position("ik_target.target", v).map(|_| ())),
        _ => Ok(()),
    }
}

/// A position within ±[`MAX_POSITION_M`] per axis.
fn position(what: &str, v: &pb::Vec3) -> Result<Vec3> {
    let p = from_vec3(what, v)?;
    if p.abs().max_element() > MAX_POSITION_M {
        return Err(bad(format!(
            "{what} must lie within ±{MAX_POSITION_M} m on each axis, got {p}"
        )));
    }
    Ok(p)
}

/// A scale whose components' magnitudes lie in [`SCALE_RANGE`].
fn scale(what: &str, v: &pb::Vec3) -> Result<Vec3> {
    let s = from_vec3(what, v)?;
    let (lo, hi) = SCALE_RANGE;
    if s.abs().min_element() < lo || s.abs().max_element() > hi {
        return Err(bad(format!(
            "{what} components must be {lo}..={hi} in magnitude, got {s}"
        )));
    }
    Ok(s)
}

/// A morph weight within ±[`MAX_MORPH_WEIGHT`].
fn morph_weight(what: &str, w: f32) -> Result<f32> {
    let w = finite(what, w)?;
    if w.abs() > MAX_MORPH_WEIGHT {
        return Err(bad(format!(
            "{what} must be within ±{MAX_MORPH_WEIGHT}, got {w}"
        )));
    }
    Ok(w)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_refuse_far_positions_tiny_scales_and_overflowing_rotations() {
        let far = pb::Vec3 {
            x: 3e38,
            y: 0.0,
            z: 0.0,
        };
        let mut t = pb::Transform {
            translation: Some(far),
            ..Default::default()
        };
        assert!(
            check_transform_ranges(&t)
                .unwrap_err()
                .to_string()
                .contains("world.translation must lie within")
        );
        t.translation = None;
        t.scale = Some(pb::Vec3::default());
        assert!(check_transform_ranges(&t).is_err());
        t.scale = None;
        t.rotation = Some(pb::Quat {
            x: 1e38,
            y: 1e38,
            z: 0.0,
            w: 0.0,
        });
        assert!(
            check_transform_ranges(&t)
                .unwrap_err()
                .to_string()
                .contains("normalisable")
        );
        let c = pb::Command {
            op: Some(pb::command::Op::MorphWeight(pb::MorphWeight {
                weight: 1e38,
                ..Default::default()
            })),
            ..Default::default()
        };
        assert!(check_command_ranges(&c).is_err());
    }
}
