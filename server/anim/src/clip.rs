//! Animation clips: keyframed translation, rotation, scale and morph-weight tracks.
//!
//! Clips are immutable once built. [`Track::new`] validates the keys and precomputes what
//! makes sampling cheap: whether the keys are uniformly spaced (then a key is found by one
//! multiply, no search) and whether normalised lerp is accurate enough for a rotation track
//! (see [`NLERP_MAX_ERROR_RAD`]).

use glam::{Quat, Vec3};

use crate::AnimError;
use crate::dense_keys::DenseKeys;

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
/// interval stays within this bound (about 7.8° of rotation between keys: nearly every
/// interval of mocap at 30 Hz and up) is sampled with nlerp; wider intervals use exact slerp.
/// The choice is made per key interval when the clip is built.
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
    /// Linear rotation tracks: per key interval, the angle `θ` between its keys (4-D, after
    /// the shortest-path flip) and `1 / sin θ` where the interval needs slerp (nlerp would
    /// miss by more than [`NLERP_MAX_ERROR_RAD`]), `θ = 0` where nlerp is used; empty when
    /// every interval takes nlerp.
    pub(crate) slerp: Box<[[f32; 2]]>,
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
            slerp: Box::default(),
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
            // nlerp is accurate enough on an interval whose keys are at most `nlerp_max_omega`
            // apart (4-D angle), i.e. whose |dot| is at least its cosine.
            let min_dot = nlerp_max_omega().cos();
            let table: Vec<[f32; 2]> = self
                .values
                .windows(2)
                .map(|w| {
                    let d = w[0].dot(w[1]).abs();
                    if d >= min_dot {
                        return [0.0, 0.0];
                    }
                    // What glam's `Quat::slerp` computes for these keys, once.
                    let theta = acos_approx(d);
                    [theta, 1.0 / libm::sinf(theta)]
                })
                .collect();
            if table.iter().any(|t| t[0] > 0.0) {
                self.slerp = table.into_boxed_slice();
            }
        }
    }
}

impl Track<Quat> {
    /// Whether the interval from key `k` to `k + 1` is sampled with exact slerp rather than
    /// nlerp (see [`NLERP_MAX_ERROR_RAD`]).
    #[inline]
    pub fn needs_slerp(&self, k: usize) -> bool {
        self.slerp.get(k).is_some_and(|t| t[0] > 0.0)
    }

    /// Slerp of the interval from key `k` to `k + 1` at fraction `s`, bit for bit what
    /// `glam`'s `Quat::slerp` gives, with its angle and `1 / sin θ` from the table:
    /// `(a·sin((1 − s)θ) + ±b·sin(sθ)) · (1 / sin θ)`, `b` flipped onto `a`'s hemisphere.
    #[inline]
    pub(crate) fn slerp_at(&self, k: usize, s: f32) -> Quat {
        let [theta, inv_sin] = self.slerp[k];
        let (a, b) = (self.values[k], self.values[k + 1]);
        let b = if a.dot(b) < 0.0 { -b } else { b };
        slerp_weights(a, b, theta, inv_sin, s)
    }
}

/// `(a·sin((1 − s)θ) + b·sin(sθ)) · inv_sin`, in `glam`'s operation order.
#[inline]
pub(crate) fn slerp_weights(a: Quat, b: Quat, theta: f32, inv_sin: f32, s: f32) -> Quat {
    let s1 = sinf_first_quadrant(theta * (1.0 - s));
    let s2 = sinf_first_quadrant(theta * s);
    (a * s1 + b * s2) * inv_sin
}

/// `libm::sinf` (what glam's slerp calls), bit for bit, inlined for `x` in `[0, 3π/4]`: the
/// first quadrant is where slerp weights live. musl's kernels (FreeBSD's `k_sinf` and
/// `k_cosf`, f64 polynomials) and thresholds, copied; other inputs go to `libm::sinf`.
#[inline]
pub(crate) fn sinf_first_quadrant(x: f32) -> f32 {
    let ix = x.to_bits();
    if ix < 0x3980_0000 {
        // |x| < 2⁻¹² (and +0): sin x = x; negative inputs have the sign bit set.
        return x;
    }
    if ix <= 0x3f49_0fda {
        // x ≲ π/4
        return k_sinf(f64::from(x));
    }
    if ix <= 0x4016_cbe3 {
        // x ≲ 3π/4: cos(x − π/2)
        return k_cosf(f64::from(x) - std::f64::consts::FRAC_PI_2);
    }
    libm::sinf(x)
}

