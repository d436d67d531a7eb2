//! Sampling several clips and blending them in one pass over the joints: the first stage of
//! the fast path, for the common case of a character playing a few weighted clips.
//!
//! [`sample_blend_soa`] computes what [`crate::sample_clip_soa`] for each clip followed by
//! [`crate::blend_soa`] computes, with the same operations in the same order, but a chunk
//! of [`LANES`] joints at a time through every clip, so the sampled values stay in registers
//! instead of going through a pose per clip. Where no clip animates a chunk's translations,
//! rotations or scales at all (a mocap clip's translations below the root, scales almost
//! everywhere), that part of the chunk is the rest pose, exactly: the weighted sum of the rest
//! pose with itself would only add rounding.

// Lane loops index several parallel arrays by lane on purpose: that is what vectorises.
#![allow(clippy::needless_range_loop)]

use crate::blending::{BLEND_THRESHOLD, usable_weight};
use crate::dense_keys::{DenseKeys, LANES, normalize_lanes};
use crate::error::check;
use crate::isa::isa_dispatch;
use crate::pose_soa::{PLANES, QX, SX, TX, accumulate_planes, arr, finish_planes};
use crate::sampling::{joint_keys, shared_span, validate_tracks};
use crate::skeleton::MAX_JOINTS;
use crate::{AnimError, Clip, PoseSoa, SamplingCursor, Skeleton, sample_clip_soa};

/// Layers the single-pass path takes; more go through the pose-per-clip path (same
/// results).
const MAX_FUSED_LAYERS: usize = 8;

/// Chunks of [`LANES`] joints in the largest skeleton.
const MAX_CHUNKS: usize = MAX_JOINTS / LANES;

/// One clip of [`sample_blend_soa`]: sampled at `time` (seconds into the clip, clamped to
/// it), blended with `weight`.
#[derive(Debug, Clone, Copy)]
pub struct ClipLayer<'a> {
    /// The clip.
    pub clip: &'a Clip,
    /// Where in the clip, in seconds.
    pub time: f32,
    /// Its blend weight (not positive or not finite: the clip is left out).
    pub weight: f32,
}

/// Buffers [`sample_blend_soa`] needs when a clip cannot go through the single pass (clips
/// without a shared linear key grid, or more than eight layers). Allocate once per
/// character or worker.
#[derive(Debug, Clone, Default)]
pub struct SampleBlendScratch {
    pose: PoseSoa,
    weights: Vec<f32>,
}

impl SampleBlendScratch {
    /// Scratch for skeletons of `joints` joints (it grows on first use if needed).
    pub fn new(joints: usize) -> Self {
        let pose = PoseSoa::new(joints);
        let weights = vec![0.0; pose.width()];
        Self { pose, weights }
    }
}

/// Samples every layer's clip and blends them by weight into `out`, as
/// [`crate::sample_clip_soa`] on each followed by [`crate::blend_soa`] (the rest pose fills in
/// where the weights sum below [`BLEND_THRESHOLD`]), except that the translations, rotations or
/// scales of a chunk of [`LANES`] joints that no clip animates are `rest`'s exactly.
/// `cursors[i]` is layer `i`'s key cursor. Does not allocate once `scratch` fits the skeleton.
///
/// # Errors
/// [`AnimError::LengthMismatch`] when `rest`, `out`, the cursors or a cursor do not fit,
/// [`AnimError::IndexOutOfRange`] when a clip was built for a larger skeleton. `out` is
/// unchanged then.
pub fn sample_blend_soa(
    skeleton: &Skeleton,
    layers: &[ClipLayer],
    cursors: &mut [SamplingCursor],
    rest: &PoseSoa,
    scratch: &mut SampleBlendScratch,
    out: &mut PoseSoa,
) -> Result<(), AnimError> {
    validate(skeleton, layers, cursors, rest, out)?;
    let w = out.width();
    match fuse(layers, cursors, w) {
        // One pass over the chunks, every clip's keys in registers.
        Some((fused, count)) => {
            sample_blend_planes(&fused[..count], rest.data(), w, out.data_mut());
            Ok(())
        }
        // Pose per clip: sample each into the scratch and accumulate.
        None => sample_each(skeleton, layers, cursors, rest, scratch, out),
    }
}

