//! The byte budget of one viewer: the [`Allocator`] that fits the tiers a refresh wants into
//! the bytes the viewer may still spend, and the [`ByteAccountant`] that counts what was sent
//! in 1 s windows and corrects the estimates the allocator works from.
//!
//! Everything sent counts: a chain's frames at its tier's rate (steady bytes per second), the
//! keyframe of a chain newly sent to the viewer (a character that changes tier joins another
//! chain), `CharacterAdded` for a character the viewer did not receive, and an asset's
//! skeleton the first time the viewer receives a character of it.
//!
//! The allocator holds three limits per refresh period `P` (the tier refresh, 6 ticks) and
//! window `W` (1 s), with `B` the budget in bytes per second. A character is **kept** when
//! the viewer receives it already (its `CharacterAdded` and first keyframe are paid) and
//! **new** when it does not:
//!
//! - **kept:** `steady(kept) · W + one-offs(kept) ≤ B · W`: the characters the viewer
//!   receives keep their places ahead of new ones; only their steady rate (and the keyframe
//!   of a tier change) competes for the budget, since dropping one would waste what was paid
//!   for it and bring nothing back of the one-offs already sent;
//! - **sustained:** `steady · W + one-offs ≤ B · W − one-offs sent in the last W − P`: a new
//!   character is admitted only while the steady rate of all and every one-off of the last
//!   second still fit one second's budget (a one-off is paid for by a second of lower steady
//!   rate, so a keyframe weighs about as much as a second of a coarse chain), so a second
//!   spent on `CharacterAdded` is followed by the steady rate of what it added, not by a
//!   drop of everything and a second burst;
//! - **window:** `steady · P + one-offs ≤ (1 + WINDOW_SLACK) · B · W − bytes sent in the
//!   last W − P`: the window that ends with this period stays within [`WINDOW_SLACK`] of
//!   the budget while the steady rate is still coming down (a viewer that turns round).
//!
//! It starts every kept character at the tier its significance wants. While the kept limit
//! is broken it moves the least significant kept character one tier coarser, down to off; a
//! character that has already dropped `k` tiers counts [`PASS_WEIGHT`]`^k` times its
//! significance for its next drop, so far characters drop a tier first and the nearest keep
//! their detail longest, without the farthest simply vanishing; the [`PROTECTED_NEAREST`]
//! most significant on screen step only once every other character is off, so they keep the
//! full rate whenever the budget can pay for them. Ties go to the lower id.
//! Characters outside the frustum (near it, or streaming through their grace) have
//! significance 0, so they go first, and straight to off. Each character steps at most
//! [`TIER_COUNT`] times; the steps are bucketed by key, so this is linear in them plus a sort
//! of one bucket (`Allocator::demote`). Then every new character starts at the tier it
//! wants, and while the sustained limit is broken the new ones step coarser in the same
//! order, kept ones untouched (a new one that reaches off waits for a later refresh). Then,
//! while the window limit is broken, one-offs
//! that can wait do, least significant first: a character the viewer does not receive yet
//! stays off until a later refresh, a promoted one stays in its tier (a sort of those). So a
//! viewer that turns round gets the characters it now faces most significant first, as many
//! as the window leaves room for at each refresh.
//!
//! A budget change resets the look-back: from the viewer's first refresh after it (at most
//! `P` later), 1 s windows are within the new budget when the estimates are exact.

use crate::ViewError;
use crate::demotion::{LEVELS, level, limit, protect_threshold, step_key, step_to, steps, uppers};
pub use crate::demotion::{MAX_DEMOTED_PX, PASS_WEIGHT, PROTECTED_NEAREST};
use crate::tier::{TIER_COUNT, Tier, Tracked};

/// How far over the budget the window limit lets one 1 s window run while the steady rate
/// comes down (the goal: at most 1.25 × the budget in any window).
pub const WINDOW_SLACK: f64 = 0.2;

/// What one asset's characters cost a viewer, as the service measures it from chain sizes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AssetCosts {
    /// Bytes per second of one character's chain in each tier (frames at the tier's rate).
    pub rate_bytes_per_s: [f32; TIER_COUNT],
    /// Bytes of a keyframe of each tier's chain (sent when the viewer joins that chain).
    pub keyframe_bytes: [u32; TIER_COUNT],
    /// Bytes of `CharacterAdded` (sent when the viewer starts receiving the character).
    pub added_bytes: u32,
    /// Bytes of the asset's skeleton description (sent once per viewer).
    pub skeleton_bytes: u32,
}

