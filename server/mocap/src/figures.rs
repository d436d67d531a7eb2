//! The before/after figures filters report: jitter as the energy of joint angular
//! acceleration above a cut-off, how far a filter moved the motion below it, peak angular
//! speeds, and the jump at a loop's seam.

use rigstream_anim::glam::DVec3;

use crate::Take;
use crate::butterworth::Butterworth;
use crate::rotation_space::RotationTrack;

/// One figure before and after a filter.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Figure {
    /// What is measured, with its unit.
    pub name: String,
    /// Its value on the filter's input.
    pub before: f64,
    /// Its value on the filter's output.
    pub after: f64,
}

/// The above-cut-off part of `x`: `x` minus its zero-phase low-pass.
fn high_band(x: &[DVec3], f: &Butterworth) -> Vec<DVec3> {
    let mut out = x.to_vec();
    for axis in 0..3 {
        let mut c: Vec<f64> = x.iter().map(|v| v[axis]).collect();
        f.zero_phase(&mut c);
        for (o, l) in out.iter_mut().zip(c) {
            o[axis] -= l;
        }
    }
    out
}

/// The low-pass (zero-phase) of `x`.
fn low_band(x: &[DVec3], f: &Butterworth) -> Vec<DVec3> {
    let high = high_band(x, f);
    x.iter().zip(high).map(|(v, h)| *v - h).collect()
}

/// Σ over `joints` and frames of |second difference × rate²|² of the rotation vectors'
/// part above `cutoff_hz` (rad²/s⁴), with each joint's vectors about `raw`'s reference.
pub fn jitter_energy(raw: &Take, take: &Take, joints: &[usize], cutoff_hz: f64) -> f64 {
    let rate = take.rate_hz as f64;
    let f = Butterworth::new(cutoff_hz, rate, 4);
    let mut sum = 0.0;
    for &j in joints {
        let reference = RotationTrack::new(&raw.rotations(j)).reference;
        let v = RotationTrack::about(reference, &take.rotations(j)).vectors;
        let h = high_band(&v, &f);
        for w in h.windows(3) {
            sum += ((w[2] - 2.0 * w[1] + w[0]) * rate * rate).length_squared();
        }
    }
    sum
}

/// The largest change, in degrees, between the parts below `cutoff_hz` of `a`'s and `b`'s
/// rotations over `joints` (frames paired by index; `b` no longer than `a`).
pub fn low_band_change_deg(a: &Take, b: &Take, joints: &[usize], cutoff_hz: f64) -> f64 {
    let f = Butterworth::new(cutoff_hz, a.rate_hz as f64, 4);
    let mut worst = 0.0f64;
    for &j in joints {
        let reference = RotationTrack::new(&a.rotations(j)).reference;
        let la = low_band(
            &RotationTrack::about(reference, &a.rotations(j)).vectors,
            &f,
        );
        let lb = low_band(
            &RotationTrack::about(reference, &b.rotations(j)).vectors,
            &f,
        );
        for (x, y) in la.iter().zip(&lb) {
            worst = worst.max((*x - *y).length().to_degrees());
        }
    }
    worst
}

/// The fastest any of `joints` turns between two frames, degrees a second.
pub fn peak_angular_speed_deg(take: &Take, joints: &[usize]) -> f64 {
    let mut worst = 0.0f64;
    for &j in joints {
        for w in take.rotations(j).windows(2) {
            worst = worst.max(w[0].angle_between(w[1]) as f64);
        }
    }
    worst.to_degrees() * take.rate_hz as f64
}

/// The largest angle, degrees, between a joint's last and first frame of `take`.
pub fn seam_jump_deg(take: &Take, joints: &[usize]) -> f64 {
    let (Some(first), Some(last)) = (take.frames.first(), take.frames.last()) else {
        return 0.0;
    };
    joints
        .iter()
        .map(|&j| (first[j].rotation.angle_between(last[j].rotation) as f64).to_degrees())
        .fold(0.0, f64::max)
}

/// The largest angle, degrees, between two consecutive frames of a joint, over `joints`.
pub fn largest_step_deg(take: &Take, joints: &[usize]) -> f64 {
    peak_angular_speed_deg(take, joints) / take.rate_hz as f64
}
