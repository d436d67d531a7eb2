//! The allocator's demotion steps: where one step takes a character (the next coarser tier,
//! or off past the 2 px limit or off screen), the order steps are taken in (a key from the
//! character's significance, the tiers it already dropped and whether it is among the
//! nearest), and the key levels the bucketed demotion sums savings in
//! ([`crate::Allocator`]).

use crate::tier::{TIER_COUNT, Tier, Tracked};

/// How much more significant each tier a character has already dropped makes it for its
/// next drop: the least significant characters drop a tier first, and a character drops a
/// second tier only before ones more than this many times as significant drop their first.
/// A power of two, so a step's key differs from the one before by one in its f32 exponent.
pub const PASS_WEIGHT: f32 = 2.0;

/// Key levels: the f32 bits of a key (a finite significance below the viewport cap, times
/// `PASS_WEIGHT` to at most the tier count, times `PROTECT_WEIGHT`: below 2^27) over 2^17,
/// 64 levels an octave.
pub(crate) const LEVELS: usize = (0x4D00_0000u32 >> 17) as usize;

/// The most a demotion may add to a character's displayed error, pixels: a character is
/// turned coarser only to a tier whose error bound (one pixel at the tier's nearest
/// distance) is at most this at the character's own distance; past that it goes off, since
/// a character shown with a larger error is worse than one not shown.
pub const MAX_DEMOTED_PX: f32 = 2.0;

/// Each tier's upper significance in `table` (infinite for the finest).
pub(crate) fn uppers(table: &crate::TierTable) -> [f32; TIER_COUNT] {
    let mut u = [f32::INFINITY; TIER_COUNT];
    for (upper, finer) in u[1..].iter_mut().zip(&table.tiers) {
        *upper = finer.min_px;
    }
    u
}

/// The coarsest tier character `c` may be shown in: the coarsest whose error bound at its
/// size on screen, `significance / upper`, is at most [`MAX_DEMOTED_PX`] (every tier
/// without `uppers`).
pub(crate) fn limit(c: &Tracked, uppers: Option<&[f32; TIER_COUNT]>) -> Tier {
    let Some(u) = uppers else {
        return Tier::COARSEST;
    };
    (0..TIER_COUNT)
        .rev()
        .find(|&t| c.significance <= MAX_DEMOTED_PX * u[t])
        .and_then(Tier::new)
        .unwrap_or(Tier::FULL)
}

/// Where one demotion step from `from` takes `c`: the next coarser tier, or off for a
/// character off screen; past its `limit`, off, or `floor` when the pass may not go below
/// it (a kept character promoted past its limit goes back to the tier it had).
pub(crate) fn step_to(c: &Tracked, from: Tier, limit: Tier, floor: Tier) -> Tier {
    let direct = c.significance.is_nan() || c.significance <= 0.0;
    let to = from.coarser();
    if direct {
        Tier::OFF
    } else if to > limit {
        floor
    } else {
        to
    }
}

/// The demotion steps of a character from tier `start` (its wanted tier or coarser) down to
/// `floor`: `(k, from, to)` with `k` the tiers `from` is below the wanted one. Each step is
/// [`step_to`]'s: off-screen characters (near the frustum, or in their grace) have one step,
/// straight to off, since a coarser chain would cost a keyframe for something not shown;
/// a character past its `limit` goes straight off too, or to its `floor` when the pass may
/// not go below it.
pub(crate) fn steps(
    c: &Tracked,
    start: Tier,
    floor: Tier,
    limit: Tier,
) -> impl Iterator<Item = (u32, Tier, Tier)> + use<> {
    let c = *c;
    let dropped = start.index().saturating_sub(c.wanted.index()) as u32;
    let next = move |from: Tier| -> Option<Tier> {
        (from < floor).then(|| step_to(&c, from, limit, floor))
    };
    std::iter::successors(
        next(start).map(|to| (dropped, start, to)),
        move |&(k, _, from)| next(from).map(|to| (k + 1, from, to)),
    )
}

/// How many of the most significant on-screen characters the budget turns coarser only
/// once every other character is off: a viewer's nearest characters get the full rate
/// whenever the budget can pay for them. The goal names the 50 nearest whose joints show on
/// screen; significance counts every sphere the frustum touches and ranks by size, not
/// distance, so 14 more keep those 50 inside (with 50, 3 % of the 50 nearest missed a
/// 60 Hz frame in a 10-viewer crowd run; with 64, none).
pub const PROTECTED_NEAREST: usize = 64;

/// The factor on a protected character's keys: more than [`PASS_WEIGHT`] to the tier count,
/// so its first step comes after the last step of every character less significant.
pub(crate) const PROTECT_WEIGHT: f32 = 256.0;

/// The significance of the [`PROTECTED_NEAREST`]-th most significant character on screen
/// (every one on screen when fewer are; infinity when none is).
pub(crate) fn protect_threshold(tracked: &[Tracked], scratch: &mut Vec<f32>) -> f32 {
    scratch.clear();
    scratch.extend(tracked.iter().map(|c| c.significance).filter(|&s| s > 0.0));
    if scratch.is_empty() {
        return f32::INFINITY;
    }
    let n = scratch.len();
    if n <= PROTECTED_NEAREST {
        return scratch.iter().copied().fold(f32::INFINITY, f32::min);
    }
    let (_, &mut nth, _) = scratch.select_nth_unstable_by(n - PROTECTED_NEAREST, f32::total_cmp);
    nth
}

/// A step's key: the character's significance times [`PASS_WEIGHT`] to the tiers it has
/// already dropped (`k`), times [`PROTECT_WEIGHT`] when it is at least `protect_px` (one of
/// the nearest), as bits that sort as the number does (it is never negative); then its id,
/// then its index.
pub(crate) fn step_key(c: &Tracked, k: u32, i: u32, protect_px: f32) -> (u32, u32, u32) {
    let mut key = c.significance.clamp(0.0, 16_384.0) * PASS_WEIGHT.powi(k as i32);
    if c.significance >= protect_px {
        key *= PROTECT_WEIGHT;
    }
    (key.to_bits(), c.id, i)
}

/// A step's key level.
pub(crate) fn level(c: &Tracked, k: u32, protect_px: f32) -> usize {
    ((step_key(c, k, 0, protect_px).0 >> 17) as usize).min(LEVELS - 1)
}
