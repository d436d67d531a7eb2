//! Root motion: a clip's root joint trajectory on the ground plane (x, z and yaw about +Y),
//! extracted once per clip, so playback can hold the root in place while the character's
//! world transform moves by the clip's motion — correctly across loops and blends.

use rigstream_anim::glam::Quat;
use rigstream_anim::{Clip, SamplingCursor, Skeleton, Transform, sample_clip};

use crate::SimError;

/// A rigid motion on the ground plane: translation (x, z) then yaw about +Y.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Planar {
    /// Translation along x.
    pub x: f32,
    /// Translation along z.
    pub z: f32,
    /// Rotation about +Y, radians.
    pub yaw: f32,
}

impl Planar {
    /// `self` then `o` (expressed in `self`'s frame).
    pub fn then(self, o: Planar) -> Planar {
        let (s, c) = self.yaw.sin_cos();
        Planar {
            x: self.x + c * o.x + s * o.z,
            z: self.z - s * o.x + c * o.z,
            yaw: self.yaw + o.yaw,
        }
    }

    /// The inverse motion.
    pub fn inverse(self) -> Planar {
        let (s, c) = self.yaw.sin_cos();
        Planar {
            x: -(c * self.x - s * self.z),
            z: -(s * self.x + c * self.z),
            yaw: -self.yaw,
        }
    }

    /// Weighted sum of components (blending small deltas).
    pub fn scaled(self, w: f32) -> Planar {
        Planar {
            x: self.x * w,
            z: self.z * w,
            yaw: self.yaw * w,
        }
    }

    /// Applies the motion to a world transform, in its local frame.
    pub fn apply_to(self, world: &mut Transform) {
        world.translation += world.rotation * rigstream_anim::glam::Vec3::new(self.x, 0.0, self.z);
        world.rotation = (world.rotation * Quat::from_rotation_y(self.yaw)).normalize();
    }
}

/// The yaw (rotation about +Y) of a rotation's twist.
pub fn yaw_of(q: Quat) -> f32 {
    2.0 * q.y.atan2(q.w)
}

/// A clip's root trajectory, sampled uniformly, relative to the clip's first frame.
#[derive(Debug, Clone, Default)]
pub struct RootTrack {
    step: f32,
    samples: Vec<Planar>,
    start: Planar,
}

/// Samples per second of a root track.
const ROOT_HZ: f32 = 240.0;

impl RootTrack {
    /// Samples the root joint of `clip`.
    ///
    /// # Errors
    /// [`SimError::Anim`] when the clip does not fit the skeleton.
    pub fn sample(clip: &Clip, skeleton: &Skeleton, root: usize) -> Result<Self, SimError> {
        let d = clip.duration();
        let n = ((d * ROOT_HZ).ceil() as usize).max(1);
        let mut cursor = SamplingCursor::new(clip);
        let mut pose = vec![Transform::IDENTITY; skeleton.joint_count()];
        let mut morph = vec![0.0; skeleton.morph_weight_count()];
        let mut samples = Vec::with_capacity(n + 1);
        let mut last_yaw = 0.0f32;
        for i in 0..=n {
            let t = d * i as f32 / n as f32;
            sample_clip(clip, skeleton, t, &mut cursor, &mut pose, &mut morph)?;
            let r = pose[root];
            let mut yaw = yaw_of(r.rotation);
            // Unwrap so interpolation never jumps by 2π.
            if i > 0 {
                while yaw - last_yaw > std::f32::consts::PI {
                    yaw -= 2.0 * std::f32::consts::PI;
                }
                while yaw - last_yaw < -std::f32::consts::PI {
                    yaw += 2.0 * std::f32::consts::PI;
                }
            }
            last_yaw = yaw;
            samples.push(Planar {
                x: r.translation.x,
                z: r.translation.z,
                yaw,
            });
        }
        let start = samples[0];
        Ok(Self {
            step: if n > 0 { d / n as f32 } else { 0.0 },
            samples,
            start,
        })
    }

    /// The root at clip time `t`, relative to the first frame (in the first frame's frame).
    pub fn relative(&self, t: f32) -> Planar {
        if self.samples.len() < 2 || self.step <= 0.0 {
            return Planar::default();
        }
        let f = (t / self.step).clamp(0.0, (self.samples.len() - 1) as f32);
        let i = (f.floor() as usize).min(self.samples.len() - 2);
        let s = f - i as f32;
        let (a, b) = (self.samples[i], self.samples[i + 1]);
        let p = Planar {
            x: a.x + (b.x - a.x) * s,
            z: a.z + (b.z - a.z) * s,
            yaw: a.yaw + (b.yaw - a.yaw) * s,
        };
        self.start.inverse().then(p)
    }

    /// The clip's start root (model space).
    pub fn start(&self) -> Planar {
        self.start
    }

    /// The motion from unbounded playback time `from` to `to` of a clip of `duration`
    /// seconds, in the frame of the root at `from`, across `Loop` wraps (each whole loop adds
    /// the clip's start-to-end motion).
    pub fn delta(&self, from: f32, to: f32, duration: f32, looping: bool) -> Planar {
        if duration <= 0.0 || self.samples.len() < 2 {
            return Planar::default();
        }
        if !looping {
            let (f, t) = (from.clamp(0.0, duration), to.clamp(0.0, duration));
            return self.relative(f).inverse().then(self.relative(t));
        }
        let (kf, kt) = ((from / duration).floor(), (to / duration).floor());
        let (f, t) = (from - kf * duration, to - kt * duration);
        let whole = self.relative(duration);
        let mut m = self.relative(f).inverse();
        let loops = kt - kf;
        if loops >= 0.0 {
            for _ in 0..loops as u32 {
                m = m.then(whole);
            }
        } else {
            for _ in 0..(-loops) as u32 {
                m = m.then(whole.inverse());
            }
        }
        m.then(self.relative(t))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn planar_inverse_and_composition() {
        let a = Planar {
            x: 1.0,
            z: -2.0,
            yaw: 0.7,
        };
        let b = Planar {
            x: 0.3,
            z: 0.5,
            yaw: -0.2,
        };
        let id = a.then(a.inverse());
        assert!(id.x.abs() < 1e-6 && id.z.abs() < 1e-6 && id.yaw.abs() < 1e-6);
        // Matches the 3D transform composition.
        let mut w = Transform::IDENTITY;
        a.apply_to(&mut w);
        b.apply_to(&mut w);
        let c = a.then(b);
        assert!((w.translation.x - c.x).abs() < 1e-5 && (w.translation.z - c.z).abs() < 1e-5);
        assert!((yaw_of(w.rotation) - c.yaw).abs() < 1e-5);
    }
}
