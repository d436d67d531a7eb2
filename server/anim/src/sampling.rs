//! Sampling a clip at a time into a local pose, and mapping playback time onto a clip.
//!
//! The job keeps one key cursor per track ([`SamplingCursor`]): forward playback finds its
//! keys by stepping the cursor, uniformly spaced keys by one multiply, and only a jump (seek,
//! backwards time) falls back to a binary search.

use glam::{Quat, Vec3};

use crate::clip::{Interpolation, Track, Uniform};
use crate::transform::normalize_quat;
use crate::{AnimError, Clip, Skeleton, Transform};

/// Per-track key positions remembered between samples of one clip instance.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SamplingCursor {
    keys: Vec<u32>,
}

impl SamplingCursor {
    /// A cursor for `clip`, all tracks at their first key. Allocates once.
    pub fn new(clip: &Clip) -> Self {
        Self {
            keys: vec![0; clip.track_count()],
        }
    }

    /// Whether the cursor has one slot per track of `clip` (a cursor is only a hint: any
    /// cursor that fits gives the same samples, just faster or slower).
    pub fn fits(&self, clip: &Clip) -> bool {
        self.keys.len() == clip.track_count()
    }

    /// Forgets the remembered keys (after a seek the cursor recovers by itself; this is only
    /// needed to reuse a cursor for another clip with the same track count).
    pub fn reset(&mut self) {
        self.keys.fill(0);
    }
}

/// Where a time falls among a track's keys: key `k` and the fraction `s` towards key `k + 1`.
/// `s == 0` means "exactly key `k`" (and covers clamping before the first / after the last).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Span {
    pub(crate) k: usize,
    pub(crate) s: f32,
    dt: f32,
}

#[inline]
fn locate(times: &[f32], uniform: Option<Uniform>, t: f32, cursor: &mut u32) -> Span {
    let n = times.len();
    let last = n - 1;
    if n == 1 || t <= times[0] {
        return Span {
            k: 0,
            s: 0.0,
            dt: 0.0,
        };
    }
    if t >= times[last] {
        return Span {
            k: last,
            s: 0.0,
            dt: 0.0,
        };
    }
    // Find k with times[k] <= t < times[k + 1], k in 0..last.
    let mut k = match uniform {
        Some(u) => (((t - u.start) * u.inv_step) as usize).min(last - 1),
        None => (*cursor as usize).min(last - 1),
    };
    let mut steps = 0;
    while times[k] > t && k > 0 && steps < 4 {
        k -= 1;
        steps += 1;
    }
    while times[k + 1] <= t && steps < 4 {
        k += 1;
        steps += 1;
    }
    if times[k] > t || times[k + 1] <= t {
        // A jump: binary search. partition_point gives the first key after t.
        k = times.partition_point(|&x| x <= t) - 1;
    }
    *cursor = k as u32;
    let dt = times[k + 1] - times[k];
    Span {
        k,
        s: (t - times[k]) / dt,
        dt,
    }
}

#[inline]
fn hermite(s: f32) -> (f32, f32, f32, f32) {
    let s2 = s * s;
    let s3 = s2 * s;
    (
        2.0 * s3 - 3.0 * s2 + 1.0,
        s3 - 2.0 * s2 + s,
        -2.0 * s3 + 3.0 * s2,
        s3 - s2,
    )
}

#[inline]
fn sample_vec3(track: &Track<Vec3>, t: f32, cursor: &mut u32) -> Vec3 {
    vec3_at(track, locate(track.times(), track.uniform, t, cursor))
}

#[inline]
pub(crate) fn vec3_at(track: &Track<Vec3>, span: Span) -> Vec3 {
    let v = track.values();
    match track.interpolation() {
        Interpolation::CubicSpline => {
            let k = span.k;
            if span.s == 0.0 {
                return v[3 * k + 1];
            }
            let (h00, h10, h01, h11) = hermite(span.s);
            v[3 * k + 1] * h00
                + v[3 * k + 2] * (h10 * span.dt)
                + v[3 * (k + 1) + 1] * h01
                + v[3 * (k + 1)] * (h11 * span.dt)
        }
        _ if span.s == 0.0 => v[span.k],
        Interpolation::Step => v[span.k],
        Interpolation::Linear => v[span.k].lerp(v[span.k + 1], span.s),
    }
}

