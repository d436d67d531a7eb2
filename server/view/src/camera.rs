//! What a subscriber says about how it looks at the scene: a [`Camera`] and a byte budget
//! ([`View`]), checked field by field ([`View::validate`]), and the rate at which it may
//! change them ([`ViewRate`], [`ViewUpdates`]).

use std::time::Duration;

use rigstream_anim::glam::{Quat, Vec3};

use crate::ViewError;

/// The smallest budget a view may ask for, in bytes per second (16 kB/s, 128 kbit/s): about
/// a skeleton, a few keyframes and a handful of coarse characters each second.
pub const MIN_BUDGET_BYTES_PER_S: u32 = 16_000;

/// The largest budget a view may ask for, in bytes per second (1 Gbit/s).
pub const MAX_BUDGET_BYTES_PER_S: u32 = 125_000_000;

/// The tallest (and widest) viewport a view may state, in pixels.
pub const MAX_VIEWPORT_PX: u32 = 16_384;

/// The farthest a camera may be from the world origin on any axis, in metres: beyond it f32
/// positions lose the millimetres the tiers' bounds are made of.
pub const MAX_POSITION_M: f32 = 1.0e6;

/// The aspect ratio (width / height) of a camera that does not state its width: 16:9.
pub const DEFAULT_ASPECT: f32 = 16.0 / 9.0;

/// View updates a subscriber may send per second, sustained.
pub const VIEW_UPDATES_PER_S: u32 = 10;

/// View updates a subscriber may send at once after a quiet spell (the token bucket's size).
pub const VIEW_UPDATE_BURST: u32 = 5;

/// A perspective camera in world space (metres, +y up).
///
/// Like glTF and three.js cameras it looks along its local -z with +y up: `orientation`
/// turns those axes into world space.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    /// The eye, in world metres.
    pub position: Vec3,
    /// Camera-to-world rotation (normalised on use; must not be zero).
    pub orientation: Quat,
    /// Vertical field of view in radians, in (0, π).
    pub vfov_rad: f32,
    /// Viewport height in pixels: what turns metres into pixels.
    pub viewport_height_px: u32,
    /// Viewport width in pixels; `None` takes [`DEFAULT_ASPECT`].
    pub viewport_width_px: Option<u32>,
}

impl Camera {
    /// Width / height of the viewport.
    pub fn aspect(&self) -> f32 {
        match self.viewport_width_px {
            Some(w) => w as f32 / self.viewport_height_px.max(1) as f32,
            None => DEFAULT_ASPECT,
        }
    }

    /// The viewing direction in world space (the camera's -z).
    pub fn forward(&self) -> Vec3 {
        self.orientation.normalize() * Vec3::NEG_Z
    }
}

/// What one subscriber asks for: where it looks from and how many bytes a second it takes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    /// The camera significance is measured with.
    pub camera: Camera,
    /// Bytes per second the subscriber's link takes, everything counted (frames, keyframes,
    /// `CharacterAdded`, skeletons).
    pub budget_bytes_per_s: u32,
}

impl View {
    /// Checks every field, naming the first bad one: finite position within
    /// [`MAX_POSITION_M`], a finite orientation that can be normalised, `0 < vfov_rad < π`,
    /// a viewport of 1 to [`MAX_VIEWPORT_PX`] pixels each way, and a budget from
    /// [`MIN_BUDGET_BYTES_PER_S`] to [`MAX_BUDGET_BYTES_PER_S`].
    ///
    /// # Errors
    /// [`ViewError::NotFinite`], [`ViewError::OutOfRange`] or [`ViewError::ZeroOrientation`].
    pub fn validate(&self) -> Result<(), ViewError> {
        let c = &self.camera;
        let p = c.position;
        for (field, got) in [
            ("camera.position.x", p.x),
            ("camera.position.y", p.y),
            ("camera.position.z", p.z),
        ] {
            finite(field, got, "metres")?;
            let max = f64::from(MAX_POSITION_M);
            within(field, got.into(), -max, max, "metres")?;
        }
        let q = c.orientation;
        for (field, got) in [
            ("camera.orientation.x", q.x),
            ("camera.orientation.y", q.y),
            ("camera.orientation.z", q.z),
            ("camera.orientation.w", q.w),
        ] {
            finite(field, got, "quaternion components")?;
        }
        let length = q.length();
        // The components are finite, so the length is too.
        if length <= 1.0e-6 {
            return Err(ViewError::ZeroOrientation { length });
        }
        finite("camera.vfov_rad", c.vfov_rad, "radians")?;
        if !(c.vfov_rad > 0.0 && c.vfov_rad < std::f32::consts::PI) {
            return Err(ViewError::OutOfRange {
                field: "camera.vfov_rad",
                got: c.vfov_rad.into(),
                min: 0.0,
                max: std::f64::consts::PI,
                unit: "radians, both ends excluded,",
            });
        }
        let px = f64::from(MAX_VIEWPORT_PX);
        within(
            "camera.viewport_height_px",
            c.viewport_height_px.into(),
            1.0,
            px,
            "pixels",
        )?;
        if let Some(w) = c.viewport_width_px {
            within("camera.viewport_width_px", w.into(), 1.0, px, "pixels")?;
        }
        within(
            "budget_bytes_per_s",
            self.budget_bytes_per_s.into(),
            MIN_BUDGET_BYTES_PER_S.into(),
            MAX_BUDGET_BYTES_PER_S.into(),
            "bytes per second",
        )
    }
}

