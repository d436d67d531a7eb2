//! The cameras of `--cameras` and `--view-budget`: one per subscriber, placed in the crowd at
//! eye height with a seeded heading, and the projection that turns world metres into that
//! viewer's pixels (what the displayed error is measured in).

use rigstream_anim::glam::{EulerRot, Quat, Vec3};
use rigstream_proto::v1 as pb;

/// Eye height above the crowd's ground, metres.
const EYE_HEIGHT_M: f32 = 1.7;
/// Every camera looks this far below the horizon, radians (about 6°).
const PITCH_RAD: f32 = -0.1;
/// The vertical field of view, radians (60°).
pub const VFOV_RAD: f32 = std::f32::consts::FRAC_PI_3;
/// The viewport, pixels (1080p).
pub const VIEWPORT: (u32, u32) = (1920, 1080);
/// Points nearer the eye than this, along the view, are not projected (metres).
const NEAR_M: f32 = 0.05;

/// One subscriber's camera: a pinhole looking along its local −z with +y up, as the wire's
/// `ViewCamera` says.
#[derive(Debug, Clone, Copy)]
pub struct ViewerCamera {
    /// The eye, world metres.
    pub position: Vec3,
    /// Camera to world.
    pub orientation: Quat,
}

impl ViewerCamera {
    /// Subscriber `i`'s camera in the crowd of `characters` (the square of side 2√n that
    /// [`crate::run::crowd`] fills): a seeded point of the square at eye height, a seeded
    /// heading, looking slightly down.
    pub fn in_crowd(i: usize, characters: usize) -> Self {
        use rand::{RngExt, SeedableRng};
        let side = crate::run::crowd_side(characters) as f32;
        // Another stream than the sphere centres of `--interest-kind sphere` (seeded with `i`).
        let mut rng = rand::rngs::StdRng::seed_from_u64(0x5eed_0000 + i as u64);
        let x = (rng.random::<f32>() - 0.5) * side;
        let z = (rng.random::<f32>() - 0.5) * side;
        let yaw = rng.random::<f32>() * std::f32::consts::TAU;
        Self {
            position: Vec3::new(x, EYE_HEIGHT_M, z),
            orientation: Quat::from_euler(EulerRot::YXZ, yaw, PITCH_RAD, 0.0),
        }
    }

    /// The camera as the wire sends it (1920 × 1080, 60° vertical).
    pub fn to_wire(self) -> pb::ViewCamera {
        let (p, q) = (self.position, self.orientation);
        pb::ViewCamera {
            position: Some(pb::Vec3 {
                x: p.x,
                y: p.y,
                z: p.z,
            }),
            orientation: Some(pb::Quat {
                x: q.x,
                y: q.y,
                z: q.z,
                w: q.w,
            }),
            vfov_rad: VFOV_RAD,
            viewport_height_px: VIEWPORT.1,
            viewport_width_px: VIEWPORT.0,
        }
    }

    /// A world point in pixels (x right, y down, from the viewport's top left) and its depth
    /// along the view; `None` behind the near plane.
    pub fn project(&self, p: Vec3) -> Option<([f32; 2], f32)> {
        let c = self.orientation.inverse() * (p - self.position);
        let depth = -c.z;
        if depth < NEAR_M {
            return None;
        }
        let (w, h) = (VIEWPORT.0 as f32, VIEWPORT.1 as f32);
        let focal = 0.5 * h / (0.5 * VFOV_RAD).tan();
        Some((
            [0.5 * w + focal * c.x / depth, 0.5 * h - focal * c.y / depth],
            depth,
        ))
    }

    /// Whether a point projects inside the viewport, in front of the camera.
    pub fn sees(&self, p: Vec3) -> bool {
        self.project(p).is_some_and(|([x, y], _)| {
            (0.0..=VIEWPORT.0 as f32).contains(&x) && (0.0..=VIEWPORT.1 as f32).contains(&y)
        })
    }
}

/// A subscriber's view: its camera and `budget` bytes per second.
pub fn view(camera: ViewerCamera, budget: u32) -> pb::View {
    pb::View {
        camera: Some(camera.to_wire()),
        budget_bytes_per_s: budget,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_point_ahead_lands_in_the_middle_and_a_metre_up_at_its_focal_scale() {
        let cam = ViewerCamera {
            position: Vec3::new(0.0, 1.7, 0.0),
            orientation: Quat::IDENTITY,
        };
        let ([x, y], d) = cam.project(Vec3::new(0.0, 1.7, -10.0)).unwrap();
        assert_eq!((x, y, d), (960.0, 540.0, 10.0));
        // 1 m up at 10 m: focal / 10 pixels up, focal = 540 / tan 30°.
        let ([_, y_up], _) = cam.project(Vec3::new(0.0, 2.7, -10.0)).unwrap();
        let focal = 540.0 / (std::f32::consts::PI / 6.0).tan();
        assert!((540.0 - y_up - focal / 10.0).abs() < 1e-3, "{y_up}");
        assert!(cam.project(Vec3::new(0.0, 1.7, 1.0)).is_none(), "behind");
        assert!(cam.sees(Vec3::new(0.0, 1.7, -3.0)));
        assert!(!cam.sees(Vec3::new(100.0, 1.7, -3.0)), "far to the side");
    }

    #[test]
    fn cameras_are_seeded_inside_the_crowd_at_eye_height_and_valid_on_the_wire() {
        let a = ViewerCamera::in_crowd(7, 10_000);
        let b = ViewerCamera::in_crowd(7, 10_000);
        assert_eq!(a.position, b.position, "seeded");
        assert!(a.position.x.abs() <= 100.0 && a.position.z.abs() <= 100.0);
        assert_eq!(a.position.y, EYE_HEIGHT_M);
        assert!((a.orientation.length() - 1.0).abs() < 1e-5);
        assert_ne!(ViewerCamera::in_crowd(8, 10_000).position, a.position);
        let w = a.to_wire();
        assert_eq!((w.viewport_width_px, w.viewport_height_px), (1920, 1080));
    }
}
