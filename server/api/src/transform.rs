//! Transforms and vectors between the wire and the simulation.

use rigstream_anim::Transform;
use rigstream_anim::glam::{Quat, Vec3};
use rigstream_proto::v1 as pb;

use crate::Result;
use crate::error::bad;
use crate::ranges::{finite, from_vec3};

/// A wire vector.
pub fn vec3(v: Vec3) -> pb::Vec3 {
    pb::Vec3 {
        x: v.x,
        y: v.y,
        z: v.z,
    }
}

/// A wire transform.
pub fn transform(t: &Transform) -> pb::Transform {
    pb::Transform {
        translation: Some(vec3(t.translation)),
        rotation: Some(pb::Quat {
            x: t.rotation.x,
            y: t.rotation.y,
            z: t.rotation.z,
            w: t.rotation.w,
        }),
        scale: Some(vec3(t.scale)),
    }
}

/// A transform from the wire: unset parts are identity, the rotation is normalised.
///
/// # Errors
/// [`ApiError::InvalidField`](crate::ApiError::InvalidField) for non-finite values or a
/// zero rotation.
pub fn from_transform(t: &pb::Transform) -> Result<Transform> {
    let translation = t
        .translation
        .as_ref()
        .map_or(Ok(Vec3::ZERO), |v| from_vec3("world.translation", v))?;
    let scale = t
        .scale
        .as_ref()
        .map_or(Ok(Vec3::ONE), |v| from_vec3("world.scale", v))?;
    let rotation = match &t.rotation {
        None => Quat::IDENTITY,
        Some(q) => {
            let q = Quat::from_xyzw(
                finite("world.rotation", q.x)?,
                finite("world.rotation", q.y)?,
                finite("world.rotation", q.z)?,
                finite("world.rotation", q.w)?,
            );
            if q.length_squared() < 1e-12 {
                return Err(bad("world.rotation must not be all zeros"));
            }
            q.normalize()
        }
    };
    Ok(Transform {
        translation,
        rotation,
        scale,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn transforms_refuse_nan_and_zero_rotations() {
        let mut t = transform(&Transform::IDENTITY);
        assert_eq!(from_transform(&t).unwrap(), Transform::IDENTITY);
        t.rotation = Some(pb::Quat::default());
        assert!(
            from_transform(&t)
                .unwrap_err()
                .to_string()
                .contains("all zeros")
        );
        t.rotation = None;
        t.translation = Some(pb::Vec3 {
            x: f32::NAN,
            y: 0.0,
            z: 0.0,
        });
        assert!(
            from_transform(&t)
                .unwrap_err()
                .to_string()
                .contains("world.translation")
        );
    }
}