/// The bytes a viewer may spend in the coming refresh period ([`ByteAccountant::room`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Room {
    /// `B · W`: what one window may hold (the kept limit's right side).
    pub budget_bytes: f64,
    /// `B · W` less the one-offs sent in the last `W − P` (the sustained limit's right side).
    pub window_bytes: f64,
    /// `(1 + WINDOW_SLACK) · B · W` less everything sent in the last `W − P` (the window
    /// limit's right side).
    pub period_bytes: f64,
    /// The refresh period in seconds.
    pub period_s: f64,
    /// The window in seconds.
    pub window_s: f64,
}

/// What an allocation plans for the coming period (estimates, correction applied).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Plan {
    /// The steady bytes per second of every character's assigned tier.
    pub steady_bytes_per_s: f64,
    /// The one-off bytes to send now: keyframes, `CharacterAdded`, skeletons.
    pub one_off_bytes: f64,
    /// Characters per assigned tier.
    pub per_tier: [u32; TIER_COUNT],
    /// Characters whose tier changes (off to on, on to off, or between tiers).
    pub changes: u32,
    /// Tier steps the budget took off what significance wanted.
    pub demotions: u32,
}

/// The allocator's reusable scratch (one per viewer or per thread).
#[derive(Debug, Clone, Default)]
pub struct Allocator {
    /// Per key level, the savings of the steps in it.
    levels: Vec<f64>,
    /// The steps of the cut level: `(key bits, id, index)`.
    cut: Vec<(u32, u32, u32)>,
    /// Characters whose one-off can wait: `(significance bits, id, index)`.
    deferrable: Vec<(u32, u32, u32)>,
    /// Per asset: characters assigned a tier that sends.
    asset_on: Vec<u32>,
    /// Per character: the tier stage 2 left it at, the coarsest stage 3 may move it to.
    floor: Vec<Tier>,
    /// The significance from which a character is among the [`PROTECTED_NEAREST`] most
    /// significant on screen ([`protect_threshold`]).
    protect_px: f32,
    /// Scratch of the on-screen significances.
    significances: Vec<f32>,
    /// Each tier's upper significance (px; the next finer tier's `min_px`), from
    /// [`Allocator::set_table`]: how far a character may be turned coarser
    /// ([`MAX_DEMOTED_PX`]). Unset, no limit.
    uppers: Option<[f32; TIER_COUNT]>,
}

/// The running estimate while tiers are moved.
struct Tally<'a> {
    costs: &'a [AssetCosts],
    skeleton_sent: &'a [bool],
    correction: f64,
    steady: f64,
    one_off: f64,
}

impl Tally<'_> {
    fn steady(&self, c: &Tracked, tier: Tier) -> f64 {
        match self.costs[usize::from(c.asset)]
            .rate_bytes_per_s
            .get(tier.index())
        {
            Some(&r) => f64::from(r) * self.correction,
            None => 0.0,
        }
    }

    fn one_off(&self, c: &Tracked, tier: Tier) -> f64 {
        if tier.is_off() || tier == c.sent {
            return 0.0;
        }
        let a = &self.costs[usize::from(c.asset)];
        let added = if c.sent.is_off() { a.added_bytes } else { 0 };
        f64::from(a.keyframe_bytes[tier.index()] + added) * self.correction
    }

    fn skeleton(&self, asset: u16) -> f64 {
        if self
            .skeleton_sent
            .get(usize::from(asset))
            .copied()
            .unwrap_or(false)
        {
            0.0
        } else {
            f64::from(self.costs[usize::from(asset)].skeleton_bytes) * self.correction
        }
    }

    /// The limit of `class`: the kept limit over kept characters alone, the sustained limit
    /// over all.
    fn holds(&self, room: &Room, class: Class) -> bool {
        self.steady * room.window_s + self.one_off <= class.limit(room)
    }

    /// The window limit.
    fn window(&self, room: &Room) -> bool {
        self.steady * room.period_s + self.one_off <= room.period_bytes
    }
}

impl Allocator {
    /// An empty scratch.
    pub fn new() -> Self {
        Self::default()
    }

    /// Takes the tier table's bands: from then on a character is turned coarser only to a
    /// tier whose error bound at its distance is at most [`MAX_DEMOTED_PX`] pixels, and
    /// straight off past that.
    pub fn set_table(&mut self, table: &crate::TierTable) {
        self.uppers = Some(uppers(table));
    }

