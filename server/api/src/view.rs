//! A subscriber's view (`docs/viewer-budgets.md`): the wire `View` into
//! [`rigstream_view::View`], checked field by field, and a refusal as the `ViewRejected`
//! message the stream answers with.
//!
//! A view without `camera`, `camera.position` or `camera.orientation` takes the origin and
//! the identity (looking along -z); the checks then name what is still missing (a camera
//! left out entirely has `camera.vfov_rad` 0).

use rigstream_anim::glam::{Quat, Vec3};
use rigstream_proto::v1 as pb;
use rigstream_view::{Camera, View, ViewError};

use crate::{ApiError, Result};

/// The wire view as the view crate holds it, unchecked (see the module docs for missing
/// fields; a viewport width of 0 is the default 16:9 aspect).
pub fn view(v: &pb::View) -> View {
    let c = v.camera.unwrap_or_default();
    let p = c.position.unwrap_or_default();
    let q = c
        .orientation
        .map_or(Quat::IDENTITY, |q| Quat::from_xyzw(q.x, q.y, q.z, q.w));
    View {
        camera: Camera {
            position: Vec3::new(p.x, p.y, p.z),
            orientation: q,
            vfov_rad: c.vfov_rad,
            viewport_height_px: c.viewport_height_px,
            viewport_width_px: (c.viewport_width_px != 0).then_some(c.viewport_width_px),
        },
        budget_bytes_per_s: v.budget_bytes_per_s,
    }
}

/// The wire view converted and checked ([`View::validate`]), its orientation normalised:
/// what a `SubscribeRequest.view` must pass.
///
/// # Errors
/// [`ApiError::InvalidField`] naming the first bad field under `view.`, e.g.
/// `view.camera.vfov_rad is 0; send radians, both ends excluded, from 0 to 3.14…`.
pub fn check_view(v: &pb::View) -> Result<View> {
    let mut view = view(v);
    view.validate()
        .map_err(|e| ApiError::InvalidField(format!("view.{e}")))?;
    view.camera.orientation = view.camera.orientation.normalize();
    Ok(view)
}

/// The field a view refusal names, as `ViewRejected.field` carries it: relative to the
/// `View` message (`camera.position.x`), `""` for the rate limit and settings that are not
/// the view's.
pub fn view_error_field(e: &ViewError) -> &'static str {
    match e {
        ViewError::NotFinite { field, .. } | ViewError::OutOfRange { field, .. } => field,
        ViewError::ZeroOrientation { .. } => "camera.orientation",
        _ => "",
    }
}

/// The `ViewRejected` a stream sends for a refused view update: the field, the reason (the
/// error's message, which says what to send) and, for a too-fast update, when to retry.
pub fn view_rejected(e: &ViewError) -> pb::ViewRejected {
    pb::ViewRejected {
        field: view_error_field(e).to_owned(),
        reason: e.to_string(),
        retry_after_ms: match e {
            ViewError::TooFast { retry_after_ms, .. } => *retry_after_ms,
            _ => 0,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn good() -> pb::View {
        pb::View {
            camera: Some(pb::ViewCamera {
                position: Some(pb::Vec3 {
                    x: 0.0,
                    y: 1.7,
                    z: 10.0,
                }),
                orientation: Some(pb::Quat {
                    x: 0.0,
                    y: 0.0,
                    z: 0.0,
                    w: 2.0,
                }),
                vfov_rad: 1.0,
                viewport_height_px: 1080,
                viewport_width_px: 0,
            }),
            budget_bytes_per_s: 250_000,
        }
    }

    #[test]
    fn a_good_view_converts_with_its_orientation_normalised() {
        let v = check_view(&good()).unwrap();
        assert_eq!(v.camera.position, Vec3::new(0.0, 1.7, 10.0));
        assert_eq!(v.camera.orientation, Quat::IDENTITY);
        assert_eq!(v.camera.viewport_width_px, None);
        assert_eq!(v.budget_bytes_per_s, 250_000);
    }

    #[test]
    fn bad_views_name_the_field() {
        let bad = |f: fn(&mut pb::View)| {
            let mut v = good();
            f(&mut v);
            check_view(&v).unwrap_err().to_string()
        };
        let msg = bad(|v| v.camera.as_mut().unwrap().position.as_mut().unwrap().x = f32::NAN);
        assert!(msg.starts_with("view.camera.position.x is NaN"), "{msg}");
        let msg = bad(|v| v.camera.as_mut().unwrap().vfov_rad = 0.0);
        assert!(msg.starts_with("view.camera.vfov_rad is 0"), "{msg}");
        let msg = bad(|v| v.camera.as_mut().unwrap().viewport_height_px = 0);
        assert!(
            msg.starts_with("view.camera.viewport_height_px is 0"),
            "{msg}"
        );
        let msg = bad(|v| v.budget_bytes_per_s = 100);
        assert!(msg.starts_with("view.budget_bytes_per_s is 100"), "{msg}");
        let msg = bad(|v| v.camera = None);
        assert!(msg.starts_with("view.camera.vfov_rad is 0"), "{msg}");
        let msg = bad(|v| {
            v.camera.as_mut().unwrap().orientation = Some(pb::Quat::default());
        });
        assert!(
            msg.starts_with("view.camera.orientation has length 0"),
            "{msg}"
        );
    }

    #[test]
    fn refusals_carry_the_field_and_the_wait() {
        let mut v = view(&good());
        v.camera.vfov_rad = 0.0;
        let r = view_rejected(&v.validate().unwrap_err());
        assert_eq!(r.field, "camera.vfov_rad");
        assert_eq!(r.retry_after_ms, 0);
        let r = view_rejected(&ViewError::TooFast {
            per_s: 10,
            retry_after_ms: 100,
        });
        assert_eq!((r.field.as_str(), r.retry_after_ms), ("", 100));
        assert!(r.reason.contains("faster than 10 a second"), "{}", r.reason);
    }
}