#[inline]
fn sample_quat(track: &Track<Quat>, t: f32, cursor: &mut u32) -> Quat {
    quat_at(track, locate(track.times(), track.uniform, t, cursor))
}

#[inline]
pub(crate) fn quat_at(track: &Track<Quat>, span: Span) -> Quat {
    let v = track.values();
    match track.interpolation() {
        Interpolation::CubicSpline => {
            let k = span.k;
            if span.s == 0.0 {
                return normalize_quat(v[3 * k + 1]);
            }
            let (h00, h10, h01, h11) = hermite(span.s);
            let q = v[3 * k + 1] * h00
                + v[3 * k + 2] * (h10 * span.dt)
                + v[3 * (k + 1) + 1] * h01
                + v[3 * (k + 1)] * (h11 * span.dt);
            normalize_quat(q)
        }
        _ if span.s == 0.0 => v[span.k],
        Interpolation::Step => v[span.k],
        Interpolation::Linear => {
            let a = v[span.k];
            let b = v[span.k + 1];
            if !track.needs_slerp(span.k) {
                let b = if a.dot(b) < 0.0 { -b } else { b };
                normalize_quat(a + (b - a) * span.s)
            } else {
                track.slerp_at(span.k, span.s)
            }
        }
    }
}

fn sample_weights(track: &Track<f32>, t: f32, cursor: &mut u32, out: &mut [f32]) {
    let span = locate(track.times(), track.uniform, t, cursor);
    let v = track.values();
    let w = track.width();
    match track.interpolation() {
        Interpolation::CubicSpline => {
            let k = span.k;
            let key = |k: usize, part: usize, i: usize| v[(3 * k + part) * w + i];
            if span.s == 0.0 {
                for (i, o) in out.iter_mut().enumerate() {
                    *o = key(k, 1, i);
                }
                return;
            }
            let (h00, h10, h01, h11) = hermite(span.s);
            for (i, o) in out.iter_mut().enumerate() {
                *o = key(k, 1, i) * h00
                    + key(k, 2, i) * h10 * span.dt
                    + key(k + 1, 1, i) * h01
                    + key(k + 1, 0, i) * h11 * span.dt;
            }
        }
        Interpolation::Step | Interpolation::Linear if span.s == 0.0 => {
            out.copy_from_slice(&v[span.k * w..span.k * w + w]);
        }
        Interpolation::Step => out.copy_from_slice(&v[span.k * w..span.k * w + w]),
        Interpolation::Linear => {
            let (a, b) = (
                &v[span.k * w..span.k * w + w],
                &v[(span.k + 1) * w..(span.k + 2) * w],
            );
            for i in 0..w {
                out[i] = a[i] + (b[i] - a[i]) * span.s;
            }
        }
    }
}

/// Samples `clip` at `time` (seconds, clip-local; clamped to the keys) into `out_pose` and
/// `out_morph`.
///
/// Joints the clip does not animate get the skeleton's rest transform; morph slots it does
/// not animate get their default weights. Does not allocate.
///
/// # Errors
/// [`AnimError::LengthMismatch`] when a buffer or the cursor does not fit the skeleton/clip,
/// [`AnimError::IndexOutOfRange`] when the clip was built for a larger skeleton.
pub fn sample_clip(
    clip: &Clip,
    skeleton: &Skeleton,
    time: f32,
    cursor: &mut SamplingCursor,
    out_pose: &mut [Transform],
    out_morph: &mut [f32],
) -> Result<(), AnimError> {
    sample_clip_masked(clip, skeleton, time, cursor, None, out_pose, out_morph)
}