    /// Sets each character's `assigned` tier (never finer than `wanted`) so the plan fits
    /// `room`. `costs` is indexed by asset, `skeleton_sent` says which assets' skeletons the
    /// viewer holds, and every estimate is multiplied by `correction`
    /// ([`ByteAccountant::correction`]). O(n log n) at worst in the characters given.
    ///
    /// # Errors
    /// [`ViewError::UnknownAsset`] when a character names an asset `costs` lacks.
    pub fn allocate(
        &mut self,
        tracked: &mut [Tracked],
        costs: &[AssetCosts],
        skeleton_sent: &[bool],
        room: Room,
        correction: f32,
    ) -> Result<Plan, ViewError> {
        let mut tally = Tally {
            costs,
            skeleton_sent,
            correction: f64::from(correction),
            steady: 0.0,
            one_off: 0.0,
        };
        // Stage 1: every kept character at the tier it has (or the coarser one it wants),
        // everything else off, and what that costs; which characters are the nearest.
        self.start(tracked, &mut tally)?;
        self.protect_px = protect_threshold(tracked, &mut self.significances);
        // Stage 2: kept characters one tier coarser at a time, least significant for its
        // tier first, until the kept limit holds.
        let mut demotions = self.demote(tracked, &mut tally, &room, Class::Kept);
        // Stage 3: new characters and promotions at the tier they want, then one tier
        // coarser at a time in the same order, down to where stage 2 left them, until the
        // sustained limit holds.
        self.floor.clear();
        for c in tracked.iter_mut() {
            self.floor.push(c.assigned);
            c.assigned = c.assigned.min(c.wanted);
        }
        self.retally(tracked, &mut tally);
        demotions += self.demote(tracked, &mut tally, &room, Class::Rest);
        // Stage 4: one-offs deferred, least significant first, until the window limit holds.
        demotions += self.defer(tracked, &mut tally, &room);
        // Stage 5: what the plan holds.
        let mut plan = Plan {
            steady_bytes_per_s: tally.steady,
            one_off_bytes: tally.one_off,
            demotions,
            ..Plan::default()
        };
        for c in tracked.iter() {
            if let Some(n) = plan.per_tier.get_mut(c.assigned.index()) {
                *n += 1;
            }
            plan.changes += u32::from(c.assigned != c.sent);
        }
        Ok(plan)
    }

    /// Stage 1: every kept character at [`Class::kept_start`], every other one off, and the
    /// tally of that.
    fn start(&mut self, tracked: &mut [Tracked], tally: &mut Tally<'_>) -> Result<(), ViewError> {
        self.asset_on.clear();
        self.asset_on.resize(tally.costs.len(), 0);
        for c in tracked.iter_mut() {
            if usize::from(c.asset) >= tally.costs.len() {
                return Err(ViewError::UnknownAsset {
                    id: c.id,
                    asset: c.asset,
                    assets: tally.costs.len(),
                });
            }
            c.assigned = Class::kept_start(c).unwrap_or(Tier::OFF);
            if c.assigned.is_off() {
                continue;
            }
            tally.steady += tally.steady(c, c.assigned);
            tally.one_off += tally.one_off(c, c.assigned);
            let on = &mut self.asset_on[usize::from(c.asset)];
            if *on == 0 {
                tally.one_off += tally.skeleton(c.asset);
            }
            *on += 1;
        }
        Ok(())
    }

    /// Stages 2 and 3: the demotion steps of the characters of `class` in key order
    /// ([`step_key`]) until the tally holds the class's limit; returns the steps taken.
    ///
    /// Stepping one at a time through a heap costs a heap operation per step, and a crowd
    /// far over its budget takes thousands of steps. So the steps' savings are summed in a
    /// histogram of key levels (the key's f32 bits over 2^17: 64 levels an octave, in order),
    /// every step below the level where the savings reach the excess is taken at once, and
    /// only that level's steps are sorted and taken one by one. Skeleton savings are left out
    /// of the histogram (they are not one step's), so the bulk never overshoots; the steps of
    /// the last level are taken with the exact tally. Linear in the steps, plus a sort of one
    /// level.
    fn demote(
        &mut self,
        tracked: &mut [Tracked],
        tally: &mut Tally<'_>,
        room: &Room,
        class: Class,
    ) -> u32 {
        if tally.holds(room, class) {
            return 0;
        }
        let excess = tally.steady * room.window_s + tally.one_off - class.limit(room);
        // a: each level's savings.
        self.levels.clear();
        self.levels.resize(LEVELS, 0.0);
        for (i, c) in tracked.iter().enumerate() {
            for (k, from, to) in self.class_steps(c, i, class) {
                let saving = (tally.steady(c, from) - tally.steady(c, to)) * room.window_s
                    + tally.one_off(c, from)
                    - tally.one_off(c, to);
                self.levels[level(c, k, self.protect_px)] += saving;
            }
        }
        // b: the level whose savings reach the excess.
        let mut saved = 0.0;
        let cut = self
            .levels
            .iter()
            .position(|&s| {
                saved += s;
                saved >= excess
            })
            .unwrap_or(LEVELS - 1);
        // c: every step below it at once; the cut level's steps collected.
        let mut taken = 0;
        self.cut.clear();
        for (i, c) in tracked.iter_mut().enumerate() {
            let mut to = c.assigned;
            for (k, _, next) in self.class_steps(c, i, class) {
                match level(c, k, self.protect_px).cmp(&cut) {
                    std::cmp::Ordering::Less => {
                        to = next;
                        taken += 1;
                    }
                    std::cmp::Ordering::Equal => {
                        self.cut.push(step_key(c, k, i as u32, self.protect_px));
                    }
                    std::cmp::Ordering::Greater => {}
                }
            }
            c.assigned = to;
        }
        self.retally(tracked, tally);
        // d: the cut level's steps in key order, until the tally fits.
        self.cut.sort_unstable();
        for k in 0..self.cut.len() {
            if tally.holds(room, class) {
                break;
            }
            let i = self.cut[k].2 as usize;
            let floor = self.class_floor(i, class);
            let c = &mut tracked[i];
            let to = step_to(c, c.assigned, limit(c, self.uppers.as_ref()), floor);
            self.assign(c, to, tally);
            taken += 1;
        }
        taken
    }

