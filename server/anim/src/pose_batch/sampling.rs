//! One clip sampled for [`BATCH`] characters, with no blending: lane `l` is exactly what
//! [`crate::sample_clip`] (and [`crate::sample_clip_soa`]) writes for that character alone,
//! the rest pose where the clip does not animate a joint. This is what a controller's base
//! layer playing a single clip takes as its pose, so the simulation's Evaluate stage runs its
//! plain characters through it.
//!
//! The keys come from the clip's dense copy with the same gathers as
//! [`super::sample_blend_batch`] (the joint-major rotation keys are built on first use); a
//! clip without a shared linear key grid is sampled one character at a time.

// Lane loops index several parallel arrays by lane on purpose: that is what vectorises.
#![allow(clippy::needless_range_loop)]

use super::{BATCH, BatchScratch, KeyRows, Lanes, Portable, PoseBatch, Simd};
use super::{sample_rotation, sample_vector};
use crate::dense_keys::DenseKeys;
use crate::error::check;
use crate::pose_soa::{PLANES, QX, SX, TX};
use crate::sampling::{joint_keys, shared_span, validate_tracks};
use crate::{AnimError, Clip, PoseSoa, SamplingCursor, Skeleton, Transform, sample_clip_soa};

impl PoseBatch {
    /// Lane `lane`'s transforms into `out` (one per joint), as [`PoseBatch::get`] gives them.
    ///
    /// # Errors
    /// [`AnimError::LengthMismatch`] when `out` does not have [`PoseBatch::joint_count`]
    /// entries.
    ///
    /// # Panics
    /// When `lane` is not below [`BATCH`].
    pub fn write_lane(&self, lane: usize, out: &mut [Transform]) -> Result<(), AnimError> {
        check("pose output", self.joints, out.len())?;
        assert!(lane < BATCH, "lane {lane} of {BATCH}");
        for (j, o) in out.iter_mut().enumerate() {
            *o = self.get(lane, j);
        }
        Ok(())
    }
}

/// Samples `clip` at each character's `time[l]` into lane `l` of `out`, bit for bit what
/// [`crate::sample_clip`] writes for that character (no weights, no renormalisation: the
/// sampled pose as is). `cursors[l]` is character `l`'s key cursor for the clip (a hint
/// only: results never depend on it). Does not allocate once `scratch` fits the skeleton.
///
/// # Errors
/// [`AnimError::LengthMismatch`] when `rest`, `out`, the cursors or a cursor do not fit,
/// [`AnimError::IndexOutOfRange`] when the clip was built for a larger skeleton. `out` is
/// unchanged then.
pub fn sample_clip_batch(
    skeleton: &Skeleton,
    clip: &Clip,
    time: &[f32; BATCH],
    cursors: &mut [SamplingCursor],
    rest: &PoseSoa,
    scratch: &mut BatchScratch,
    out: &mut PoseBatch,
) -> Result<(), AnimError> {
    let n = skeleton.joint_count();
    check("rest pose planes", n, rest.joint_count())?;
    check("output pose batch", n, out.joint_count())?;
    check("sampling cursors", BATCH, cursors.len())?;
    for cursor in cursors.iter() {
        validate_tracks(clip, skeleton, cursor)?;
    }
    let w = rest.width();
    let Some(keys) = clip.dense.as_ref().filter(|d| d.width() == w) else {
        return sample_each(skeleton, clip, time, cursors, rest, scratch, out);
    };
    let mut rows = [0usize; BATCH];
    let mut s = [0.0f32; BATCH];
    for l in 0..BATCH {
        let t = if time[l].is_finite() { time[l] } else { 0.0 };
        let Some(span) = shared_span(clip, t, joint_keys(clip, &mut cursors[l])) else {
            return sample_each(skeleton, clip, time, cursors, rest, scratch, out);
        };
        rows[l] = span.k;
        s[l] = span.s;
    }
    let rows = KeyRows::new(keys, rows);
    let one = One {
        keys,
        rows: &rows,
        s: &s,
        rest: rest.data(),
        w,
        n,
    };
    #[cfg(target_arch = "x86_64")]
    {
        if let Some(v) = super::Avx512::detect() {
            // SAFETY: `one_avx512` only needs the CPU to support AVX-512F, which an
            // `Avx512` proves (it is only made after checking).
            #[allow(unsafe_code)]
            unsafe {
                one_avx512(v, &one, &mut out.planes)
            };
            return Ok(());
        }
        if super::avx2() {
            // SAFETY: `one_avx2` only needs the CPU to support AVX2, checked on this line.
            #[allow(unsafe_code)]
            unsafe {
                one_avx2(&one, &mut out.planes)
            };
            return Ok(());
        }
    }
    one.sample(Portable, &mut out.planes);
    Ok(())
}