/// [`sample_clip`] that samples only the joints whose `mask` weight is non-zero (the others
/// keep the rest pose): a masked layer pays only for the joints it moves.
///
/// # Errors
/// As [`sample_clip`], and [`AnimError::LengthMismatch`] for a mask of another length.
pub fn sample_clip_masked(
    clip: &Clip,
    skeleton: &Skeleton,
    time: f32,
    cursor: &mut SamplingCursor,
    mask: Option<&[f32]>,
    out_pose: &mut [Transform],
    out_morph: &mut [f32],
) -> Result<(), AnimError> {
    validate(clip, skeleton, cursor, out_pose, out_morph)?;
    if let Some(m) = mask
        && m.len() != skeleton.joint_count()
    {
        return Err(AnimError::LengthMismatch {
            what: "sampling mask",
            expected: skeleton.joint_count(),
            got: m.len(),
        });
    }
    let skip = |j: u16| mask.is_some_and(|m| m[j as usize] == 0.0);
    // Stage 1: rest pose and default weights for everything the clip leaves alone.
    out_pose.copy_from_slice(skeleton.rest_pose());
    for slot in skeleton.morph_slots() {
        out_morph[slot.offset..slot.offset + slot.defaults.len()].copy_from_slice(&slot.defaults);
    }
    let time = if time.is_finite() { time } else { 0.0 };
    let joint_tracks = clip.track_count() - clip.morph_weights().len();
    let (joint_keys, cur_m) = cursor.keys.split_at_mut(joint_tracks);
    // Stage 2: joint tracks; keys are found once per clip when all tracks share key times.
    match (shared_span(clip, time, joint_keys), &clip.dense) {
        (Some(span), Some(dense)) => {
            dense.sample_joints(span.k, span.s, mask, out_pose);
        }
        (span, _) => joint_values(clip, time, span, joint_keys, |v| match v {
            JointValue::Translation(j, v) if !skip(j) => out_pose[j as usize].translation = v,
            JointValue::Rotation(j, q) if !skip(j) => out_pose[j as usize].rotation = q,
            JointValue::Scale(j, v) if !skip(j) => out_pose[j as usize].scale = v,
            _ => {}
        }),
    }
    // Stage 3: morph weights.
    for (track, c) in clip.morph_weights().iter().zip(cur_m) {
        let slot = &skeleton.morph_slots()[track.target() as usize];
        let n = slot.defaults.len().min(track.width());
        sample_weights(track, time, c, &mut out_morph[slot.offset..slot.offset + n]);
    }
    Ok(())
}

/// One sampled joint-track value.
pub(crate) enum JointValue {
    Translation(u16, Vec3),
    Rotation(u16, Quat),
    Scale(u16, Vec3),
}

/// Where `time` falls for a clip whose joint tracks share key times (`None` for other
/// clips), stepping the clip's one cursor slot (the first of `joint_keys`).
pub(crate) fn shared_span(clip: &Clip, time: f32, joint_keys: &mut [u32]) -> Option<Span> {
    if !clip.shared_times {
        return None;
    }
    let (times, uniform) = clip
        .translations()
        .first()
        .or(clip.scales().first())
        .map(|t| (t.times(), t.uniform))
        .or_else(|| clip.rotations().first().map(|t| (t.times(), t.uniform)))?;
    let slot = joint_keys.first_mut()?;
    Some(locate(times, uniform, time, slot))
}

/// Every joint track's value at `time`, in track order (translations, rotations, scales):
/// with the shared `span` when the clip has one, else each track with its own cursor.
pub(crate) fn joint_values(
    clip: &Clip,
    time: f32,
    span: Option<Span>,
    joint_keys: &mut [u32],
    mut f: impl FnMut(JointValue),
) {
    let (cur_t, rest) = joint_keys.split_at_mut(clip.translations().len());
    let (cur_r, cur_s) = rest.split_at_mut(clip.rotations().len());
    if let Some(span) = span {
        for t in clip.translations() {
            f(JointValue::Translation(t.target(), vec3_at(t, span)));
        }
        for t in clip.rotations() {
            f(JointValue::Rotation(t.target(), quat_at(t, span)));
        }
        for t in clip.scales() {
            f(JointValue::Scale(t.target(), vec3_at(t, span)));
        }
        return;
    }
    for (t, c) in clip.translations().iter().zip(cur_t) {
        f(JointValue::Translation(t.target(), sample_vec3(t, time, c)));
    }
    for (t, c) in clip.rotations().iter().zip(cur_r) {
        f(JointValue::Rotation(t.target(), sample_quat(t, time, c)));
    }
    for (t, c) in clip.scales().iter().zip(cur_s) {
        f(JointValue::Scale(t.target(), sample_vec3(t, time, c)));
    }
}