    /// The demotion steps of character `c` (at index `i`) in a pass over `class`: a kept
    /// character's from [`Class::kept_start`] down to off; in the pass over the rest, from
    /// the tier it wants down to where stage 2 left it (off for one that is not kept).
    fn class_steps(
        &self,
        c: &Tracked,
        i: usize,
        class: Class,
    ) -> impl Iterator<Item = (u32, Tier, Tier)> + use<> {
        let start = match class {
            Class::Kept => Class::kept_start(c).unwrap_or(Tier::OFF),
            Class::Rest => c.wanted,
        };
        let floor = self.class_floor(i, class);
        steps(c, start, floor, limit(c, self.uppers.as_ref()))
    }

    /// The coarsest tier a pass over `class` may move character `i` to: off for kept
    /// characters, where stage 2 left it for the rest.
    fn class_floor(&self, i: usize, class: Class) -> Tier {
        match class {
            Class::Kept => Tier::OFF,
            Class::Rest => self.floor.get(i).copied().unwrap_or(Tier::OFF),
        }
    }

    /// The tally and per-asset counts of the tiers assigned now.
    fn retally(&mut self, tracked: &[Tracked], tally: &mut Tally<'_>) {
        (tally.steady, tally.one_off) = (0.0, 0.0);
        self.asset_on.iter_mut().for_each(|n| *n = 0);
        for c in tracked.iter().filter(|c| !c.assigned.is_off()) {
            tally.steady += tally.steady(c, c.assigned);
            tally.one_off += tally.one_off(c, c.assigned);
            let on = &mut self.asset_on[usize::from(c.asset)];
            if *on == 0 {
                tally.one_off += tally.skeleton(c.asset);
            }
            *on += 1;
        }
    }

    /// Stage 3: while the window limit is broken, the least significant character with a
    /// one-off that can wait waits: one the viewer does not receive yet stays off, one
    /// promoted stays at the tier it has. Returns the characters deferred.
    fn defer(&mut self, tracked: &mut [Tracked], tally: &mut Tally<'_>, room: &Room) -> u32 {
        if tally.window(room) {
            return 0;
        }
        self.deferrable.clear();
        for (i, c) in tracked.iter().enumerate() {
            let promoted = !c.assigned.is_off() && c.assigned < c.sent;
            if !c.assigned.is_off() && (c.sent.is_off() || promoted) {
                self.deferrable
                    .push((c.significance.max(0.0).to_bits(), c.id, i as u32));
            }
        }
        self.deferrable.sort_unstable();
        let mut steps = 0;
        for k in 0..self.deferrable.len() {
            if tally.window(room) {
                break;
            }
            let c = &mut tracked[self.deferrable[k].2 as usize];
            let to = c.sent;
            self.assign(c, to, tally);
            steps += 1;
        }
        steps
    }

    /// Moves `c` to tier `to`, keeping the tally and the per-asset counts.
    fn assign(&mut self, c: &mut Tracked, to: Tier, tally: &mut Tally<'_>) {
        let from = c.assigned;
        tally.steady += tally.steady(c, to) - tally.steady(c, from);
        tally.one_off += tally.one_off(c, to) - tally.one_off(c, from);
        c.assigned = to;
        if to.is_off() && !from.is_off() {
            let on = &mut self.asset_on[usize::from(c.asset)];
            *on -= 1;
            if *on == 0 {
                tally.one_off -= tally.skeleton(c.asset);
            }
        }
    }
}

/// Which demotion pass steps a character, and the limit it holds them to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Class {
    /// Characters the viewer receives and sees (significance above 0): what they cost to
    /// start is paid, so they hold the tier they have against the budget alone.
    Kept,
    /// New characters, off-screen ones and the promotions of kept ones: each one-off they
    /// would cost is held to what the one-offs of the last window leave.
    Rest,
}