/// `glam`'s `acos_approx` (after DirectXMath's `XMScalarAcos`, a 7-degree minimax
/// polynomial), copied so the slerp table holds exactly the angle `Quat::slerp` computes.
fn acos_approx(v: f32) -> f32 {
    let nonnegative = v >= 0.0;
    let x = v.abs();
    let mut omx = 1.0 - x;
    if omx < 0.0 {
        omx = 0.0;
    }
    let root = omx.sqrt();
    #[allow(clippy::approx_constant)]
    let mut result =
        ((((((-0.001_262_491_1 * x + 0.006_670_09) * x - 0.017_088_126) * x + 0.030_891_88) * x
            - 0.050_174_303)
            * x
            + 0.088_978_99)
            * x
            - 0.214_598_8)
            * x
            + 1.570_796_3;
    result *= root;
    if nonnegative {
        result
    } else {
        std::f32::consts::PI - result
    }
}

// musl's kernel coefficients, verbatim (each literal parses to the f64 musl uses).
#[allow(clippy::excessive_precision)]
const K_SIN: [f64; 4] = [
    -0.166666666416265235595,
    0.0083333293858894631756,
    -0.000198393348360966317347,
    0.0000027183114939898219064,
];
#[allow(clippy::excessive_precision)]
const K_COS: [f64; 4] = [
    -0.499999997251031003120,
    0.0416666233237390631894,
    -0.00138867637746099294692,
    0.0000243904487962774090654,
];

/// musl's `__sindf`: `sin x` for `|x| ≤ π/4`, rounded to f32.
#[inline(always)]
pub(crate) fn k_sinf(x: f64) -> f32 {
    let z = x * x;
    let w = z * z;
    let r = K_SIN[2] + z * K_SIN[3];
    let s = z * x;
    ((x + s * (K_SIN[0] + z * K_SIN[1])) + s * w * r) as f32
}

/// musl's `__cosdf`: `cos x` for `|x| ≤ π/4`, rounded to f32.
#[inline(always)]
pub(crate) fn k_cosf(x: f64) -> f32 {
    let z = x * x;
    let w = z * z;
    let r = K_COS[2] + z * K_COS[3];
    (((1.0 + z * K_COS[0]) + w * K_COS[1]) + (w * z) * r) as f32
}

