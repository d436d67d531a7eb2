//! The camera's view volume ([`Frustum`]): six inward planes from the camera's position,
//! orientation, field of view and aspect; sphere tests against it (and against it grown by a
//! margin, for characters "near the frustum"); and the sizes on screen that significance is
//! made of ([`projected_radius_px`], [`Frustum::metres_per_px`]).

use rigstream_anim::glam::{Vec2, Vec3};

use crate::Camera;

/// The near plane's distance from the eye, in metres: closer than this a character's own
/// sphere holds the camera anyway.
pub const NEAR_M: f32 = 0.05;

/// Where a sphere lies against a frustum.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Visibility {
    /// Some of the sphere is inside the frustum (or the test cannot tell it is not: the plane
    /// test is conservative near the frustum's edges).
    Inside,
    /// Outside the frustum but within the margin of it: turning round would show it soon.
    Near,
    /// Farther out than the margin.
    Outside,
}

/// A plane `normal · p + d = 0` whose normal points into the frustum.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Plane {
    normal: Vec3,
    d: f32,
}

impl Plane {
    /// Through `point` with inward `normal` (unit).
    fn new(normal: Vec3, point: Vec3) -> Self {
        Self {
            normal,
            d: -normal.dot(point),
        }
    }

    /// Signed distance of `p`, positive inside.
    #[inline]
    fn distance(&self, p: Vec3) -> f32 {
        self.normal.dot(p) + self.d
    }
}

/// A camera's frustum between [`NEAR_M`] and a far distance, in world space.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frustum {
    /// The eye.
    eye: Vec3,
    /// Camera axes in world space: right (+x), up (+y), forward (-z).
    right: Vec3,
    up: Vec3,
    forward: Vec3,
    /// tan of half the vertical and horizontal fields of view.
    tan_half_v: f32,
    tan_half_h: f32,
    /// The far distance along `forward`.
    far: f32,
    /// Near, far, left, right, bottom, top.
    planes: [Plane; 6],
    /// Pixels per metre at 1 m: `viewport_h / (2 tan(vfov / 2))`.
    px_at_1m: f32,
    /// The corners' rectangle on the ground (x, z): four more, axis-aligned, culling planes
    /// that take off what the six planes let through beyond the frustum's corners.
    ground_lo: Vec2,
    ground_hi: Vec2,
}

/// The radius in pixels of a sphere of radius `radius` at distance `distance` from a camera
/// with vertical field of view `vfov_rad` and a viewport `viewport_height_px` tall:
/// `r * viewport_h / (2 d tan(fov / 2))`. A camera inside the sphere (`d ≤ r`) counts it as
/// `viewport_h / (2 tan(fov / 2))`, as if it touched the eye.
pub fn projected_radius_px(
    radius: f32,
    distance: f32,
    vfov_rad: f32,
    viewport_height_px: u32,
) -> f32 {
    let k = viewport_height_px as f32 / (2.0 * (vfov_rad * 0.5).tan());
    radius * k / distance.max(radius).max(f32::MIN_POSITIVE)
}

impl Frustum {
    /// The frustum of `camera` out to `far` metres along its view (at least just past
    /// [`NEAR_M`]). The camera must have passed [`crate::View::validate`].
    pub fn new(camera: &Camera, far: f32) -> Self {
        let q = camera.orientation.normalize();
        let right = q * Vec3::X;
        let up = q * Vec3::Y;
        let forward = q * Vec3::NEG_Z;
        let tan_half_v = (camera.vfov_rad * 0.5).tan();
        let tan_half_h = tan_half_v * camera.aspect();
        let far = far.max(NEAR_M * 2.0);
        let eye = camera.position;
        // Each side plane holds the eye and one edge direction; its normal is turned inward.
        let side = |edge: Vec3, along: Vec3| {
            let n = edge.cross(along).normalize();
            let n = if n.dot(forward) < 0.0 { -n } else { n };
            Plane::new(n, eye)
        };
        let planes = [
            Plane::new(forward, eye + forward * NEAR_M),
            Plane::new(-forward, eye + forward * far),
            side(forward - right * tan_half_h, up),
            side(forward + right * tan_half_h, up),
            side(forward - up * tan_half_v, right),
            side(forward + up * tan_half_v, right),
        ];
        let mut f = Self {
            eye,
            right,
            up,
            forward,
            tan_half_v,
            tan_half_h,
            far,
            planes,
            px_at_1m: camera.viewport_height_px as f32 / (2.0 * tan_half_v),
            ground_lo: Vec2::ZERO,
            ground_hi: Vec2::ZERO,
        };
        let mut lo = Vec2::splat(f32::INFINITY);
        let mut hi = Vec2::splat(f32::NEG_INFINITY);
        for c in f.corners() {
            lo = lo.min(Vec2::new(c.x, c.z));
            hi = hi.max(Vec2::new(c.x, c.z));
        }
        (f.ground_lo, f.ground_hi) = (lo, hi);
        f
    }

    /// The eye.
    pub fn eye(&self) -> Vec3 {
        self.eye
    }