fn validate(
    clip: &Clip,
    skeleton: &Skeleton,
    cursor: &SamplingCursor,
    out_pose: &[Transform],
    out_morph: &[f32],
) -> Result<(), AnimError> {
    let checks = [
        ("output pose", skeleton.joint_count(), out_pose.len()),
        (
            "output morph weights",
            skeleton.morph_weight_count(),
            out_morph.len(),
        ),
    ];
    for (what, expected, got) in checks {
        if expected != got {
            return Err(AnimError::LengthMismatch {
                what,
                expected,
                got,
            });
        }
    }
    validate_tracks(clip, skeleton, cursor)
}

/// Checks that the cursor fits the clip and the clip's tracks fit the skeleton.
pub(crate) fn validate_tracks(
    clip: &Clip,
    skeleton: &Skeleton,
    cursor: &SamplingCursor,
) -> Result<(), AnimError> {
    if cursor.keys.len() != clip.track_count() {
        return Err(AnimError::LengthMismatch {
            what: "sampling cursor",
            expected: clip.track_count(),
            got: cursor.keys.len(),
        });
    }
    let (joints, slots) = clip.target_bounds();
    if joints > skeleton.joint_count() {
        return Err(AnimError::IndexOutOfRange {
            what: "track joint",
            index: joints - 1,
            len: skeleton.joint_count(),
        });
    }
    if slots > skeleton.morph_slots().len() {
        return Err(AnimError::IndexOutOfRange {
            what: "morph track slot",
            index: slots - 1,
            len: skeleton.morph_slots().len(),
        });
    }
    Ok(())
}

/// The joint-track part of a cursor.
pub(crate) fn joint_keys<'a>(clip: &Clip, cursor: &'a mut SamplingCursor) -> &'a mut [u32] {
    let n = clip.track_count() - clip.morph_weights().len();
    &mut cursor.keys[..n]
}

/// How playback time maps onto a clip's `[0, duration]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub enum LoopMode {
    /// Play once and hold the end (or the start, when playing backwards).
    Once,
    /// Wrap around.
    #[default]
    Loop,
    /// Play forwards, then backwards, and so on.
    PingPong,
}

impl LoopMode {
    /// Maps an unbounded playback time to clip time.
    pub fn clip_time(self, time: f32, duration: f32) -> f32 {
        if duration <= 0.0 || !time.is_finite() {
            return 0.0;
        }
        match self {
            LoopMode::Once => time.clamp(0.0, duration),
            LoopMode::Loop => {
                let t = time.rem_euclid(duration);
                if t >= duration { 0.0 } else { t }
            }
            LoopMode::PingPong => {
                let t = time.rem_euclid(2.0 * duration);
                if t > duration { 2.0 * duration - t } else { t }
            }
        }
    }

    /// How many times playback crossed a clip boundary going from `from` to `to`
    /// (loop wraps, ping-pong turns).
    pub fn crossings(self, from: f32, to: f32, duration: f32) -> u32 {
        if duration <= 0.0 || !from.is_finite() || !to.is_finite() {
            return 0;
        }
        match self {
            LoopMode::Once => 0,
            LoopMode::Loop | LoopMode::PingPong => {
                let a = (from / duration).floor();
                let b = (to / duration).floor();
                (b - a).abs().min(u32::MAX as f32) as u32
            }
        }
    }
}

/// A playback position in a clip with speed and loop mode: the time bookkeeping a controller
/// layer needs, with no clip data.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Playhead {
    /// Unbounded playback time in seconds (before looping).
    pub time: f32,
    /// Time scale: 1 is authored speed, negative plays backwards.
    pub speed: f32,
    /// How the time maps onto the clip.
    pub mode: LoopMode,
    /// Clip length in seconds.
    pub duration: f32,
}

/// What one [`Playhead::advance`] did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlayheadStep {
    /// Clip time after the step.
    pub clip_time: f32,
    /// Loop wraps (or ping-pong turns) during the step.
    pub crossings: u32,
    /// A `Once` clip reached its end (or its start, backwards) during this step.
    pub ended: bool,
}