/// The skeleton's joint count in `rest` and `out`, one cursor per layer, and each cursor fit
/// for its clip.
fn validate(
    skeleton: &Skeleton,
    layers: &[ClipLayer],
    cursors: &[SamplingCursor],
    rest: &PoseSoa,
    out: &PoseSoa,
) -> Result<(), AnimError> {
    let n = skeleton.joint_count();
    check("rest pose planes", n, rest.joint_count())?;
    check("output pose planes", n, out.joint_count())?;
    check("sampling cursors", layers.len(), cursors.len())?;
    for (layer, cursor) in layers.iter().zip(cursors) {
        validate_tracks(layer.clip, skeleton, cursor)?;
    }
    Ok(())
}

/// The layers the single pass takes (those of positive weight) with their key interval and
/// fraction, and how many there are; `None` when one of them has no dense keys of width
/// `w`, keys off the shared grid at its time, or there are more than [`MAX_FUSED_LAYERS`].
/// Every layer's cursor moves to its time either way.
fn fuse<'a>(
    layers: &[ClipLayer<'a>],
    cursors: &mut [SamplingCursor],
    w: usize,
) -> Option<([Fused<'a>; MAX_FUSED_LAYERS], usize)> {
    let mut fused = [Fused::EMPTY; MAX_FUSED_LAYERS];
    let mut count = 0;
    let mut single_pass = true;
    for (layer, cursor) in layers.iter().zip(cursors.iter_mut()) {
        let weight = usable_weight(layer.weight);
        if weight == 0.0 {
            continue;
        }
        let time = if layer.time.is_finite() {
            layer.time
        } else {
            0.0
        };
        let keys = joint_keys(layer.clip, cursor);
        let dense = layer.clip.dense.as_ref().filter(|d| d.width() == w);
        match (dense, count < MAX_FUSED_LAYERS) {
            (Some(keys_dense), true) => match shared_span(layer.clip, time, keys) {
                Some(span) => {
                    fused[count] = Fused {
                        keys: Some(keys_dense),
                        k: span.k,
                        s: span.s,
                        weight,
                    };
                    count += 1;
                }
                None => single_pass = false,
            },
            _ => single_pass = false,
        }
    }
    single_pass.then_some((fused, count))
}

/// The path for clips the single pass does not take: each clip sampled into the scratch
/// pose and accumulated, the weights finished as [`crate::blend_soa`] does, then the rest
/// pose exactly in the chunks no clip animates.
fn sample_each(
    skeleton: &Skeleton,
    layers: &[ClipLayer],
    cursors: &mut [SamplingCursor],
    rest: &PoseSoa,
    scratch: &mut SampleBlendScratch,
    out: &mut PoseSoa,
) -> Result<(), AnimError> {
    let n = skeleton.joint_count();
    if scratch.pose.joint_count() != n {
        *scratch = SampleBlendScratch::new(n);
    }
    let w = out.width();
    let mut animated = [[false; MAX_CHUNKS]; 3];
    let data = out.data_mut();
    data.fill(0.0);
    scratch.weights.fill(0.0);
    for (layer, cursor) in layers.iter().zip(cursors.iter_mut()) {
        if usable_weight(layer.weight) == 0.0 {
            continue;
        }
        mark_animated(layer.clip, w, &mut animated);
        sample_clip_soa(
            layer.clip,
            skeleton,
            layer.time,
            cursor,
            rest,
            &mut scratch.pose,
        )?;
        accumulate_planes(
            data,
            &mut scratch.weights,
            scratch.pose.data(),
            w,
            layer.weight,
        );
    }
    finish_planes(data, &mut scratch.weights, rest.data(), w);
    rest_where_unanimated(&animated, rest.data(), w, data);
    Ok(())
}

/// `rest`'s planes in the translations, rotations or scales of every chunk `animated` does
/// not mark.
fn rest_where_unanimated(
    animated: &[[bool; MAX_CHUNKS]; 3],
    rest: &[f32],
    w: usize,
    data: &mut [f32],
) {
    for (g, (first, planes)) in [(TX, 3), (QX, 4), (SX, 3)].into_iter().enumerate() {
        for c in (0..w / LANES).filter(|&c| !animated[g][c]) {
            for p in first..first + planes {
                let i = p * w + c * LANES;
                data[i..i + LANES].copy_from_slice(&rest[i..i + LANES]);
            }
        }
    }
}

/// Marks the chunks whose translations, rotations or scales `clip` animates.
fn mark_animated(clip: &Clip, w: usize, animated: &mut [[bool; MAX_CHUNKS]; 3]) {
    if let Some(d) = clip.dense.as_ref().filter(|d| d.width() == w) {
        for (g, a) in animated.iter_mut().enumerate() {
            for (c, ac) in a.iter_mut().enumerate().take(w / LANES) {
                *ac |= d.stores(g, c);
            }
        }
        return;
    }
    for t in clip.translations() {
        animated[0][t.target() as usize / LANES] = true;
    }
    for t in clip.rotations() {
        animated[1][t.target() as usize / LANES] = true;
    }
    for t in clip.scales() {
        animated[2][t.target() as usize / LANES] = true;
    }
}

/// One layer of the single pass: its dense keys, the key interval and fraction at its time,
/// and its weight (positive).
#[derive(Debug, Clone, Copy)]
struct Fused<'a> {
    keys: Option<&'a DenseKeys>,
    k: usize,
    s: f32,
    weight: f32,
}

