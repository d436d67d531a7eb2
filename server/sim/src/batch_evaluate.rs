//! The Evaluate stage on the batched path: characters whose pose this tick is one clip as
//! sampled ([`Controller::single_clip`]) are grouped by asset and clip into lanes of
//! [`sample_clip_batch`], every other character is evaluated alone by
//! [`Controller::evaluate`], all inside the same stage.
//!
//! Grouping is redone every tick from the controllers' state, in character order, so
//! characters move into and out of batches as their controllers change (a crossfade, a
//! ragdoll, an IK goal) and the groups do not depend on the thread count. A lane computes
//! exactly what [`Controller::evaluate`] computes for its character (the sampled pose bit for
//! bit, then the same `hold_in_place` of the root), so digests do not depend on which path a
//! character took, nor on the instruction-set copy the batched sampler ran.
//!
//! By default the stage batches only where the batched sampler runs its AVX-512 copy
//! ([`rigstream_anim::batch_is_vectorised`]): the AVX2 and portable copies are slower than
//! one character at a time (docs/benchmarks.md). [`World::set_batched_evaluate`] forces
//! either path.
//!
//! [`Controller::single_clip`]: crate::Controller::single_clip
//! [`Controller::evaluate`]: crate::Controller::evaluate

use std::cell::RefCell;
use std::collections::HashMap;

use rayon::prelude::*;
use rigstream_anim::{BATCH, BatchScratch, PoseBatch, SamplingCursor, sample_clip_batch};

use crate::character_asset::hold_in_place;
use crate::controller::EvalScratch;
use crate::world::{Character, PhysicsMode, World};

/// Groups smaller than this are evaluated one character at a time: a batch costs about as
/// much as [`BATCH`] lanes whatever it holds.
const MIN_LANES: usize = 4;

thread_local! {
    /// Per-thread buffers of the batched sampler: a key cursor per lane and the fallback's
    /// scratch (they live across ticks; cursors are hints, so results never depend on them).
    static BATCH_SCRATCH: RefCell<(Vec<SamplingCursor>, BatchScratch)> =
        RefCell::new((Vec::new(), BatchScratch::default()));
    /// Per-thread buffers of the one-at-a-time path.
    static EVAL_SCRATCH: RefCell<EvalScratch> = RefCell::new(EvalScratch::default());
}

/// One batch of a tick: characters of one asset playing one clip.
#[derive(Debug, Clone)]
struct Batch {
    /// The clip every lane plays.
    clip: u16,
    /// Character indices, one per lane (the first `len`).
    members: [u32; BATCH],
    /// Lanes in use.
    len: usize,
    /// Each lane's clip time (unused lanes repeat the first).
    time: [f32; BATCH],
    /// Whether the batched sampler ran (else the members are evaluated alone).
    ok: bool,
}

/// The batched Evaluate stage's state: this tick's batches and their poses (buffers reused
/// across ticks), each character's lane, and whether batching is on.
#[derive(Debug, Default)]
pub(crate) struct BatchEvaluate {
    /// Batch or not; `None`: where the AVX-512 copy runs.
    enabled: Option<bool>,
    batches: Vec<Batch>,
    poses: Vec<PoseBatch>,
    /// Per character index: its (batch, lane) this tick.
    lane_of: Vec<Option<(u32, u8)>>,
    /// Open batch per (asset address, clip) while grouping.
    open: HashMap<(usize, u16), usize>,
    lanes: usize,
    /// Per character index, whether this tick skips it (`crate::demand`; empty: none).
    pub(crate) skip: Vec<bool>,
}

/// What a character evaluates this tick when it may batch: its clip and clip time. Ragdoll
/// modes other than [`PhysicsMode::Animated`] and active IK goals keep a character on the
/// one-at-a-time path (the stages after Evaluate rework its pose).
fn batchable(c: &Character) -> Option<(u16, f32)> {
    if c.physics != PhysicsMode::Animated || c.live.is_some() {
        return None;
    }
    if c.ik.iter().any(|(g, r)| g.weight * r.value() > 0.0) {
        return None;
    }
    c.controller.single_clip(&c.asset)
}

impl BatchEvaluate {
    /// This tick's batches from the characters' controllers, in character order; groups
    /// under [`MIN_LANES`] are dissolved.
    fn group(&mut self, characters: &[Character]) {
        self.batches.clear();
        self.open.clear();
        self.lane_of.clear();
        self.lane_of.resize(characters.len(), None);
        self.lanes = 0;
        if !self
            .enabled
            .unwrap_or_else(rigstream_anim::batch_is_vectorised)
        {
            return;
        }
        for (i, c) in characters.iter().enumerate() {
            if self.skip.get(i).copied().unwrap_or(false) {
                continue;
            }
            let Some((clip, time)) = batchable(c) else {
                continue;
            };
            let key = (std::sync::Arc::as_ptr(&c.asset) as usize, clip);
            let b = match self.open.get(&key) {
                Some(&b) if self.batches[b].len < BATCH => b,
                _ => {
                    self.batches.push(Batch {
                        clip,
                        members: [0; BATCH],
                        len: 0,
                        time: [time; BATCH],
                        ok: false,
                    });
                    self.open.insert(key, self.batches.len() - 1);
                    self.batches.len() - 1
                }
            };
            let batch = &mut self.batches[b];
            batch.members[batch.len] = i as u32;
            batch.time[batch.len] = time;
            batch.len += 1;
        }
        self.batches.retain(|b| b.len >= MIN_LANES);
        for (bi, b) in self.batches.iter().enumerate() {
            for (l, &m) in b.members[..b.len].iter().enumerate() {
                self.lane_of[m as usize] = Some((bi as u32, l as u8));
            }
            self.lanes += b.len;
        }
    }