    /// The viewing direction (unit).
    pub fn forward(&self) -> Vec3 {
        self.forward
    }

    /// The far distance along the view.
    pub fn far(&self) -> f32 {
        self.far
    }

    /// Pixels per metre at 1 m from the eye (divide by the distance for any other).
    pub fn px_at_1m(&self) -> f32 {
        self.px_at_1m
    }

    /// The radius in pixels of a sphere of `radius` metres at `distance` metres
    /// ([`projected_radius_px`]).
    #[inline]
    pub fn projected_radius_px(&self, radius: f32, distance: f32) -> f32 {
        radius * self.px_at_1m / distance.max(radius).max(f32::MIN_POSITIVE)
    }

    /// The size of one pixel in metres at `distance` from the eye: the error that shows as
    /// one pixel there.
    #[inline]
    pub fn metres_per_px(&self, distance: f32) -> f32 {
        distance / self.px_at_1m
    }

    /// The distance at which a sphere of `radius` shrinks to `px` pixels of radius.
    pub fn distance_for_px(&self, radius: f32, px: f32) -> f32 {
        radius * self.px_at_1m / px.max(f32::MIN_POSITIVE)
    }

    /// Where a sphere lies: [`Visibility::Inside`] when no plane has it wholly outside (the
    /// six planes, then the corners' ground rectangle), [`Visibility::Near`] when that holds
    /// of the planes and rectangle pushed out by `margin` metres.
    #[inline]
    pub fn classify(&self, centre: Vec3, radius: f32, margin: f32) -> Visibility {
        let mut worst = f32::INFINITY;
        for p in &self.planes {
            worst = worst.min(p.distance(centre) + radius);
        }
        let g = Vec2::new(centre.x, centre.z);
        let ground = (g - self.ground_lo).min(self.ground_hi - g).min_element();
        worst = worst.min(ground + radius);
        if worst >= 0.0 {
            Visibility::Inside
        } else if worst + margin >= 0.0 {
            Visibility::Near
        } else {
            Visibility::Outside
        }
    }

    /// Whether a sphere may be seen ([`Visibility::Inside`] with no margin).
    pub fn intersects_sphere(&self, centre: Vec3, radius: f32) -> bool {
        self.classify(centre, radius, 0.0) == Visibility::Inside
    }

    /// Whether an axis-aligned box grown by `grow` metres has any part inside every plane
    /// (the grid's cell test: conservative, like the sphere test).
    pub fn may_touch_box(&self, min: Vec3, max: Vec3, grow: f32) -> bool {
        self.planes.iter().all(|p| {
            // The box corner farthest along the inward normal.
            let c = Vec3::select(p.normal.cmpge(Vec3::ZERO), max, min);
            p.distance(c) + grow >= 0.0
        })
    }

    /// The eight corners (near then far: bottom-left, bottom-right, top-left, top-right).
    pub fn corners(&self) -> [Vec3; 8] {
        let mut out = [Vec3::ZERO; 8];
        for (k, depth) in [NEAR_M, self.far].into_iter().enumerate() {
            let centre = self.eye + self.forward * depth;
            let (h, v) = (self.tan_half_h * depth, self.tan_half_v * depth);
            for (i, (sx, sy)) in [(-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)]
                .into_iter()
                .enumerate()
            {
                out[k * 4 + i] = centre + self.right * (sx * h) + self.up * (sy * v);
            }
        }
        out
    }

    /// The frustum's bounding rectangle on the ground (x, z), grown by `grow` metres.
    pub fn xz_bounds(&self, grow: f32) -> (Vec2, Vec2) {
        (
            self.ground_lo - Vec2::splat(grow),
            self.ground_hi + Vec2::splat(grow),
        )
    }
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;
    use rigstream_anim::glam::Quat;

    use super::*;

    fn camera(position: Vec3, yaw: f32, pitch: f32, fov_deg: f32, width: Option<u32>) -> Camera {
        Camera {
            position,
            orientation: Quat::from_rotation_y(yaw) * Quat::from_rotation_x(pitch),
            vfov_rad: fov_deg.to_radians(),
            viewport_height_px: 1080,
            viewport_width_px: width,
        }
    }

    /// Brute force: the point in camera coordinates against the pyramid's angles.
    fn point_inside(c: &Camera, far: f32, p: Vec3) -> bool {
        let local = c.orientation.normalize().inverse() * (p - c.position);
        let depth = -local.z;
        let tv = (c.vfov_rad * 0.5).tan();
        let th = tv * c.aspect();
        (NEAR_M..=far).contains(&depth)
            && local.x.abs() <= depth * th
            && local.y.abs() <= depth * tv
    }