fn finite(field: &'static str, got: f32, unit: &'static str) -> Result<(), ViewError> {
    if got.is_finite() {
        Ok(())
    } else {
        Err(ViewError::NotFinite { field, got, unit })
    }
}

fn within(
    field: &'static str,
    got: f64,
    min: f64,
    max: f64,
    unit: &'static str,
) -> Result<(), ViewError> {
    if (min..=max).contains(&got) {
        Ok(())
    } else {
        Err(ViewError::OutOfRange {
            field,
            got,
            min,
            max,
            unit,
        })
    }
}

/// The view-rate limit: a token bucket of [`VIEW_UPDATE_BURST`] tokens refilled at
/// [`VIEW_UPDATES_PER_S`] a second. It sits below the WebSocket's own message limit, so a
/// too-fast view is refused with [`ViewError::TooFast`] and the stream stays open.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewRate {
    /// Tokens left (one per update).
    tokens: f64,
    /// When `tokens` was last brought up to date.
    at: Duration,
}

impl ViewRate {
    /// A full bucket at time `now` (any monotonic clock the caller steps).
    pub fn new(now: Duration) -> Self {
        Self {
            tokens: f64::from(VIEW_UPDATE_BURST),
            at: now,
        }
    }

    /// Takes one token for an update arriving at `now`.
    ///
    /// # Errors
    /// [`ViewError::TooFast`] when the bucket is empty, with the wait until the next token.
    pub fn admit(&mut self, now: Duration) -> Result<(), ViewError> {
        let per_s = f64::from(VIEW_UPDATES_PER_S);
        let elapsed = now.saturating_sub(self.at).as_secs_f64();
        self.tokens = (self.tokens + elapsed * per_s).min(f64::from(VIEW_UPDATE_BURST));
        self.at = self.at.max(now);
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            Ok(())
        } else {
            let wait_s = (1.0 - self.tokens) / per_s;
            Err(ViewError::TooFast {
                per_s: VIEW_UPDATES_PER_S,
                retry_after_ms: (wait_s * 1000.0).ceil() as u32,
            })
        }
    }
}

/// One subscriber's view as updates arrive: the last valid [`View`] and its rate limit.
/// Every update takes a token, valid or not, so a flood of bad views is limited too.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewUpdates {
    /// The view in force.
    current: Option<View>,
    /// The rate limit.
    rate: ViewRate,
}

impl ViewUpdates {
    /// No view yet (the subscription streams as it did without one), a full rate bucket.
    pub fn new(now: Duration) -> Self {
        Self {
            current: None,
            rate: ViewRate::new(now),
        }
    }

    /// The view in force, if any was accepted.
    pub fn current(&self) -> Option<&View> {
        self.current.as_ref()
    }

    /// Offers an update arriving at `now`: rate-limited, then validated; on success it is the
    /// view in force, with its orientation normalised.
    ///
    /// # Errors
    /// [`ViewError::TooFast`] or any error of [`View::validate`]; the view in force stays.
    pub fn offer(&mut self, view: View, now: Duration) -> Result<&View, ViewError> {
        self.rate.admit(now)?;
        view.validate()?;
        let mut view = view;
        view.camera.orientation = view.camera.orientation.normalize();
        Ok(self.current.insert(view))
    }