    /// Every batch sampled into its pose batch, in parallel.
    fn sample(&mut self, characters: &[Character]) {
        while self.poses.len() < self.batches.len() {
            self.poses.push(PoseBatch::new(0));
        }
        self.batches
            .par_iter_mut()
            .zip(self.poses.par_iter_mut())
            .for_each(|(b, out)| {
                let asset = &characters[b.members[0] as usize].asset;
                let (sk, clip) = (&asset.skeleton, &asset.clips[b.clip as usize]);
                if out.joint_count() != sk.joint_count() {
                    *out = PoseBatch::new(sk.joint_count());
                }
                BATCH_SCRATCH.with(|s| {
                    let (cursors, scratch) = &mut *s.borrow_mut();
                    cursors.resize_with(BATCH, || SamplingCursor::new(clip));
                    for c in cursors.iter_mut().filter(|c| !c.fits(clip)) {
                        *c = SamplingCursor::new(clip);
                    }
                    let rest = &asset.rest_planes;
                    b.ok =
                        sample_clip_batch(sk, clip, &b.time, cursors, rest, scratch, out).is_ok();
                });
            });
    }
}

/// A batched character's pose from its lane, the root held in place as
/// `Controller::evaluate` holds it; `false` (nothing written) when the lane does not fit.
fn write_lane(c: &mut Character, batch: &Batch, pose: &PoseBatch, lane: usize) -> bool {
    if pose.write_lane(lane, &mut c.pose).is_err() {
        return false;
    }
    if let Some(r) = c.asset.root_joint {
        hold_in_place(
            &mut c.pose[r as usize],
            c.asset.root_start(batch.clip as usize),
        );
    }
    true
}

/// One character alone through [`crate::Controller::evaluate`].
fn evaluate_one(c: &mut Character) {
    EVAL_SCRATCH.with(|s| {
        let s = &mut *s.borrow_mut();
        let (mut pose, mut morph) = (std::mem::take(&mut c.pose), std::mem::take(&mut c.morph));
        let _ = c.controller.evaluate(&c.asset, s, &mut pose, &mut morph);
        crate::live::show_live_pose(c.live.as_deref(), &mut pose);
        c.pose = pose;
        c.morph = morph;
    });
}

impl BatchEvaluate {
    /// The Evaluate stage over `characters` (inside the world's thread pool): every
    /// character's pose and morph weights from its controller, batched where the shape
    /// allows (see the module docs), else one at a time.
    pub(crate) fn evaluate(&mut self, characters: &mut [Character]) {
        // Stage 1: this tick's groups, from the controllers.
        self.group(characters);
        // Stage 2: every batch sampled.
        self.sample(characters);
        // Stage 3: each character's pose, from its lane or evaluated alone.
        let (batches, poses, skip) = (&self.batches, &self.poses, &self.skip);
        characters
            .par_iter_mut()
            .zip(self.lane_of.par_iter())
            .enumerate()
            .for_each(|(i, (c, lane))| {
                if skip.get(i).copied().unwrap_or(false) {
                    return;
                }
                let done = lane.is_some_and(|(b, l)| {
                    let b = b as usize;
                    batches[b].ok && write_lane(c, &batches[b], &poses[b], l as usize)
                });
                if !done {
                    evaluate_one(c);
                }
            });
    }
}

impl World {
    /// Characters evaluated in a batch at the last tick (lanes in use, summed over batches):
    /// 0 with batching off or when no shape batched.
    pub fn batched_lanes(&self) -> usize {
        self.batch.lanes
    }

    /// Whether the character at `index` of [`World::characters`] was evaluated in a batch at
    /// the last tick (`false` past the end, or for a character spawned since).
    pub fn evaluated_in_batch(&self, index: usize) -> bool {
        self.batch
            .lane_of
            .get(index)
            .copied()
            .flatten()
            .is_some_and(|(b, _)| self.batch.batches[b as usize].ok)
    }

    /// Forces the batched Evaluate path on or off (every character evaluated alone). Without
    /// this call the world batches where the batched sampler has its AVX-512 copy to run
    /// ([`rigstream_anim::batch_is_vectorised`], checked every tick). Results are the same
    /// bits either way; only speed changes.
    pub fn set_batched_evaluate(&mut self, on: bool) {
        self.batch.enabled = Some(on);
    }
}