    /// Whether `p` is clear of every face by more than f32 can blur (points within a hair
    /// of a plane may go either way).
    fn clear_of_faces(c: &Camera, far: f32, p: Vec3) -> bool {
        let local = c.orientation.normalize().inverse() * (p - c.position);
        let depth = -local.z;
        let tv = (c.vfov_rad * 0.5).tan();
        let th = tv * c.aspect();
        let slack = 1e-3 * (1.0 + depth.abs());
        (depth - NEAR_M).abs() > slack
            && (depth - far).abs() > slack
            && (local.x.abs() - depth * th).abs() > slack
            && (local.y.abs() - depth * tv).abs() > slack
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        #[test]
        fn point_membership_matches_brute_force_over_random_cameras(
            x in -100.0f32..100.0, y in 0.0f32..20.0, z in -100.0f32..100.0,
            yaw in -3.2f32..3.2, pitch in -1.4f32..1.4, fov in 10.0f32..150.0,
            width in prop::option::of(1u32..4000), far in 10.0f32..400.0,
            seed in any::<u64>(),
        ) {
            let c = camera(Vec3::new(x, y, z), yaw, pitch, fov, width);
            let f = Frustum::new(&c, far);
            let mut s = seed;
            let mut next = || {
                s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                ((s >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
            };
            for _ in 0..400 {
                let p = c.position + Vec3::new(next(), next(), next()) * far;
                if clear_of_faces(&c, far, p) {
                    prop_assert_eq!(f.intersects_sphere(p, 0.0), point_inside(&c, far, p));
                }
            }
        }

        #[test]
        fn a_sphere_with_any_point_inside_is_inside_and_one_far_out_is_not(
            yaw in -3.2f32..3.2, pitch in -1.0f32..1.0, fov in 20.0f32..120.0,
            cx in -60.0f32..60.0, cy in -10.0f32..10.0, cz in -60.0f32..60.0,
            r in 0.1f32..5.0,
        ) {
            let c = camera(Vec3::new(0.0, 1.7, 0.0), yaw, pitch, fov, None);
            let far = 100.0;
            let f = Frustum::new(&c, far);
            let centre = Vec3::new(cx, cy, cz);
            // Points on and in the sphere: one inside the pyramid forces Inside.
            let mut any = point_inside(&c, far, centre);
            for i in 0..64 {
                let t = i as f32 * 0.618_034 * std::f32::consts::TAU;
                let u = (i as f32 + 0.5) / 64.0 * 2.0 - 1.0;
                let s = (1.0 - u * u).sqrt();
                let dir = Vec3::new(s * t.cos(), u, s * t.sin());
                any |= point_inside(&c, far, centre + dir * r * 0.999);
            }
            let got = f.classify(centre, r, 0.0);
            if any {
                prop_assert_eq!(got, Visibility::Inside);
            }
            // Culling is conservative only near the edges: a sphere whose centre is more than
            // its radius plus the margin outside some plane is never kept.
            let worst = f.planes.iter().map(|p| p.distance(centre)).fold(f32::INFINITY, f32::min);
            if worst < -(r + 2.0) {
                prop_assert_eq!(f.classify(centre, r, 2.0), Visibility::Outside);
            } else if worst < -(r + 0.01) {
                prop_assert_ne!(f.classify(centre, r, 2.0), Visibility::Inside);
            }
        }
    }

    #[test]
    fn projected_size_follows_the_pinhole_formula() {
        let c = camera(Vec3::ZERO, 0.0, 0.0, 60.0, None);
        let f = Frustum::new(&c, 100.0);
        // 1080 px, 60°: k = 1080 / (2 tan 30°) = 935.3 px per metre at 1 m.
        let k = 1080.0 / (2.0 * 30f32.to_radians().tan());
        assert!((f.px_at_1m() - k).abs() < 1e-3);
        assert!((f.projected_radius_px(0.9, 10.0) - 0.9 * k / 10.0).abs() < 1e-3);
        assert!(
            (projected_radius_px(0.9, 10.0, 60f32.to_radians(), 1080) - 0.9 * k / 10.0).abs()
                < 1e-3
        );
        assert!((f.metres_per_px(10.0) - 10.0 / k).abs() < 1e-7);
        assert!((f.distance_for_px(0.9, 4.0) - 0.9 * k / 4.0).abs() < 1e-3);
        // Inside the sphere the size stops growing.
        assert_eq!(f.projected_radius_px(1.0, 0.0), k);
    }

    #[test]
    fn the_ground_rectangle_holds_every_corner() {
        let c = camera(Vec3::new(5.0, 2.0, -3.0), 0.7, -0.2, 60.0, Some(1920));
        let f = Frustum::new(&c, 50.0);
        let (lo, hi) = f.xz_bounds(0.0);
        for p in f.corners() {
            assert!(p.x >= lo.x && p.x <= hi.x && p.z >= lo.y && p.z <= hi.y);
        }
        assert!(f.may_touch_box(
            Vec3::splat(-1.0) + c.position + c.forward() * 10.0,
            Vec3::splat(1.0) + c.position + c.forward() * 10.0,
            0.0
        ));
        assert!(!f.may_touch_box(
            Vec3::splat(-1.0) + c.position - c.forward() * 10.0,
            Vec3::splat(1.0) + c.position - c.forward() * 10.0,
            0.0
        ));
    }
}