impl Class {
    /// Where a kept character starts (the tier it has, or the coarser one it wants now), or
    /// `None` when it is not kept.
    fn kept_start(c: &Tracked) -> Option<Tier> {
        (!c.sent.is_off() && c.significance > 0.0).then(|| c.sent.max(c.wanted))
    }

    /// The right side of the class's limit: the budget of a window for kept characters,
    /// what the one-offs of the last window leave of it for the rest.
    fn limit(self, room: &Room) -> f64 {
        match self {
            Class::Kept => room.budget_bytes,
            Class::Rest => room.window_bytes,
        }
    }
}

/// One completed 1 s window of a viewer's bytes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WindowReport {
    /// Bytes sent in the window.
    pub sent_bytes: u64,
    /// Bytes the allocator's plans estimated for it.
    pub estimated_bytes: f64,
    /// The correction after this window.
    pub correction: f32,
}

/// Counts what one viewer was sent, tick by tick: the look-back the [`Allocator`]'s limits
/// need, 1 s windows for metrics, and the correction of the estimates.
///
/// The correction is a simple feedback on the estimate error: after each window it moves
/// halfway towards `sent / estimated` (multiplicatively, within 0.25..=4), and the allocator
/// multiplies every estimate by it.
#[derive(Debug, Clone, PartialEq)]
pub struct ByteAccountant {
    /// `(all bytes, one-off bytes)` of the last window's ticks, by tick modulo the window.
    ring: Vec<(u32, u32)>,
    /// Ticks recorded.
    ticks: u64,
    /// Ticks recorded since the budget last changed.
    since_change: u64,
    /// The open window: bytes sent, bytes estimated.
    window_sent: u64,
    window_estimated: f64,
    correction: f32,
}

impl ByteAccountant {
    /// An accountant for a stream of `ticks_per_s` ticks a second (the window is 1 s).
    pub fn new(ticks_per_s: u32) -> Self {
        Self {
            ring: vec![(0, 0); ticks_per_s.max(1) as usize],
            ticks: 0,
            since_change: 0,
            window_sent: 0,
            window_estimated: 0.0,
            correction: 1.0,
        }
    }

    /// Ticks per window.
    pub fn window_ticks(&self) -> u32 {
        self.ring.len() as u32
    }

    /// The factor the allocator multiplies its estimates by.
    pub fn correction(&self) -> f32 {
        self.correction
    }

    /// Forgets the look-back (the budget changed: bytes sent under the old one do not count
    /// against the new one).
    pub fn budget_changed(&mut self) {
        self.since_change = 0;
    }

    /// Records one tick: `sent_bytes` in all, of which `one_off_bytes` were keyframes,
    /// `CharacterAdded` and skeletons, against `estimated_bytes` the plan expected. Returns
    /// the window's report when the tick closes a 1 s window.
    pub fn record(
        &mut self,
        sent_bytes: u32,
        one_off_bytes: u32,
        estimated_bytes: f64,
    ) -> Option<WindowReport> {
        let w = self.ring.len() as u64;
        self.ring[(self.ticks % w) as usize] = (sent_bytes, one_off_bytes.min(sent_bytes));
        self.ticks += 1;
        self.since_change += 1;
        self.window_sent += u64::from(sent_bytes);
        self.window_estimated += estimated_bytes;
        if !self.ticks.is_multiple_of(w) {
            return None;
        }
        if self.window_estimated > 0.0 && self.window_sent > 0 {
            let ratio = self.window_sent as f64 / self.window_estimated;
            let step = (1.0 + 0.5 * (ratio - 1.0)) as f32;
            self.correction = (self.correction * step).clamp(0.25, 4.0);
        }
        let report = WindowReport {
            sent_bytes: self.window_sent,
            estimated_bytes: self.window_estimated,
            correction: self.correction,
        };
        (self.window_sent, self.window_estimated) = (0, 0.0);
        Some(report)
    }

