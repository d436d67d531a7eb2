//! Animation clips: keyframed translation, rotation, scale and morph-weight tracks.
//!
//! Clips are immutable once built. [`Track::new`] validates the keys and precomputes what
//! makes sampling cheap: whether the keys are uniformly spaced (then a key is found by one
//! multiply, no search) and whether normalised lerp is accurate enough for a rotation track
//! (see [`NLERP_MAX_ERROR_RAD`]).

use glam::{Quat, Vec3};

use crate::AnimError;

/// How values between two keys are computed (glTF's `sampler.interpolation`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Interpolation {
    /// Hold the value of the previous key.
    Step,
    /// Linear for vectors; shortest-path slerp (or nlerp where accurate, see
    /// [`NLERP_MAX_ERROR_RAD`]) for rotations.
    Linear,
    /// glTF cubic Hermite spline: values are stored as (in-tangent, value, out-tangent) triples.
    CubicSpline,
}

/// The largest rotation error, in radians, that replacing slerp by normalised lerp may
/// introduce on a linear rotation track.
///
/// For two keys `Ω` apart (the 4-D angle between the quaternions, half the rotation angle),
/// nlerp's rotation angle differs from slerp's by at most
/// `2·max_t |atan2(t·sin Ω, 1 − t + t·cos Ω) − t·Ω| ≈ 0.032·Ω³`. A track whose widest key
/// interval stays within this bound (about 7.8° of rotation between keys: any mocap at
/// 30 Hz and up) is sampled with nlerp; other tracks use exact slerp.
pub const NLERP_MAX_ERROR_RAD: f32 = 1.0e-5;

/// Values a track can hold.
pub trait TrackValue: Copy + std::fmt::Debug + PartialEq + Send + Sync + 'static {
    /// Whether all components are finite.
    fn finite(&self) -> bool;
}

impl TrackValue for Vec3 {
    fn finite(&self) -> bool {
        self.is_finite()
    }
}

impl TrackValue for Quat {
    fn finite(&self) -> bool {
        self.is_finite()
    }
}

impl TrackValue for f32 {
    fn finite(&self) -> bool {
        self.is_finite()
    }
}

/// Uniform key spacing, found at build time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Uniform {
    pub start: f32,
    pub inv_step: f32,
}

/// One animated property of one joint (or one morph slot's weights).
#[derive(Debug, Clone, PartialEq)]
pub struct Track<T> {
    target: u16,
    interpolation: Interpolation,
    times: Box<[f32]>,
    values: Box<[T]>,
    /// Values per key per output element: 1 for joint tracks, the target count for morph tracks.
    width: usize,
    pub(crate) uniform: Option<Uniform>,
    pub(crate) nlerp: bool,
}

impl<T: TrackValue> Track<T> {
    /// Builds a track for `target` (a joint index, or a morph slot for morph tracks).
    ///
    /// `width` is how many values one key holds (1 for joint tracks, the number of targets for
    /// morph-weight tracks); cubic-spline tracks store `3 × width` values per key
    /// (in-tangents, values, out-tangents, as glTF lays them out).
    ///
    /// # Errors
    /// [`AnimError::BadTrackShape`], [`AnimError::BadKeyTimes`] or [`AnimError::NonFinite`].
    pub fn new(
        target: u16,
        interpolation: Interpolation,
        times: Vec<f32>,
        values: Vec<T>,
        width: usize,
        label: &str,
    ) -> Result<Self, AnimError> {
        let per_key = width
            * if interpolation == Interpolation::CubicSpline {
                3
            } else {
                1
            };
        if times.is_empty() || width == 0 || values.len() != times.len() * per_key {
            return Err(AnimError::BadTrackShape {
                target: label.to_string(),
                keys: times.len(),
                values: values.len(),
            });
        }
        for (i, w) in times.windows(2).enumerate() {
            if w[1].partial_cmp(&w[0]) != Some(std::cmp::Ordering::Greater) {
                return Err(AnimError::BadKeyTimes {
                    target: label.to_string(),
                    key: i + 1,
                });
            }
        }
        if let Some(i) = times.iter().position(|t| !t.is_finite()) {
            return Err(AnimError::BadKeyTimes {
                target: label.to_string(),
                key: i,
            });
        }
        if values.iter().any(|v| !v.finite()) {
            return Err(AnimError::NonFinite {
                what: format!("key values of {label}"),
            });
        }
        let uniform = detect_uniform(&times);
        Ok(Self {
            target,
            interpolation,
            times: times.into_boxed_slice(),
            values: values.into_boxed_slice(),
            width,
            uniform,
            nlerp: false,
        })
    }

    /// The joint (or morph slot) this track drives.
    #[inline]
    pub fn target(&self) -> u16 {
        self.target
    }