/// The widest key interval (4-D angle between the quaternions) nlerp may span within
/// [`NLERP_MAX_ERROR_RAD`]; [`nlerp_error`] grows monotonically, so one bisection finds it.
fn nlerp_max_omega() -> f32 {
    static OMEGA: std::sync::OnceLock<f32> = std::sync::OnceLock::new();
    *OMEGA.get_or_init(|| {
        let (mut lo, mut hi) = (0.0f32, 1.0f32);
        for _ in 0..40 {
            let mid = 0.5 * (lo + hi);
            if nlerp_error(mid) <= NLERP_MAX_ERROR_RAD {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        lo
    })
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

/// Heap bytes of a clip's keys, per copy ([`Clip::memory`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ClipMemory {
    /// The keyframed tracks: times, values and slerp tables.
    pub tracks: usize,
    /// The frame-major dense keys (0 for a clip without one shared linear key grid).
    pub dense: usize,
    /// The joint-major rotation copy the batched samplers gather from, once built (0 for a
    /// clip without dense rotation keys).
    pub joint_major: usize,
    /// Whether that copy is built: on the first batched use, so a clip no batch plays never
    /// holds it.
    pub joint_major_built: bool,
}

impl ClipMemory {
    /// Bytes held now: the tracks, the dense keys and the joint-major copy if built.
    pub fn resident(&self) -> usize {
        self.tracks
            + self.dense
            + if self.joint_major_built {
                self.joint_major
            } else {
                0
            }
    }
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
    /// The joint keys laid out frame-major when the tracks allow it (see
    /// [`crate::dense_keys`]).
    pub(crate) dense: Option<DenseKeys>,
    /// One past the largest joint target and morph slot of any track (0 when none).
    target_bounds: (usize, usize),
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
        let dense = if shared_times {
            DenseKeys::build(&translations, &rotations, &scales, joint_count)
        } else {
            None
        };
        let target_bounds = (
            translations
                .iter()
                .map(Track::target)
                .chain(rotations.iter().map(Track::target))
                .chain(scales.iter().map(Track::target))
                .map(|t| t as usize + 1)
                .max()
                .unwrap_or(0),
            morph_weights
                .iter()
                .map(|t| t.target() as usize + 1)
                .max()
                .unwrap_or(0),
        );
        Ok(Self {
            shared_times,
            dense,
            target_bounds,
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

    /// Heap bytes the clip holds, by copy of its keys ([`ClipMemory`]).
    pub fn memory(&self) -> ClipMemory {
        fn bytes<T>(tracks: &[Track<T>]) -> usize {
            tracks
                .iter()
                .map(|t| {
                    t.times.len() * size_of::<f32>()
                        + t.values.len() * size_of::<T>()
                        + t.slerp.len() * size_of::<[f32; 2]>()
                })
                .sum()
        }
        let (dense, joint_major, joint_major_built) =
            self.dense.as_ref().map_or((0, 0, false), DenseKeys::bytes);
        ClipMemory {
            tracks: bytes(&self.translations)
                + bytes(&self.rotations)
                + bytes(&self.scales)
                + bytes(&self.morph_weights),
            dense,
            joint_major,
            joint_major_built,
        }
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

    /// One past the largest joint target and the largest morph slot of any track.
    pub(crate) fn target_bounds(&self) -> (usize, usize) {
        self.target_bounds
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
        assert!(!make(dense).rotations()[0].needs_slerp(0));
        assert!(make(sparse).rotations()[0].needs_slerp(0));
        // Chosen per interval: a dense interval followed by a sparse one.
        let t = Track::new(
            0,
            Interpolation::Linear,
            vec![0.0, 1.0, 2.0],
            vec![
                Quat::IDENTITY,
                Quat::from_rotation_y(0.05),
                Quat::from_rotation_y(1.5),
            ],
            1,
            "r",
        )
        .unwrap();
        let c = Clip::new("c".into(), vec![], vec![t], vec![], vec![], 1, 0).unwrap();
        assert!(!c.rotations()[0].needs_slerp(0));
        assert!(c.rotations()[0].needs_slerp(1));
    }

    #[test]
    fn table_slerp_is_glams_slerp_bit_for_bit() {
        for (angle, s) in [(0.2f32, 0.3f32), (1.0, 0.5), (2.5, 0.9), (3.1, 0.01)] {
            let a = Quat::from_rotation_x(0.4);
            let b = a * Quat::from_axis_angle(Vec3::new(1.0, 2.0, -0.5).normalize(), angle);
            let t = Track::new(
                0,
                Interpolation::Linear,
                vec![0.0, 1.0],
                vec![a, -b],
                1,
                "r",
            )
            .unwrap();
            let c = Clip::new("c".into(), vec![], vec![t], vec![], vec![], 1, 0).unwrap();
            let r = &c.rotations()[0];
            assert!(r.needs_slerp(0));
            let got = r.slerp_at(0, s);
            let want = Quat::from_rotation_x(0.4)
                * Quat::from_axis_angle(Vec3::new(1.0, 2.0, -0.5).normalize(), angle * s);
            // Component distance (about half the rotation error; `angle_between` is too coarse
            // in f32 near zero).
            let want = if got.dot(want) < 0.0 { -want } else { want };
            let err = (got - want).length();
            assert!(err < 1e-6, "{angle} {s}: {err}");
            assert!((got.length() - 1.0).abs() < 1e-6);
        }
        // Bit for bit glam's slerp, on wide intervals of any angle.
        for i in 2..40 {
            let a = Quat::from_rotation_z(0.3 * i as f32);
            let b =
                a * Quat::from_axis_angle(Vec3::new(0.2, 1.0, 0.3).normalize(), 0.08 * i as f32);
            let b = if i % 3 == 0 { -b } else { b };
            let t =
                Track::new(0, Interpolation::Linear, vec![0.0, 1.0], vec![a, b], 1, "r").unwrap();
            let c = Clip::new("c".into(), vec![], vec![t], vec![], vec![], 1, 0).unwrap();
            let r = &c.rotations()[0];
            assert!(r.needs_slerp(0), "{i}");
            let (a, b) = (r.values()[0], r.values()[1]);
            for s in [0.01, 0.25, 0.5, 0.9] {
                assert_eq!(
                    r.slerp_at(0, s).to_array(),
                    a.slerp(b, s).to_array(),
                    "{i} {s}"
                );
            }
        }
    }

    #[test]
    fn inlined_sine_is_libms_bit_for_bit() {
        let end = std::f32::consts::PI.to_bits();
        let thresholds = [0x3980_0000u32, 0x3f49_0fda, 0x4016_cbe3];
        let near = thresholds.iter().flat_map(|&t| t - 3..t + 3);
        for bits in (0..end).step_by(1021).chain(near).chain([end]) {
            let x = f32::from_bits(bits);
            assert_eq!(
                sinf_first_quadrant(x).to_bits(),
                libm::sinf(x).to_bits(),
                "sin({x})"
            );
        }
        for x in [-0.5f32, -0.0, 4.0, 100.0] {
            assert_eq!(sinf_first_quadrant(x).to_bits(), libm::sinf(x).to_bits());
        }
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