    /// Puts `view` in force without the rate limit, its orientation normalised (for a view
    /// already admitted and validated where it arrived: [`crate::Viewer::set_view`]).
    pub(crate) fn set(&mut self, view: View) {
        let mut view = view;
        view.camera.orientation = view.camera.orientation.normalize();
        self.current = Some(view);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn view() -> View {
        View {
            camera: Camera {
                position: Vec3::new(0.0, 1.7, 0.0),
                orientation: Quat::IDENTITY,
                vfov_rad: 60f32.to_radians(),
                viewport_height_px: 1080,
                viewport_width_px: None,
            },
            budget_bytes_per_s: 250_000,
        }
    }

    fn message(v: View) -> String {
        v.validate().unwrap_err().to_string()
    }

    #[test]
    fn a_good_view_passes() {
        view().validate().unwrap();
        assert!((view().camera.aspect() - 16.0 / 9.0).abs() < 1e-6);
    }

    #[test]
    fn nan_and_infinite_positions_are_named() {
        let mut v = view();
        v.camera.position.x = f32::NAN;
        assert_eq!(message(v), "camera.position.x is NaN; send finite metres");
        let mut v = view();
        v.camera.position.z = f32::INFINITY;
        assert_eq!(message(v), "camera.position.z is inf; send finite metres");
        let mut v = view();
        v.camera.position.y = 2.0e6;
        assert!(message(v).starts_with("camera.position.y is 2000000"));
    }

    #[test]
    fn bad_orientations_are_named() {
        let mut v = view();
        v.camera.orientation = Quat::from_xyzw(0.0, f32::NAN, 0.0, 1.0);
        assert!(message(v).starts_with("camera.orientation.y is NaN"));
        let mut v = view();
        v.camera.orientation = Quat::from_xyzw(0.0, 0.0, 0.0, 0.0);
        assert!(message(v).starts_with("camera.orientation has length 0"));
    }

    #[test]
    fn zero_negative_and_wide_fovs_are_refused() {
        for fov in [0.0, -0.5, std::f32::consts::PI, 4.0] {
            let mut v = view();
            v.camera.vfov_rad = fov;
            assert!(message(v).starts_with("camera.vfov_rad is"), "{fov}");
        }
        let mut v = view();
        v.camera.vfov_rad = f32::NEG_INFINITY;
        assert_eq!(message(v), "camera.vfov_rad is -inf; send finite radians");
    }

    #[test]
    fn zero_and_huge_viewports_are_refused() {
        let mut v = view();
        v.camera.viewport_height_px = 0;
        assert_eq!(
            message(v),
            "camera.viewport_height_px is 0; send pixels from 1 to 16384"
        );
        let mut v = view();
        v.camera.viewport_width_px = Some(0);
        assert!(message(v).starts_with("camera.viewport_width_px is 0"));
        let mut v = view();
        v.camera.viewport_height_px = MAX_VIEWPORT_PX + 1;
        assert!(message(v).starts_with("camera.viewport_height_px is 16385"));
    }

    #[test]
    fn budgets_of_zero_or_below_the_minimum_are_refused() {
        for b in [0, 1, MIN_BUDGET_BYTES_PER_S - 1, MAX_BUDGET_BYTES_PER_S + 1] {
            let mut v = view();
            v.budget_bytes_per_s = b;
            assert_eq!(
                message(v),
                format!("budget_bytes_per_s is {b}; send bytes per second from 16000 to 125000000")
            );
        }
        let mut v = view();
        v.budget_bytes_per_s = MIN_BUDGET_BYTES_PER_S;
        v.validate().unwrap();
    }

    #[test]
    fn too_fast_updates_are_refused_and_the_last_valid_view_kept() {
        let t0 = Duration::from_secs(100);
        let mut u = ViewUpdates::new(t0);
        assert!(u.current().is_none());
        for i in 0..VIEW_UPDATE_BURST {
            let mut v = view();
            v.budget_bytes_per_s = 100_000 + i;
            u.offer(v, t0).unwrap();
        }
        let err = u.offer(view(), t0).unwrap_err();
        assert_eq!(
            err,
            ViewError::TooFast {
                per_s: 10,
                retry_after_ms: 100
            }
        );
        assert!(err.to_string().contains("the last valid view is kept"));
        assert_eq!(
            u.current().unwrap().budget_bytes_per_s,
            100_000 + VIEW_UPDATE_BURST - 1
        );
        // 10 a second is sustained: one every 100 ms keeps being accepted.
        for k in 1..=50u64 {
            u.offer(view(), t0 + Duration::from_millis(100 * k))
                .unwrap();
        }
        // A bad view is refused, costs a token and leaves the view in force.
        let mut bad = view();
        bad.camera.vfov_rad = 0.0;
        let t = t0 + Duration::from_secs(60);
        assert!(u.offer(bad, t).is_err());
        assert_eq!(u.current().unwrap().camera.vfov_rad, view().camera.vfov_rad);
    }

    #[test]
    fn an_accepted_orientation_is_normalised() {
        let mut u = ViewUpdates::new(Duration::ZERO);
        let mut v = view();
        v.camera.orientation = Quat::from_xyzw(0.0, 0.0, 0.0, 2.0);
        let got = u.offer(v, Duration::ZERO).unwrap();
        assert_eq!(got.camera.orientation, Quat::IDENTITY);
    }
}