    /// The interpolation mode.
    pub fn interpolation(&self) -> Interpolation {
        self.interpolation
    }

    /// Key times in seconds.
    #[inline]
    pub fn times(&self) -> &[f32] {
        &self.times
    }

    /// Key values (see [`Track::new`] for the layout).
    #[inline]
    pub fn values(&self) -> &[T] {
        &self.values
    }

    /// Values per key (before the ×3 of cubic splines).
    #[inline]
    pub fn width(&self) -> usize {
        self.width
    }

    /// Time of the last key.
    pub fn end_time(&self) -> f32 {
        *self.times.last().unwrap_or(&0.0)
    }

    /// Time of the first key.
    pub fn start_time(&self) -> f32 {
        *self.times.first().unwrap_or(&0.0)
    }
}

impl Track<Quat> {
    /// Normalises the key rotations and decides between slerp and nlerp (see
    /// [`NLERP_MAX_ERROR_RAD`]). Called by [`Clip::new`].
    fn prepare_rotations(&mut self) {
        if self.interpolation != Interpolation::CubicSpline {
            for q in self.values.iter_mut() {
                let n = q.length();
                if n > 0.0 {
                    *q /= n;
                } else {
                    *q = Quat::IDENTITY;
                }
            }
        }
        if self.interpolation == Interpolation::Linear {
            let mut widest = 0.0f32;
            for w in self.values.windows(2) {
                let d = w[0].dot(w[1]).abs().min(1.0);
                widest = widest.max(d.acos());
            }
            self.nlerp = nlerp_error(widest) <= NLERP_MAX_ERROR_RAD;
        }
    }
}

/// The largest rotation-angle error of nlerp against slerp for keys `omega` apart (4-D angle).
pub fn nlerp_error(omega: f32) -> f32 {
    let omega = omega as f64;
    let mut worst = 0.0f64;
    for i in 1..64 {
        let t = i as f64 / 64.0;
        let a = (t * omega.sin()).atan2(1.0 - t + t * omega.cos());
        worst = worst.max((a - t * omega).abs());
    }
    (2.0 * worst) as f32
}

fn detect_uniform(times: &[f32]) -> Option<Uniform> {
    if times.len() < 2 {
        return None;
    }
    let n = times.len() - 1;
    let step = (times[n] - times[0]) / n as f32;
    if step <= 0.0 {
        return None;
    }
    let tolerance = step * 1e-3;
    let uniform = times
        .iter()
        .enumerate()
        .all(|(i, &t)| (t - (times[0] + step * i as f32)).abs() <= tolerance);
    uniform.then(|| Uniform {
        start: times[0],
        inv_step: 1.0 / step,
    })
}

/// A named animation: tracks for joints and morph slots of one skeleton.
#[derive(Debug, Clone, PartialEq)]
pub struct Clip {
    /// Name from the source (glTF animation name, BVH file stem), or a generated one.
    pub name: String,
    duration: f32,
    translations: Vec<Track<Vec3>>,
    rotations: Vec<Track<Quat>>,
    scales: Vec<Track<Vec3>>,
    morph_weights: Vec<Track<f32>>,
    /// Named markers (seconds from clip start), e.g. foot-down or the hit frame of a punch.
    pub markers: Vec<(String, f32)>,
    /// Whether every joint track has the same key times (mocap, baked exports): sampling then
    /// finds the keys once per clip instead of once per track.
    pub(crate) shared_times: bool,
}

impl Clip {
    /// Builds a clip. Its duration is the latest key time of any track (at least 0).
    ///
    /// `joint_count` and `morph_slot_count` bound the track targets.
    ///
    /// # Errors
    /// [`AnimError::IndexOutOfRange`] for a track whose target is past the skeleton.
    pub fn new(
        name: String,
        translations: Vec<Track<Vec3>>,
        rotations: Vec<Track<Quat>>,
        scales: Vec<Track<Vec3>>,
        morph_weights: Vec<Track<f32>>,
        joint_count: usize,
        morph_slot_count: usize,
    ) -> Result<Self, AnimError> {
        let joint_targets = translations
            .iter()
            .map(Track::target)
            .chain(rotations.iter().map(Track::target))
            .chain(scales.iter().map(Track::target));
        for t in joint_targets {
            if t as usize >= joint_count {
                return Err(AnimError::IndexOutOfRange {
                    what: "track joint",
                    index: t as usize,
                    len: joint_count,
                });
            }
        }
        for t in &morph_weights {
            if t.target() as usize >= morph_slot_count {
                return Err(AnimError::IndexOutOfRange {
                    what: "morph track slot",
                    index: t.target() as usize,
                    len: morph_slot_count,
                });
            }
        }
        let mut rotations = rotations;
        for r in &mut rotations {
            r.prepare_rotations();
        }
        let duration = translations
            .iter()
            .map(Track::end_time)
            .chain(rotations.iter().map(Track::end_time))
            .chain(scales.iter().map(Track::end_time))
            .chain(morph_weights.iter().map(Track::end_time))
            .fold(0.0f32, f32::max);
        let mut joint_times = translations
            .iter()
            .map(Track::times)
            .chain(rotations.iter().map(Track::times))
            .chain(scales.iter().map(Track::times));
        let shared_times = match joint_times.next() {
            Some(first) => joint_times.all(|t| t == first),
            None => false,
        };
        Ok(Self {
            shared_times,
            name,
            duration,
            translations,
            rotations,
            scales,
            morph_weights,
            markers: Vec::new(),
        })
    }