    /// The room for the next refresh period of `period_ticks` ticks under a budget of
    /// `budget_bytes_per_s`.
    pub fn room(&self, budget_bytes_per_s: u32, period_ticks: u32) -> Room {
        let w = self.ring.len() as u64;
        let back = (w.saturating_sub(u64::from(period_ticks)))
            .min(self.since_change)
            .min(self.ticks);
        let (mut all, mut one_off) = (0u64, 0u64);
        for k in 1..=back {
            let (a, o) = self.ring[((self.ticks - k) % w) as usize];
            all += u64::from(a);
            one_off += u64::from(o);
        }
        let b = f64::from(budget_bytes_per_s);
        Room {
            budget_bytes: b,
            window_bytes: b - one_off as f64,
            period_bytes: b * (1.0 + WINDOW_SLACK) - all as f64,
            period_s: f64::from(period_ticks) / w as f64,
            window_s: 1.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn costs() -> Vec<AssetCosts> {
        vec![AssetCosts {
            rate_bytes_per_s: [2400.0, 600.0, 200.0, 60.0],
            keyframe_bytes: [120, 80, 50, 30],
            added_bytes: 40,
            skeleton_bytes: 3000,
        }]
    }

    fn crowd(n: u32) -> Vec<Tracked> {
        (0..n)
            .map(|id| {
                let significance = 40.0 / (1.0 + id as f32 * 0.05);
                let wanted = crate::TierTable::standard().tier_for(significance);
                Tracked {
                    id,
                    asset: 0,
                    significance,
                    wanted,
                    sent: wanted,
                    assigned: wanted,
                }
            })
            .collect()
    }

    fn room(b: f64) -> Room {
        Room {
            budget_bytes: b,
            window_bytes: b,
            period_bytes: b,
            period_s: 0.1,
            window_s: 1.0,
        }
    }

    #[test]
    fn the_least_significant_drop_a_tier_first() {
        let mut t = crowd(400);
        let mut a = Allocator::new();
        let plan = a
            .allocate(&mut t, &costs(), &[true], room(1.0e9), 1.0)
            .unwrap();
        assert_eq!(plan.demotions, 0);
        let full = plan.steady_bytes_per_s;
        let plan = a
            .allocate(&mut t, &costs(), &[true], room(full * 0.7), 1.0)
            .unwrap();
        assert!(plan.steady_bytes_per_s <= full * 0.7);
        assert!(plan.steady_bytes_per_s >= full * 0.7 * 0.8);
        // Monotone: a more significant character never gets a coarser tier than a less
        // significant one that wanted the same.
        for w in t.windows(2) {
            if w[0].wanted == w[1].wanted {
                assert!(w[0].assigned <= w[1].assigned, "{:?}", w);
            }
        }
        assert!(t.iter().all(|c| c.assigned >= c.wanted));
    }

    #[test]
    fn the_nearest_keep_the_full_rate_while_the_budget_pays_for_them() {
        // 400 characters from 40 px down (14 want tier 0, 67 tier 1, the rest tier 2 or 3):
        // 135 kB/s in all, 63.6 kB/s for the nearest 64 at the tiers they want.
        let mut t = crowd(400);
        let mut a = Allocator::new();
        let budget = 66_000.0;
        let plan = a
            .allocate(&mut t, &costs(), &[true], room(budget), 1.0)
            .unwrap();
        assert!(plan.steady_bytes_per_s <= budget);
        for c in &t[..PROTECTED_NEAREST] {
            assert_eq!(
                c.assigned, c.wanted,
                "character {} was turned coarser",
                c.id
            );
        }
        assert!(
            t[PROTECTED_NEAREST..].iter().any(|c| c.assigned > c.wanted),
            "the rest pay for it"
        );
        // Below what the nearest need, they too go coarser, the least significant first.
        let need: f64 = t[..PROTECTED_NEAREST]
            .iter()
            .map(|c| f64::from(costs()[0].rate_bytes_per_s[c.wanted.index()]))
            .sum();
        a.allocate(&mut t, &costs(), &[true], room(need * 0.5), 1.0)
            .unwrap();
        assert!(t[PROTECTED_NEAREST..].iter().all(|c| c.assigned.is_off()));
        assert_eq!(t[0].assigned, t[0].wanted, "the nearest last");
        assert!(t[PROTECTED_NEAREST - 1].assigned > t[PROTECTED_NEAREST - 1].wanted);
    }

    #[test]
    fn a_character_is_turned_coarser_only_within_two_pixels_then_off() {
        let table = crate::TierTable::standard();
        let c = |significance: f32| Tracked {
            id: 0,
            asset: 0,
            significance,
            wanted: table.tier_for(significance),
            sent: Tier::OFF,
            assigned: Tier::OFF,
        };
        let u = uppers(&table);
        // 40 px wants tier 0; tier 1's bound there is 40 / 24 px, tier 2's 40 / 8.
        assert_eq!(limit(&c(40.0), Some(&u)), Tier::new(1).unwrap());
        assert_eq!(limit(&c(12.0), Some(&u)), Tier::new(2).unwrap());
        assert_eq!(limit(&c(3.0), Some(&u)), Tier::COARSEST);
        let from_0: Vec<Tier> = steps(&c(40.0), Tier::FULL, Tier::OFF, limit(&c(40.0), Some(&u)))
            .map(|(_, _, to)| to)
            .collect();
        assert_eq!(
            from_0,
            vec![Tier::new(1).unwrap(), Tier::OFF],
            "tier 1, then off"
        );
        // Without the table's bands every tier is allowed.
        assert_eq!(limit(&c(40.0), None), Tier::COARSEST);
        // Under pressure a demoted character is never shown past the limit.
        let mut t = crowd(400);
        let mut a = Allocator::new();
        a.set_table(&table);
        a.allocate(&mut t, &costs(), &[true], room(20_000.0), 1.0)
            .unwrap();
        for x in &t {
            if !x.assigned.is_off() && x.assigned.index() > 0 {
                let bound_px = x.significance / u[x.assigned.index()];
                assert!(bound_px <= MAX_DEMOTED_PX, "{x:?}: {bound_px} px");
            }
        }
        assert!(t.iter().any(|x| x.assigned > x.wanted), "some were demoted");
    }

    #[test]
    fn a_kept_character_promoted_past_its_limit_can_go_back_to_the_tier_it_had() {
        let table = crate::TierTable::standard();
        // Held at tier 2, grown to 17 px: it wants tier 1, and its limit is tier 1 (tier 2's
        // bound is 17 / 8 px there), so the way down from tier 1 is back to tier 2.
        let mut t = vec![Tracked {
            id: 0,
            asset: 0,
            significance: 17.0,
            wanted: table.tier_for(17.0),
            sent: Tier::new(2).unwrap(),
            assigned: Tier::new(2).unwrap(),
        }];
        assert_eq!(t[0].wanted, Tier::new(1).unwrap());
        let mut a = Allocator::new();
        a.set_table(&table);
        // Room for tier 2's rate (200 B/s), not for tier 1's (600) and its keyframe.
        a.allocate(&mut t, &costs(), &[true], room(300.0), 1.0)
            .unwrap();
        assert_eq!(t[0].assigned, Tier::new(2).unwrap(), "{:?}", t[0]);
    }

    #[test]
    fn ties_are_broken_by_id_and_the_result_is_deterministic() {
        let mut t: Vec<Tracked> = crowd(50)
            .into_iter()
            .map(|mut c| {
                c.significance = 3.0;
                c.wanted = Tier::new(2).unwrap();
                c.sent = c.wanted;
                c
            })
            .collect();
        t.reverse();
        let mut a = Allocator::new();
        a.allocate(&mut t, &costs(), &[true], room(200.0 * 50.0 * 0.5), 1.0)
            .unwrap();
        let first = t.clone();
        a.allocate(&mut t, &costs(), &[true], room(200.0 * 50.0 * 0.5), 1.0)
            .unwrap();
        assert_eq!(first, t);
        // The lower ids went coarser.
        let coarse: Vec<u32> = t
            .iter()
            .filter(|c| c.assigned > c.wanted)
            .map(|c| c.id)
            .collect();
        let fine: Vec<u32> = t
            .iter()
            .filter(|c| c.assigned == c.wanted)
            .map(|c| c.id)
            .collect();
        assert!(
            coarse.iter().max() < fine.iter().min(),
            "{coarse:?} / {fine:?}"
        );
    }

    #[test]
    fn one_off_costs_count_and_a_skeleton_once_per_asset() {
        let mut t = crowd(3);
        for c in &mut t {
            c.sent = Tier::OFF;
        }
        let mut a = Allocator::new();
        let plan = a
            .allocate(&mut t, &costs(), &[false], room(1.0e9), 1.0)
            .unwrap();
        let kf: u32 = t
            .iter()
            .map(|c| costs()[0].keyframe_bytes[c.wanted.index()] + 40)
            .sum();
        assert_eq!(plan.one_off_bytes, f64::from(kf + 3000));
        assert_eq!(plan.changes, 3);
        let plan = a
            .allocate(&mut t, &costs(), &[true], room(1.0e9), 2.0)
            .unwrap();
        assert_eq!(plan.one_off_bytes, f64::from(kf) * 2.0);
        assert!(matches!(
            a.allocate(&mut t, &[], &[], room(1.0), 1.0),
            Err(ViewError::UnknownAsset {
                id: 0,
                asset: 0,
                assets: 0
            })
        ));
    }

    /// The step-by-step greedy the bucketed demotion must equal. First the kept characters
    /// (received, significance above 0) at the tier they have or the coarser one they want:
    /// all their steps sorted by key, taken one at a time until they alone hold the kept
    /// limit. Then every character finer than that at the tier it wants, with the rest at
    /// those tiers: the steps down to where the first pass left each (off for one not kept)
    /// sorted by key, taken one at a time until all hold the sustained limit.
    fn reference(
        tracked: &mut [Tracked],
        costs: &[AssetCosts],
        room: &Room,
        uppers: Option<&[f32; TIER_COUNT]>,
    ) {
        let sent = [true; 2];
        let protect = protect_threshold(tracked, &mut Vec::new());
        let mut tally = Tally {
            costs,
            skeleton_sent: &sent,
            correction: 1.0,
            steady: 0.0,
            one_off: 0.0,
        };
        let greedy = |tracked: &mut [Tracked],
                      tally: &mut Tally<'_>,
                      mut all: Vec<(u32, u32, usize, Tier)>,
                      limit: f64| {
            all.sort_by_key(|s| (s.0, s.1));
            for (_, _, i, to) in all {
                if tally.steady * room.window_s + tally.one_off <= limit {
                    break;
                }
                let c = &mut tracked[i];
                let from = c.assigned;
                tally.steady += tally.steady(c, to) - tally.steady(c, from);
                tally.one_off += tally.one_off(c, to) - tally.one_off(c, from);
                c.assigned = to;
            }
        };
        let mut all = Vec::new();
        for (i, c) in tracked.iter_mut().enumerate() {
            let start = Class::kept_start(c).unwrap_or(Tier::OFF);
            c.assigned = start;
            tally.steady += tally.steady(c, start);
            tally.one_off += tally.one_off(c, start);
            for (k, _, to) in steps(c, start, Tier::OFF, limit(c, uppers)) {
                all.push((step_key(c, k, 0, protect).0, c.id, i, to));
            }
        }
        greedy(tracked, &mut tally, all, room.budget_bytes);
        let mut all = Vec::new();
        for (i, c) in tracked.iter_mut().enumerate() {
            let floor = c.assigned;
            let start = c.wanted.min(floor);
            tally.steady += tally.steady(c, start) - tally.steady(c, floor);
            tally.one_off += tally.one_off(c, start) - tally.one_off(c, floor);
            c.assigned = start;
            for (k, _, to) in steps(c, start, floor, limit(c, uppers)) {
                all.push((step_key(c, k, 0, protect).0, c.id, i, to));
            }
        }
        greedy(tracked, &mut tally, all, room.window_bytes);
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(64))]

        #[test]
        fn bucketed_demotion_equals_the_step_by_step_greedy(
            seed in proptest::prelude::any::<u64>(),
            n in 1usize..400,
            share in 0.0f64..1.2,
            paid in 0.0f64..1.0,
        ) {
            let table = crate::TierTable::standard();
            let mut s = seed;
            let mut next = move || {
                s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                (s >> 40) as f32 / (1u64 << 24) as f32
            };
            let mut t: Vec<Tracked> = (0..n as u32)
                .map(|id| {
                    // Some off screen, some sharing one significance (ties by id).
                    let r = next();
                    let significance = if r < 0.1 { 0.0 } else if r < 0.2 { 5.0 } else { 0.5 + next() * 200.0 };
                    let wanted = if significance == 0.0 { Tier::COARSEST } else { table.tier_for(significance) };
                    let sent = Tier::new((next() * 5.0) as usize).unwrap_or(Tier::OFF);
                    Tracked { id: id * 7 % 1009, asset: (id % 2) as u16, significance, wanted, sent, assigned: wanted }
                })
                .collect();
            let mut costs = costs();
            costs.push(costs[0]);
            let mut want = t.clone();
            let full: f64 = t.iter().map(|c| f64::from(costs[0].rate_bytes_per_s.get(c.wanted.index()).copied().unwrap_or(0.0))).sum();
            let mut r = room(full * share);
            // One-offs sent in the look-back leave new characters less than kept ones.
            r.window_bytes = full * share * (1.0 - paid);
            r.period_bytes = 1.0e12;
            let mut a = Allocator::new();
            let limited = seed % 2 == 0;
            if limited {
                a.set_table(&table);
            }
            a.allocate(&mut t, &costs, &[true, true], r, 1.0).unwrap();
            reference(&mut want, &costs, &r, limited.then(|| uppers(&table)).as_ref());
            proptest::prop_assert_eq!(t, want);
        }
    }

    #[test]
    fn the_accountant_reports_windows_and_corrects_its_estimates() {
        let mut acc = ByteAccountant::new(60);
        let mut report = None;
        for _ in 0..60 {
            report = acc.record(200, 0, 100.0);
        }
        let r = report.unwrap();
        assert_eq!(r.sent_bytes, 12_000);
        assert!((acc.correction() - 1.5).abs() < 1e-6);
        // The look-back: the last 54 ticks, one-offs apart.
        acc.record(1000, 800, 0.0);
        let room = acc.room(50_000, 6);
        assert_eq!(room.period_bytes, 60_000.0 - (53.0 * 200.0 + 1000.0));
        assert_eq!(room.window_bytes, 50_000.0 - 800.0);
        acc.budget_changed();
        assert_eq!(acc.room(50_000, 6).period_bytes, 60_000.0);
    }
}