impl Fused<'_> {
    const EMPTY: Self = Self {
        keys: None,
        k: 0,
        s: 0.0,
        weight: 0.0,
    };
}

isa_dispatch! {
    fn sample_blend_planes(layers: &[Fused], rest: &[f32], w: usize, out: &mut [f32]) {
        for c in 0..w / LANES {
            let base = c * LANES;
            let r: [[f32; LANES]; PLANES] = std::array::from_fn(|p| arr(rest, p * w + base));
            let rest_group = |first: usize| -> [[f32; LANES]; 4] {
                std::array::from_fn(|p| if first + p < PLANES { r[first + p] } else { [0.0; LANES] })
            };
            let rg = [rest_group(TX), rest_group(QX), rest_group(SX)];
            let live: [bool; 3] = std::array::from_fn(|g| {
                layers.iter().any(|l| l.keys.is_some_and(|d| d.stores(g, c)))
            });
            // Weighted sums, as `accumulate_chunk`: translation, rotation, scale.
            let mut o = [[[0.0f32; LANES]; 4]; 3];
            let mut a = [0.0f32; LANES];
            for layer in layers {
                let Some(keys) = layer.keys else { continue };
                let wt = layer.weight;
                let sample = |g: usize| keys.sample_chunk(g, c, layer.k, layer.s, &rg[g]);
                if live[1] {
                    let q = sample(1);
                    add_rotation(&mut o[1], &q, &a, &[wt; LANES], &[true; LANES]);
                }
                for g in [0, 2] {
                    if live[g] {
                        let v = sample(g);
                        add_vector(&mut o[g], &v, &[wt; LANES], &[true; LANES]);
                    }
                }
                for l in 0..LANES {
                    a[l] += wt;
                }
            }
            // Rest fills in where the weight is short (as `finish_lanes`).
            let mut short = [false; LANES];
            let mut wl = [0.0f32; LANES];
            for l in 0..LANES {
                short[l] = a[l] < BLEND_THRESHOLD;
                wl[l] = BLEND_THRESHOLD - a[l];
            }
            if short.iter().any(|&s| s) {
                if live[1] {
                    add_rotation(&mut o[1], &rg[1], &a, &wl, &short);
                }
                for g in [0, 2] {
                    if live[g] {
                        add_vector(&mut o[g], &rg[g], &wl, &short);
                    }
                }
                for l in 0..LANES {
                    let sum = a[l] + wl[l];
                    a[l] = if short[l] { sum } else { a[l] };
                }
            }
            let mut inv = [0.0f32; LANES];
            for l in 0..LANES {
                inv[l] = 1.0 / a[l];
            }
            for (g, first, planes) in [(0, TX, 3), (1, QX, 4), (2, SX, 3)] {
                let v = if !live[g] {
                    rg[g]
                } else if g == 1 {
                    let mut q = o[1];
                    normalize_lanes(&mut q);
                    q
                } else {
                    let mut v = o[g];
                    for p in 0..3 {
                        for l in 0..LANES {
                            v[p][l] *= inv[l];
                        }
                    }
                    v
                };
                for p in 0..planes {
                    let i = (first + p) * w + base;
                    out[i..i + LANES].copy_from_slice(&v[p]);
                }
            }
        }
    }
}

