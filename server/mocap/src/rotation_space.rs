//! Rotations in a space where filters may treat them as vectors: each joint's rotations as
//! rotation vectors (axis × angle, radians) relative to the joint's mean rotation over the
//! take, the branch of each chosen nearest the previous frame's, so a joint that turns
//! round (a root's yaw) unwraps instead of jumping by 2π. The map back is exact, so a
//! filter that leaves a vector alone leaves its rotation alone.

use rigstream_anim::glam::{DQuat, DVec3, Quat};

/// One joint's rotations as unwrapped rotation vectors about a reference rotation.
#[derive(Debug, Clone)]
pub struct RotationTrack {
    /// The reference: the normalised mean of the rotations, signs aligned to the first.
    pub reference: DQuat,
    /// `log(reference⁻¹ · q)` per frame, each branch nearest the one before.
    pub vectors: Vec<DVec3>,
}

impl RotationTrack {
    /// The track of `rotations` (any non-empty sequence of unit quaternions).
    pub fn new(rotations: &[Quat]) -> Self {
        Self::about(mean(rotations), rotations)
    }

    /// The track of `rotations` about a given reference (to compare two versions of one
    /// joint's rotations in one space).
    pub fn about(reference: DQuat, rotations: &[Quat]) -> Self {
        let inv = reference.inverse();
        let mut vectors = Vec::with_capacity(rotations.len());
        let mut prev = DVec3::ZERO;
        for q in rotations {
            let v = nearest_branch(inv * q.as_dquat(), prev);
            vectors.push(v);
            prev = v;
        }
        Self { reference, vectors }
    }

    /// The rotation a vector of this track stands for.
    pub fn rotation(&self, v: DVec3) -> Quat {
        let q = (self.reference * exp(v)).normalize();
        // Keep the source's sign convention stable: w ≥ 0 where it matters little, and
        // callers compare rotations by angle, not by component.
        q.as_quat()
    }

    /// Every frame's rotation.
    pub fn rotations(&self) -> Vec<Quat> {
        self.vectors.iter().map(|v| self.rotation(*v)).collect()
    }
}

/// The normalised sum of the rotations with each sign flipped to agree with the first.
fn mean(rotations: &[Quat]) -> DQuat {
    let Some(first) = rotations.first().map(|q| q.as_dquat()) else {
        return DQuat::IDENTITY;
    };
    let mut sum = DQuat::from_xyzw(0.0, 0.0, 0.0, 0.0);
    for q in rotations {
        let q = q.as_dquat();
        sum += if q.dot(first) < 0.0 { -q } else { q };
    }
    if sum.length_squared() < 1e-24 {
        first
    } else {
        sum.normalize()
    }
}

/// `exp(v / 2)`: the unit quaternion of rotation vector `v`.
pub fn exp(v: DVec3) -> DQuat {
    let angle = v.length();
    if angle < 1e-12 {
        return DQuat::from_xyzw(v.x * 0.5, v.y * 0.5, v.z * 0.5, 1.0).normalize();
    }
    DQuat::from_axis_angle(v / angle, angle)
}

/// The rotation vector of `q` whose branch `axis · (θ + 2πk)` lies nearest `near`.
pub(crate) fn nearest_branch(q: DQuat, near: DVec3) -> DVec3 {
    let xyz = DVec3::new(q.x, q.y, q.z);
    let s = xyz.length();
    if s < 1e-15 {
        // Identity or a full turn: 0 or the turn nearest `near` about its own axis.
        let a = near.length();
        if a < 1e-12 {
            return DVec3::ZERO;
        }
        let turns = (a / std::f64::consts::TAU).round();
        return near / a * turns * std::f64::consts::TAU;
    }
    let axis = xyz / s;
    let theta = 2.0 * s.atan2(q.w);
    let along = near.dot(axis);
    let k = ((along - theta) / std::f64::consts::TAU).round();
    axis * (theta + k * std::f64::consts::TAU)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_spin_unwraps_and_maps_back_exactly() {
        // A yaw spinning 3 turns over 300 frames: the vectors grow steadily past π.
        let qs: Vec<Quat> = (0..300)
            .map(|f| Quat::from_rotation_y(f as f32 * std::f32::consts::TAU * 3.0 / 300.0))
            .collect();
        let t = RotationTrack::new(&qs);
        for w in t.vectors.windows(2) {
            assert!(
                (w[1] - w[0]).length() < 0.07,
                "a jump of {}",
                (w[1] - w[0]).length()
            );
        }
        for (q, back) in qs.iter().zip(t.rotations()) {
            let d = (*q - back).length().min((*q + back).length());
            assert!(d < 1e-5, "{q} came back as {back}");
        }
    }
}
