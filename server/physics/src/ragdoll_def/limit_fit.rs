//! The limit-fit stage: when the asset has clips, a hinge turns about the principal axis of
//! the child's rotation vectors (signed like the geometric hinge), a ball joint's limits
//! centre on the clips' mean relative rotation; every range covers what the clips do plus a
//! margin, and at least the profile's range.

use rigstream_anim::glam::{Affine3A, Mat3, Quat, Vec3, Vec4};
use rigstream_anim::local_to_model;

use super::{BodyDef, Builder, frame_from, rotation_of};
use crate::profile::JointLimits;

impl Builder<'_> {
    /// Fits every joint the overrides leave alone to the sampled clips (when there are at
    /// least 8 samples).
    pub(super) fn fit_limits_to_motion(&mut self) {
        let motion = self.motion_models();
        if motion.len() < 8 {
            return;
        }
        let rot = &self.rig.rot;
        for b in 1..self.bodies.len() {
            if self.overrides.joints.contains_key(&self.bodies[b].name) {
                continue;
            }
            let (c, p) = self.joint_pair(b);
            // The child's frame in the parent's, per sample.
            let rels: Vec<Quat> = motion
                .iter()
                .map(|m| (rotation_of(&m[p]).inverse() * rotation_of(&m[c])).normalize())
                .collect();
            let rel0 = rot[p].inverse() * rot[c];
            let body = &mut self.bodies[b];
            match body.limits {
                JointLimits::Revolute { limits_deg } => fit_hinge(body, &rels, rel0, limits_deg),
                JointLimits::Spherical {
                    twist_deg,
                    swing_deg,
                } => fit_ball(body, &rels, rel0, twist_deg, swing_deg),
                _ => {}
            }
        }
    }

    /// Model transforms of every sample pose that has the skeleton's joint count.
    fn motion_models(&self) -> Vec<Vec<Affine3A>> {
        let n = self.skeleton.joint_count();
        self.input
            .motion
            .iter()
            .filter(|p| p.len() == n)
            .filter_map(|p| {
                let mut m = vec![Affine3A::IDENTITY; n];
                local_to_model(self.skeleton, p, &Affine3A::IDENTITY, &mut m)
                    .ok()
                    .map(|_| m)
            })
            .collect()
    }
}

/// A hinge about the principal axis of the rotation vectors away from the build pose, its
/// range the clips' plus 10° each side, at least the profile's span; left as built when the
/// clips turn it less than 5°.
fn fit_hinge(body: &mut BodyDef, rels: &[Quat], rel0: Quat, limits_deg: [f32; 2]) {
    let vs: Vec<Vec3> = rels
        .iter()
        .map(|r| {
            let d = (*r * rel0.inverse()).normalize();
            if d.w < 0.0 { -d } else { d }.to_scaled_axis()
        })
        .collect();
    let mut cov = Mat3::ZERO;
    for v in &vs {
        cov += Mat3::from_cols(*v * v.x, *v * v.y, *v * v.z);
    }
    let mut h = Vec3::new(0.6, 0.7, 0.4);
    for _ in 0..32 {
        h = (cov * h).normalize_or(h);
    }
    let geometric = body.frame_parent * Vec3::X;
    if h.dot(geometric) < 0.0 {
        h = -h;
    }
    let angles: Vec<f32> = vs.iter().map(|v| v.dot(h).to_degrees()).collect();
    let (lo, hi) = min_max(&angles);
    if hi - lo < 5.0 {
        return;
    }
    let bone = body.frame_parent * Vec3::Y;
    body.frame_parent = frame_from(h, bone);
    body.frame_child = (rel0.inverse() * body.frame_parent).normalize();
    let span = limits_deg[1] - limits_deg[0];
    body.limits = JointLimits::Revolute {
        limits_deg: [
            (lo - 10.0).max(-175.0),
            (hi + 10.0).max(lo + span - 10.0).min(175.0),
        ],
    };
}

/// A ball joint centred on the clips' mean relative rotation (sign-aligned quaternion
/// average): the child's frame stays, the parent's frame is where the child's frame sits at
/// the mean pose; twist and swing cover the clips' plus 10°, at least the profile's.
fn fit_ball(body: &mut BodyDef, rels: &[Quat], rel0: Quat, twist_deg: [f32; 2], swing_deg: f32) {
    let mut acc = Vec4::ZERO;
    for r in rels {
        let v = Vec4::from(*r);
        acc += if v.dot(rel0.into()) < 0.0 { -v } else { v };
    }
    let mean = Quat::from_vec4(acc).normalize();
    if !mean.is_finite() {
        return;
    }
    let fc = body.frame_child;
    let fp = (mean * fc).normalize();
    let (mut tw, mut sw) = ([f32::INFINITY, f32::NEG_INFINITY], 0.0f32);
    for r in rels {
        let mut q = fp.inverse() * *r * fc;
        if q.w < 0.0 {
            q = -q;
        }
        let t = (2.0 * q.x.atan2(q.w)).to_degrees();
        tw = [tw[0].min(t), tw[1].max(t)];
        sw = sw.max((q * Vec3::X).angle_between(Vec3::X).to_degrees());
    }
    body.frame_parent = fp;
    body.limits = JointLimits::Spherical {
        // Past 90° of swing the twist angle loses its meaning (and the solver's limit rows
        // with it): cones stay under 85°, twist within ±90°.
        twist_deg: [
            (tw[0] - 10.0).min(twist_deg[0]).max(-90.0),
            (tw[1] + 10.0).max(twist_deg[1]).min(90.0),
        ],
        swing_deg: (sw + 10.0).max(swing_deg).min(85.0),
    };
}

fn min_max(v: &[f32]) -> (f32, f32) {
    v.iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &x| {
            (lo.min(x), hi.max(x))
        })
}