/// `o += (q · sign) · wl` where `apply`, `sign` flipping `q` into the hemisphere of the sum so
/// far once there is one (`a > 0`), as `accumulate_chunk`.
#[inline(always)]
fn add_rotation(
    o: &mut [[f32; LANES]; 4],
    q: &[[f32; LANES]; 4],
    a: &[f32; LANES],
    wl: &[f32; LANES],
    apply: &[bool; LANES],
) {
    let mut sign = [1.0f32; LANES];
    for l in 0..LANES {
        let d = o[0][l] * q[0][l] + o[1][l] * q[1][l] + o[2][l] * q[2][l] + o[3][l] * q[3][l];
        sign[l] = if (a[l] > 0.0) & (d < 0.0) { -1.0 } else { 1.0 };
    }
    for p in 0..4 {
        for l in 0..LANES {
            let sum = o[p][l] + (q[p][l] * sign[l]) * wl[l];
            o[p][l] = if apply[l] { sum } else { o[p][l] };
        }
    }
}

/// `o += v · wl` in the first three planes where `apply`.
#[inline(always)]
fn add_vector(
    o: &mut [[f32; LANES]; 4],
    v: &[[f32; LANES]; 4],
    wl: &[f32; LANES],
    apply: &[bool; LANES],
) {
    for p in 0..3 {
        for l in 0..LANES {
            let sum = o[p][l] + v[p][l] * wl[l];
            o[p][l] = if apply[l] { sum } else { o[p][l] };
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::pose_soa::tests::{Lcg, bits, clip, clip_with, skeleton};
    use crate::{Transform, blend_soa};

    /// The two-step result with the groups of chunks no weighted clip animates set to rest.
    fn expected(
        sk: &Skeleton,
        clips: &[&Clip],
        t: f32,
        w: &[f32],
        cursors: &mut [SamplingCursor],
        rest: &PoseSoa,
    ) -> Vec<Transform> {
        let n = sk.joint_count();
        let mut poses: Vec<PoseSoa> = clips.iter().map(|_| PoseSoa::new(n)).collect();
        for i in 0..clips.len() {
            sample_clip_soa(clips[i], sk, t, &mut cursors[i], rest, &mut poses[i]).unwrap();
        }
        let layers: Vec<_> = poses.iter().zip(w).map(|(p, &w)| (p, w)).collect();
        let mut scratch = vec![0.0; rest.width()];
        let mut out = PoseSoa::new(n);
        blend_soa(&layers, rest, &mut scratch, &mut out).unwrap();
        let mut joints = vec![Transform::IDENTITY; n];
        out.write_to(&mut joints).unwrap();
        let chunk_of = |j: u16| j as usize / LANES;
        for (j, o) in joints.iter_mut().enumerate() {
            let moved = |targets: Vec<u16>| targets.into_iter().any(|t| chunk_of(t) == j / LANES);
            let r = sk.rest_pose()[j];
            let weighted = clips.iter().zip(w).filter(|(_, w)| **w > 0.0);
            let (mut tr, mut ro, mut sc) = (false, false, false);
            for (c, _) in weighted {
                tr |= moved(c.translations().iter().map(|t| t.target()).collect());
                ro |= moved(c.rotations().iter().map(|t| t.target()).collect());
                sc |= moved(c.scales().iter().map(|t| t.target()).collect());
            }
            if !tr {
                o.translation = r.translation;
            }
            if !ro {
                o.rotation = r.rotation;
            }
            if !sc {
                o.scale = r.scale;
            }
        }
        joints
    }

    #[test]
    fn equals_sampling_then_blending_bit_for_bit_with_rest_where_nothing_moves() {
        check_against_two_steps();
    }

    /// [`sample_blend_soa`] against sampling then blending (see the test above).
    pub(crate) fn check_against_two_steps() {
        let mut rng = Lcg(5);
        let n = 29;
        let sk = skeleton(n, &mut rng);
        let rest = PoseSoa::from_pose(sk.rest_pose());
        let clips = [
            clip(n, 90, true, &mut rng),
            clip(n, 60, true, &mut rng),
            clip_with(n, 50, false, true, &mut rng),
            clip(n, 70, false, &mut rng),
        ];
        assert!(clips[..3].iter().all(|c| c.dense.is_some()) && clips[3].dense.is_none());
        // The single pass (dense clips) and the pose-per-clip path (a clip without a shared
        // key grid among them).
        for set in [[0usize, 1, 2], [0, 3, 1]] {
            let chosen: Vec<&Clip> = set.iter().map(|&i| &clips[i]).collect();
            let mut ref_cursors: Vec<_> = chosen.iter().map(|c| SamplingCursor::new(c)).collect();
            let mut cursors = ref_cursors.clone();
            let mut scratch = SampleBlendScratch::default();
            let mut out = PoseSoa::new(n);
            let mut got = vec![Transform::IDENTITY; n];
            let mut rested = 0;
            for step in 0..300 {
                let t = match step {
                    0..150 => step as f32 / 97.0,
                    _ => ((step * 37) % 101) as f32 / 31.0,
                };
                // Short totals on some steps (rest fills in), a clip left out on others.
                let w = match step % 5 {
                    0 => [0.03, 0.0, 0.04],
                    1 => [0.5, 0.3, 0.2],
                    2 => [0.0, 0.0, 0.7],
                    3 => [f32::NAN, 0.6, -1.0],
                    _ => [0.2, 0.2, 0.2],
                };
                let want = expected(&sk, &chosen, t, &w, &mut ref_cursors, &rest);
                let layers: Vec<_> = chosen
                    .iter()
                    .zip(w)
                    .map(|(c, weight)| ClipLayer {
                        clip: c,
                        time: t,
                        weight,
                    })
                    .collect();
                sample_blend_soa(&sk, &layers, &mut cursors, &rest, &mut scratch, &mut out)
                    .unwrap();
                out.write_to(&mut got).unwrap();
                assert_eq!(
                    bits(&got),
                    bits(&want),
                    "clips {set:?} at {t}, weights {w:?}"
                );
                rested += got
                    .iter()
                    .zip(sk.rest_pose())
                    .filter(|(g, r)| g.translation == r.translation)
                    .count();
            }
            assert!(
                rested > 0,
                "some chunks are not animated and hold the rest pose"
            );
        }
    }

    #[test]
    fn bad_sizes_are_errors_and_leave_the_output() {
        let mut rng = Lcg(9);
        let sk = skeleton(12, &mut rng);
        let rest = PoseSoa::from_pose(sk.rest_pose());
        let c = clip(12, 10, true, &mut rng);
        let layers = [ClipLayer {
            clip: &c,
            time: 0.1,
            weight: 1.0,
        }];
        let mut scratch = SampleBlendScratch::new(12);
        let mut out = PoseSoa::new(12);
        let before = out.clone();
        let mut none: Vec<SamplingCursor> = vec![];
        let err = sample_blend_soa(&sk, &layers, &mut none, &rest, &mut scratch, &mut out);
        assert!(matches!(
            err,
            Err(AnimError::LengthMismatch {
                what: "sampling cursors",
                ..
            })
        ));
        let other = Clip::new("e".into(), vec![], vec![], vec![], vec![], 12, 0).unwrap();
        let mut wrong = [SamplingCursor::new(&other)];
        assert!(sample_blend_soa(&sk, &layers, &mut wrong, &rest, &mut scratch, &mut out).is_err());
        let mut small = PoseSoa::new(11);
        let mut cur = vec![SamplingCursor::new(&c)];
        assert!(sample_blend_soa(&sk, &layers, &mut cur, &rest, &mut scratch, &mut small).is_err());
        assert_eq!(out, before);
    }
}