    /// Length in seconds.
    #[inline]
    pub fn duration(&self) -> f32 {
        self.duration
    }

    /// Translation tracks.
    pub fn translations(&self) -> &[Track<Vec3>] {
        &self.translations
    }

    /// Rotation tracks.
    pub fn rotations(&self) -> &[Track<Quat>] {
        &self.rotations
    }

    /// Scale tracks.
    pub fn scales(&self) -> &[Track<Vec3>] {
        &self.scales
    }

    /// Morph-weight tracks (target = morph slot index).
    pub fn morph_weights(&self) -> &[Track<f32>] {
        &self.morph_weights
    }

    /// Total number of tracks.
    pub fn track_count(&self) -> usize {
        self.translations.len()
            + self.rotations.len()
            + self.scales.len()
            + self.morph_weights.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejects_decreasing_times() {
        let r = Track::new(
            0,
            Interpolation::Linear,
            vec![0.0, 1.0, 0.5],
            vec![Vec3::ZERO; 3],
            1,
            "t",
        );
        assert!(matches!(r, Err(AnimError::BadKeyTimes { key: 2, .. })));
    }

    #[test]
    fn rejects_nan_times_and_values() {
        let r = Track::new(
            0,
            Interpolation::Linear,
            vec![f32::NAN],
            vec![Vec3::ZERO],
            1,
            "t",
        );
        assert!(matches!(r, Err(AnimError::BadKeyTimes { .. })));
        let r = Track::new(0, Interpolation::Linear, vec![0.0], vec![Vec3::NAN], 1, "t");
        assert!(matches!(r, Err(AnimError::NonFinite { .. })));
    }

    #[test]
    fn rejects_cubic_without_tangents() {
        let r = Track::new(
            0,
            Interpolation::CubicSpline,
            vec![0.0, 1.0],
            vec![Vec3::ZERO; 2],
            1,
            "t",
        );
        assert!(matches!(r, Err(AnimError::BadTrackShape { .. })));
    }

    #[test]
    fn detects_uniform_spacing() {
        let times: Vec<f32> = (0..100).map(|i| i as f32 / 120.0).collect();
        let t = Track::new(
            0,
            Interpolation::Linear,
            times,
            vec![Vec3::ZERO; 100],
            1,
            "t",
        )
        .unwrap();
        assert!(t.uniform.is_some());
        let t = Track::new(
            0,
            Interpolation::Linear,
            vec![0.0, 0.1, 0.5],
            vec![Vec3::ZERO; 3],
            1,
            "t",
        )
        .unwrap();
        assert!(t.uniform.is_none());
    }

    #[test]
    fn nlerp_only_for_dense_rotation_keys() {
        let dense = vec![Quat::IDENTITY, Quat::from_rotation_y(0.05)];
        let sparse = vec![Quat::IDENTITY, Quat::from_rotation_y(1.5)];
        let make = |v: Vec<Quat>| {
            let t = Track::new(0, Interpolation::Linear, vec![0.0, 1.0], v, 1, "r").unwrap();
            Clip::new("c".into(), vec![], vec![t], vec![], vec![], 1, 0).unwrap()
        };
        assert!(make(dense).rotations()[0].nlerp);
        assert!(!make(sparse).rotations()[0].nlerp);
    }

    #[test]
    fn nlerp_error_grows_cubically() {
        let e1 = nlerp_error(0.1);
        let e2 = nlerp_error(0.2);
        assert!(e1 > 0.0 && (e2 / e1 - 8.0).abs() < 0.5, "{e1} {e2}");
    }

    #[test]
    fn clip_rejects_track_past_skeleton() {
        let t = Track::new(5, Interpolation::Step, vec![0.0], vec![Vec3::ZERO], 1, "t").unwrap();
        let r = Clip::new("c".into(), vec![t], vec![], vec![], vec![], 3, 0);
        assert!(matches!(
            r,
            Err(AnimError::IndexOutOfRange { index: 5, .. })
        ));
    }
}