impl Playhead {
    /// A playhead at the start of a clip of `duration` seconds.
    pub fn new(duration: f32, mode: LoopMode) -> Self {
        Self {
            time: 0.0,
            speed: 1.0,
            mode,
            duration,
        }
    }

    /// Jumps to a playback time.
    pub fn seek(&mut self, time: f32) {
        self.time = if time.is_finite() { time } else { 0.0 };
    }

    /// The current clip time.
    pub fn clip_time(&self) -> f32 {
        self.mode.clip_time(self.time, self.duration)
    }

    /// Advances by `dt` seconds of wall time (scaled by `speed`).
    pub fn advance(&mut self, dt: f32) -> PlayheadStep {
        let from = self.time;
        let mut to = from + dt * self.speed;
        let mut ended = false;
        if self.mode == LoopMode::Once {
            if self.speed >= 0.0 && from < self.duration && to >= self.duration {
                ended = true;
            }
            if self.speed < 0.0 && from > 0.0 && to <= 0.0 {
                ended = true;
            }
            to = to.clamp(0.0, self.duration.max(0.0));
        }
        self.time = to;
        PlayheadStep {
            clip_time: self.clip_time(),
            crossings: self.mode.crossings(from, to, self.duration),
            ended,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::NO_PARENT;

    fn skeleton(n: usize) -> Skeleton {
        Skeleton::new(
            (0..n).map(|i| format!("j{i}")).collect(),
            (0..n).map(|i| if i == 0 { NO_PARENT } else { 0 }).collect(),
            vec![Transform::IDENTITY; n],
        )
        .unwrap()
    }

    fn linear_clip() -> Clip {
        let t = Track::new(
            0,
            Interpolation::Linear,
            vec![0.0, 1.0, 2.0],
            vec![Vec3::ZERO, Vec3::X, Vec3::new(1.0, 2.0, 0.0)],
            1,
            "t",
        )
        .unwrap();
        let r = Track::new(
            1,
            Interpolation::Linear,
            vec![0.0, 2.0],
            vec![
                Quat::IDENTITY,
                Quat::from_rotation_z(std::f32::consts::FRAC_PI_2),
            ],
            1,
            "r",
        )
        .unwrap();
        let s = Track::new(
            1,
            Interpolation::Step,
            vec![0.0, 1.0],
            vec![Vec3::ONE, Vec3::splat(2.0)],
            1,
            "s",
        )
        .unwrap();
        Clip::new("c".into(), vec![t], vec![r], vec![s], vec![], 2, 0).unwrap()
    }

    fn sample_at(clip: &Clip, sk: &Skeleton, t: f32, cur: &mut SamplingCursor) -> Vec<Transform> {
        let mut pose = vec![Transform::IDENTITY; sk.joint_count()];
        sample_clip(clip, sk, t, cur, &mut pose, &mut []).unwrap();
        pose
    }

    #[test]
    fn linear_translation_and_slerp_rotation_between_keys() {
        let (clip, sk) = (linear_clip(), skeleton(2));
        let mut cur = SamplingCursor::new(&clip);
        let p = sample_at(&clip, &sk, 1.5, &mut cur);
        assert!((p[0].translation - Vec3::new(1.0, 1.0, 0.0)).length() < 1e-6);
        let expect = Quat::from_rotation_z(std::f32::consts::FRAC_PI_2 * 0.75);
        assert!(
            p[1].rotation.angle_between(expect) < 1e-5,
            "sparse keys use exact slerp"
        );
        assert_eq!(p[1].scale, Vec3::splat(2.0), "step holds the previous key");
    }

    #[test]
    fn clamps_before_first_and_after_last_key() {
        let (clip, sk) = (linear_clip(), skeleton(2));
        let mut cur = SamplingCursor::new(&clip);
        assert_eq!(
            sample_at(&clip, &sk, -1.0, &mut cur)[0].translation,
            Vec3::ZERO
        );
        assert_eq!(
            sample_at(&clip, &sk, 9.0, &mut cur)[0].translation,
            Vec3::new(1.0, 2.0, 0.0)
        );
    }

    #[test]
    fn cursor_gives_same_result_forward_backward_and_jumping() {
        let times: Vec<f32> = vec![0.0, 0.1, 0.15, 0.4, 0.41, 0.9, 1.3, 2.0];
        let values: Vec<Vec3> = (0..times.len())
            .map(|i| Vec3::splat((i * i) as f32))
            .collect();
        let t = Track::new(0, Interpolation::Linear, times, values, 1, "t").unwrap();
        let clip = Clip::new("c".into(), vec![t], vec![], vec![], vec![], 1, 0).unwrap();
        let sk = skeleton(1);
        let mut warm = SamplingCursor::new(&clip);
        let probe: Vec<f32> = (0..200).map(|i| ((i * 37) % 211) as f32 / 100.0).collect();
        for &t in &probe {
            let mut fresh = SamplingCursor::new(&clip);
            let a = sample_at(&clip, &sk, t, &mut warm);
            let b = sample_at(&clip, &sk, t, &mut fresh);
            assert_eq!(a, b, "time {t}");
        }
    }

    #[test]
    fn cubic_spline_hits_keys_and_uses_tangents() {
        // Values 0 -> 1 over 1 s with zero tangents: Hermite gives smoothstep.
        let v = vec![
            Vec3::ZERO,
            Vec3::ZERO,
            Vec3::ZERO,
            Vec3::ZERO,
            Vec3::X,
            Vec3::ZERO,
        ];
        let t = Track::new(0, Interpolation::CubicSpline, vec![0.0, 1.0], v, 1, "t").unwrap();
        let clip = Clip::new("c".into(), vec![t], vec![], vec![], vec![], 1, 0).unwrap();
        let sk = skeleton(1);
        let mut cur = SamplingCursor::new(&clip);
        let x = sample_at(&clip, &sk, 0.25, &mut cur)[0].translation.x;
        assert!((x - (3.0 * 0.0625 - 2.0 * 0.015625)).abs() < 1e-6);
        assert_eq!(sample_at(&clip, &sk, 1.0, &mut cur)[0].translation, Vec3::X);
    }

    #[test]
    fn wrong_buffer_lengths_are_errors() {
        let (clip, sk) = (linear_clip(), skeleton(2));
        let mut cur = SamplingCursor::new(&clip);
        let mut short = vec![Transform::IDENTITY; 1];
        let r = sample_clip(&clip, &sk, 0.0, &mut cur, &mut short, &mut []);
        assert!(matches!(r, Err(AnimError::LengthMismatch { .. })));
        let mut pose = [Transform::IDENTITY; 2];
        let r = sample_clip(&clip, &skeleton(1), 0.0, &mut cur, &mut pose[..1], &mut []);
        assert!(matches!(r, Err(AnimError::IndexOutOfRange { .. })));
    }

    #[test]
    fn loop_modes_map_time() {
        assert_eq!(LoopMode::Once.clip_time(3.0, 2.0), 2.0);
        assert_eq!(LoopMode::Once.clip_time(-1.0, 2.0), 0.0);
        assert!((LoopMode::Loop.clip_time(2.5, 2.0) - 0.5).abs() < 1e-6);
        assert!((LoopMode::Loop.clip_time(-0.5, 2.0) - 1.5).abs() < 1e-6);
        assert!((LoopMode::PingPong.clip_time(2.5, 2.0) - 1.5).abs() < 1e-6);
        assert!((LoopMode::PingPong.clip_time(4.5, 2.0) - 0.5).abs() < 1e-6);
    }

    #[test]
    fn playhead_negative_speed_and_end_detection() {
        let mut p = Playhead::new(1.0, LoopMode::Once);
        let step = p.advance(0.6);
        assert!(!step.ended);
        let step = p.advance(0.6);
        assert!(step.ended && step.clip_time == 1.0);
        assert!(!p.advance(0.6).ended, "ends once");
        p.speed = -2.0;
        let step = p.advance(0.6);
        assert!(step.ended && step.clip_time == 0.0);

        let mut l = Playhead::new(1.0, LoopMode::Loop);
        l.speed = -1.0;
        let step = l.advance(0.25);
        assert_eq!(step.crossings, 1);
        assert!((step.clip_time - 0.75).abs() < 1e-6);
    }
}