/// The fallback of [`sample_clip_batch`]: each character through [`sample_clip_soa`].
fn sample_each(
    skeleton: &Skeleton,
    clip: &Clip,
    time: &[f32; BATCH],
    cursors: &mut [SamplingCursor],
    rest: &PoseSoa,
    scratch: &mut BatchScratch,
    out: &mut PoseBatch,
) -> Result<(), AnimError> {
    let n = skeleton.joint_count();
    if scratch.pose.joint_count() != n {
        *scratch = BatchScratch::new(n);
    }
    for l in 0..BATCH {
        sample_clip_soa(
            clip,
            skeleton,
            time[l],
            &mut cursors[l],
            rest,
            &mut scratch.pose,
        )?;
        for j in 0..n {
            out.set(l, j, &scratch.pose.get(j));
        }
    }
    Ok(())
}

/// The batched pass of [`sample_clip_batch`]: the clip's keys, each lane's key rows and
/// fraction, the rest pose's planes (`w` floats each) and the joint count.
struct One<'a> {
    keys: &'a DenseKeys,
    rows: &'a KeyRows,
    s: &'a Lanes,
    rest: &'a [f32],
    w: usize,
    n: usize,
}

impl One<'_> {
    /// Per joint: its rotation, translation and scale sampled in every lane where the clip
    /// animates them (the interpolation `DenseKeys` performs, see [`sample_rotation`]), else
    /// the rest pose's value broadcast.
    #[inline(always)]
    fn sample<S: Simd>(&self, v: S, out: &mut [Lanes]) {
        let Self {
            keys,
            rows,
            s,
            rest,
            w,
            n,
        } = *self;
        let s = v.load(s);
        let at_key = v.eq(s, v.splat(0.0));
        for j in 0..n {
            let base = j * PLANES;
            let rest_of = |p: usize| v.splat(rest[p * w + j]);
            match sample_rotation(v, keys, rows, s, at_key, j) {
                Some(q) => {
                    for p in 0..4 {
                        v.store(q[p], &mut out[base + QX + p]);
                    }
                }
                None => {
                    for p in 0..4 {
                        v.store(rest_of(QX + p), &mut out[base + QX + p]);
                    }
                }
            }
            for (group, first) in [(0, TX), (2, SX)] {
                match sample_vector(v, keys, group, rows, s, at_key, j) {
                    Some(x) => {
                        for p in 0..3 {
                            v.store(x[p], &mut out[base + first + p]);
                        }
                    }
                    None => {
                        for p in 0..3 {
                            v.store(rest_of(first + p), &mut out[base + first + p]);
                        }
                    }
                }
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn one_avx512(v: super::Avx512, one: &One<'_>, out: &mut [Lanes]) {
    one.sample(v, out);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn one_avx2(one: &One<'_>, out: &mut [Lanes]) {
    one.sample(Portable, out);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::isa::{Isa, set_max_isa};
    use crate::pose_soa::tests::{Lcg, clip, clip_with, skeleton};
    use crate::sample_clip;

    fn transform_bits(t: &Transform) -> [u32; 10] {
        let (tr, q, s) = (t.translation, t.rotation, t.scale);
        [tr.x, tr.y, tr.z, q.x, q.y, q.z, q.w, s.x, s.y, s.z].map(f32::to_bits)
    }

    #[test]
    fn every_lane_is_sample_clip_bit_for_bit_on_every_instruction_set() {
        let mut rng = Lcg(23);
        let n = 29;
        let sk = skeleton(n, &mut rng);
        let rest = PoseSoa::from_pose(sk.rest_pose());
        let clips = [
            clip(n, 90, true, &mut rng),
            clip_with(n, 50, false, true, &mut rng),
            clip(n, 70, false, &mut rng),
        ];
        assert!(clips[..2].iter().all(|c| c.dense.is_some()) && clips[2].dense.is_none());
        for isa in [Isa::Portable, Isa::Avx2, Isa::Avx512] {
            set_max_isa(isa);
            for c in &clips {
                let mut cursors = vec![SamplingCursor::new(c); BATCH];
                let mut one_cursor = SamplingCursor::new(c);
                let mut scratch = BatchScratch::default();
                let mut batch = PoseBatch::new(n);
                let mut lane = vec![Transform::IDENTITY; n];
                let mut one = vec![Transform::IDENTITY; n];
                for step in 0..100 {
                    let time: [f32; BATCH] = std::array::from_fn(|l| match (step + l) % 7 {
                        0 => (step + l) as f32 / 30.0,
                        1 => -0.5,
                        2 => 50.0,
                        3 if l == 5 => f32::NAN,
                        _ => (step * 7 + l * 13) as f32 / 97.0 % 3.0,
                    });
                    sample_clip_batch(&sk, c, &time, &mut cursors, &rest, &mut scratch, &mut batch)
                        .unwrap();
                    for l in 0..BATCH {
                        sample_clip(c, &sk, time[l], &mut one_cursor, &mut one, &mut []).unwrap();
                        batch.write_lane(l, &mut lane).unwrap();
                        for j in 0..n {
                            assert_eq!(
                                transform_bits(&lane[j]),
                                transform_bits(&one[j]),
                                "{isa:?}, step {step}, lane {l}, joint {j}"
                            );
                        }
                    }
                }
            }
        }
        set_max_isa(Isa::BEST);
    }

    #[test]
    fn the_joint_major_copy_is_built_on_the_first_batched_use_only() {
        let mut rng = Lcg(7);
        let n = 20;
        let sk = skeleton(n, &mut rng);
        let rest = PoseSoa::from_pose(sk.rest_pose());
        let c = clip(n, 40, true, &mut rng);
        let m = c.memory();
        assert!(m.tracks > 0 && m.dense > 0 && m.joint_major > 0, "{m:?}");
        assert!(!m.joint_major_built);
        assert_eq!(m.resident(), m.tracks + m.dense);
        let mut pose = vec![Transform::IDENTITY; n];
        sample_clip(
            &c,
            &sk,
            0.3,
            &mut SamplingCursor::new(&c),
            &mut pose,
            &mut [],
        )
        .unwrap();
        assert!(!c.memory().joint_major_built, "one character at a time");
        let mut cursors = vec![SamplingCursor::new(&c); BATCH];
        let mut out = PoseBatch::new(n);
        let mut scratch = BatchScratch::default();
        sample_clip_batch(
            &sk,
            &c,
            &[0.3; BATCH],
            &mut cursors,
            &rest,
            &mut scratch,
            &mut out,
        )
        .unwrap();
        let built = c.memory();
        assert!(built.joint_major_built);
        assert_eq!(built.joint_major, m.joint_major);
        assert_eq!(built.resident(), m.tracks + m.dense + m.joint_major);
        assert_eq!(c, c.clone(), "equality ignores whether the copy is built");
    }

    #[test]
    fn bad_sizes_are_errors_and_leave_the_output() {
        let mut rng = Lcg(5);
        let sk = skeleton(12, &mut rng);
        let rest = PoseSoa::from_pose(sk.rest_pose());
        let c = clip(12, 10, true, &mut rng);
        let mut scratch = BatchScratch::default();
        let mut out = PoseBatch::new(12);
        let before = out.clone();
        let time = [0.1; BATCH];
        let mut few = vec![SamplingCursor::new(&c); BATCH - 1];
        assert!(
            sample_clip_batch(&sk, &c, &time, &mut few, &rest, &mut scratch, &mut out).is_err()
        );
        let mut cursors = vec![SamplingCursor::new(&c); BATCH];
        let mut small = PoseBatch::new(11);
        assert!(
            sample_clip_batch(
                &sk,
                &c,
                &time,
                &mut cursors,
                &rest,
                &mut scratch,
                &mut small
            )
            .is_err()
        );
        assert_eq!(out, before);
        let mut short = vec![Transform::IDENTITY; 11];
        assert!(out.write_lane(0, &mut short).is_err());
    }
}
