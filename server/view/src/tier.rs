//! The shared detail tiers ([`TierTable`]): significance (a character's radius on screen in
//! pixels) picks a [`Tier`], and a tier gives a rate divisor, a joint level of detail and an
//! error bound of at most one pixel. Tiers are few and the same for every viewer, so viewers
//! that see a character in the same tier share its chain.
//!
//! Tiers are refreshed per viewer every [`TierTable::refresh_ticks`] ticks, staggered by the
//! viewer's phase, with hysteresis ([`TierTracker`]): a character that grows moves up a tier
//! at once; one that shrinks moves down only after it stays below
//! [`TierTable::down_ratio`] × its tier's lower bound for [`TierTable::down_refreshes`]
//! refreshes in a row. The same rule takes a character that leaves the frustum (and its
//! margin) to off, so off-screen characters cost nothing after [`TierTable::grace_ticks`].

use crate::grid::Seen;
use crate::{Frustum, ViewError, Visibility};

/// The number of tiers that send anything (tier 0 the finest); [`Tier::OFF`] comes after.
pub const TIER_COUNT: usize = 4;

/// The rate divisors a tier may use: the divisors of the standard refresh period (6 ticks),
/// so every chain sends a whole number of frames per refresh period and a period's bytes are
/// the same whatever its phase.
pub const RATE_DIVISORS: [u8; 4] = [1, 2, 3, 6];

/// A detail tier: `0..TIER_COUNT` (0 finest), or [`Tier::OFF`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Tier(u8);

impl Tier {
    /// Every joint at the full rate.
    pub const FULL: Tier = Tier(0);
    /// The coarsest tier that sends: what characters near the frustum get.
    pub const COARSEST: Tier = Tier(TIER_COUNT as u8 - 1);
    /// Nothing sent.
    pub const OFF: Tier = Tier(TIER_COUNT as u8);

    /// Tier `index`, or `None` past [`Tier::OFF`].
    pub fn new(index: usize) -> Option<Tier> {
        (index <= TIER_COUNT).then_some(Tier(index as u8))
    }

    /// The tier's index (`TIER_COUNT` for off).
    #[inline]
    pub fn index(self) -> usize {
        usize::from(self.0)
    }

    /// Whether nothing is sent.
    #[inline]
    pub fn is_off(self) -> bool {
        self == Tier::OFF
    }

    /// One tier coarser (off stays off).
    #[inline]
    pub fn coarser(self) -> Tier {
        Tier((self.0 + 1).min(Tier::OFF.0))
    }
}

/// One tier's entry in the table.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TierSpec {
    /// The smallest significance (radius on screen, px) the tier takes; the next finer
    /// tier's `min_px` is its upper bound.
    pub min_px: f32,
    /// The slowest rate it may send at (one of [`RATE_DIVISORS`]); a character's motion may
    /// ask for faster (`crate::JointLod`).
    pub max_rate_divisor: u8,
}

/// The shared tier table and the refresh and hysteresis rules.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TierTable {
    /// Finest first, `min_px` falling.
    pub tiers: [TierSpec; TIER_COUNT],
    /// Characters in the frustum smaller than this (radius, px) get nothing.
    pub off_below_px: f32,
    /// Characters outside the frustum but within this many metres of it get the coarsest
    /// tier, so turning round finds them already streaming.
    pub near_margin_m: f32,
    /// A character moves down only once its significance is below this fraction of its
    /// tier's `min_px`.
    pub down_ratio: f32,
    /// ... for this many refreshes in a row.
    pub down_refreshes: u8,
    /// Ticks between a viewer's tier refreshes.
    pub refresh_ticks: u8,
}

impl TierTable {
    /// The standard table. Radii on screen for a 1080 px, 60° camera (935 px per metre at
    /// 1 m) and a 0.9 m character sphere (a standing human):
    ///
    /// | tier | radius on screen | human at | max divisor (at 60 Hz) | error bound |
    /// |---|---|---|---|---|
    /// | 0 | ≥ 24 px | ≤ 35 m | 1 (60 Hz) | the codec profile's |
    /// | 1 | 8–24 px | 35–105 m | 2 (30 Hz) | r / 24 (37 mm) |
    /// | 2 | 2–8 px | 105–420 m | 3 (20 Hz) | r / 8 (11 cm) |
    /// | 3 | 0.5–2 px, or within 3 m of the frustum | 420–1680 m | 6 (10 Hz) | r / 2 (45 cm) |
    /// | off | < 0.5 px, or farther out | | | |
    ///
    /// Refresh every 6 ticks (100 ms at 60 Hz); down after 2 refreshes below 0.8 × the
    /// tier's lower bound (grace 12 ticks, 200 ms).
    pub fn standard() -> Self {
        Self {
            tiers: [
                TierSpec {
                    min_px: 24.0,
                    max_rate_divisor: 1,
                },
                TierSpec {
                    min_px: 8.0,
                    max_rate_divisor: 2,
                },
                TierSpec {
                    min_px: 2.0,
                    max_rate_divisor: 3,
                },
                TierSpec {
                    min_px: 0.5,
                    max_rate_divisor: 6,
                },
            ],
            off_below_px: 0.5,
            near_margin_m: 3.0,
            down_ratio: 0.8,
            down_refreshes: 2,
            refresh_ticks: 6,
        }
    }

    /// Checks the table: `min_px` finite, positive and falling; the off threshold at most
    /// the coarsest tier's; divisors from [`RATE_DIVISORS`] dividing `refresh_ticks` and not
    /// falling; a down ratio in (0, 1]; at least one refresh.
    ///
    /// # Errors
    /// [`ViewError::BadSetting`] naming the first bad field.
    pub fn validate(&self) -> Result<(), ViewError> {
        let bad = |field: String, why: &str| {
            Err(ViewError::BadSetting {
                field,
                why: why.to_string(),
            })
        };
        let mut prev_px = f32::INFINITY;
        let mut prev_div = 1;
        for (i, t) in self.tiers.iter().enumerate() {
            if !(t.min_px.is_finite() && t.min_px > 0.0 && t.min_px < prev_px) {
                return bad(
                    format!("tiers[{i}].min_px"),
                    "use finite pixels above 0, smaller than the finer tier's",
                );
            }
            let d = t.max_rate_divisor;
            if !RATE_DIVISORS.contains(&d) || d < prev_div || !self.refresh_ticks.is_multiple_of(d)
            {
                return bad(
                    format!("tiers[{i}].max_rate_divisor"),
                    "use 1, 2, 3 or 6, not below the finer tier's, dividing refresh_ticks",
                );
            }
            (prev_px, prev_div) = (t.min_px, d);
        }
        if !(self.off_below_px > 0.0 && self.off_below_px <= prev_px) {
            return bad(
                "off_below_px".into(),
                "use pixels above 0, at most the coarsest tier's min_px",
            );
        }
        if !(self.near_margin_m.is_finite() && self.near_margin_m >= 0.0) {
            return bad("near_margin_m".into(), "use finite metres, 0 or more");
        }
        if !(self.down_ratio > 0.0 && self.down_ratio <= 1.0) {
            return bad("down_ratio".into(), "use a fraction in (0, 1], e.g. 0.8");
        }
        if self.down_refreshes == 0 || self.refresh_ticks == 0 {
            return bad(
                "down_refreshes / refresh_ticks".into(),
                "use at least 1 of each",
            );
        }
        Ok(())
    }

    /// The tier significance `px` falls in, without hysteresis.
    #[inline]
    pub fn tier_for(&self, px: f32) -> Tier {
        if px.is_nan() || px < self.off_below_px {
            return Tier::OFF;
        }
        let i = self
            .tiers
            .iter()
            .position(|t| px >= t.min_px)
            .unwrap_or(TIER_COUNT - 1);
        Tier(i as u8)
    }

    /// A tier's upper significance bound (the finer tier's `min_px`); `None` for tier 0 and
    /// off.
    pub fn upper_px(&self, tier: Tier) -> Option<f32> {
        let i = tier.index();
        (1..TIER_COUNT)
            .contains(&i)
            .then(|| self.tiers[i - 1].min_px)
    }

    /// The error bound in metres a character of sphere radius `radius_m` is held to in
    /// `tier`: one pixel at the tier's nearest distance, `radius_m / upper_px`, so it is at
    /// most one pixel anywhere in the tier. `None` for tier 0 (held to the codec profile's
    /// own bound) and off.
    pub fn error_bound_m(&self, tier: Tier, radius_m: f32) -> Option<f32> {
        self.upper_px(tier).map(|px| radius_m / px)
    }

    /// The slowest rate divisor `tier` may use (1 for off).
    pub fn max_rate_divisor(&self, tier: Tier) -> u8 {
        self.tiers
            .get(tier.index())
            .map_or(1, |t| t.max_rate_divisor)
    }

    /// Ticks an off-screen character keeps streaming before it goes off.
    pub fn grace_ticks(&self) -> u32 {
        u32::from(self.down_refreshes) * u32::from(self.refresh_ticks)
    }

    /// Whether a viewer of phase `phase` refreshes its tiers at `tick` (viewers are spread
    /// over the ticks of a period by their phase, so each tick refreshes a share of them).
    #[inline]
    pub fn refresh_due(&self, tick: u64, phase: u32) -> bool {
        let period = u64::from(self.refresh_ticks.max(1));
        tick % period == u64::from(phase) % period
    }

    /// The tier a query result asks for, and its significance (0 for characters only near
    /// the frustum).
    #[inline]
    pub fn target(&self, seen: &Seen, frustum: &Frustum) -> (Tier, f32) {
        match seen.visibility {
            Visibility::Inside => {
                let px = frustum.projected_radius_px(seen.radius, seen.distance);
                (self.tier_for(px), px)
            }
            Visibility::Near => (Tier::COARSEST, 0.0),
            Visibility::Outside => (Tier::OFF, 0.0),
        }
    }
}

/// One character's tier state for one viewer: 4 bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Slot {
    /// The tier significance asks for, after hysteresis.
    wanted: Tier,
    /// The tier the viewer receives (the budget's choice, never finer than `wanted`).
    sent: Tier,
    /// Refreshes in a row the character has been below its tier's down threshold.
    pending: u8,
    /// Bit 0: listed in [`TierTracker::listed`]; bit 1: seen in this refresh.
    flags: u8,
}

const LISTED: u8 = 1;
const SEEN: u8 = 2;

impl Slot {
    const EMPTY: Slot = Slot {
        wanted: Tier::OFF,
        sent: Tier::OFF,
        pending: 0,
        flags: 0,
    };

    /// The hysteresis step for a refresh that asks for `target` at significance `px`.
    fn step(&mut self, target: Tier, px: f32, table: &TierTable) {
        if target <= self.wanted {
            // Grown (or the same): up at once.
            self.wanted = target;
            self.pending = 0;
            return;
        }
        let floor = table
            .tiers
            .get(self.wanted.index())
            .map_or(0.0, |t| t.min_px);
        if px < floor * table.down_ratio {
            self.pending += 1;
            if self.pending >= table.down_refreshes {
                self.wanted = target;
                self.pending = 0;
            }
        } else {
            self.pending = 0;
        }
    }
}

/// A character a viewer tracks, as a refresh leaves it for the budget.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tracked {
    /// The character.
    pub id: u32,
    /// Its asset index.
    pub asset: u16,
    /// Its radius on screen in pixels (0 when outside the frustum).
    pub significance: f32,
    /// The tier significance asks for, after hysteresis.
    pub wanted: Tier,
    /// The tier the viewer receives now.
    pub sent: Tier,
    /// The tier to send from now on: the budget writes it ([`crate::Allocator`]), never finer
    /// than `wanted`; a refresh sets it to `wanted`.
    pub assigned: Tier,
}

/// One viewer's tier state for every character it tracks. Slots are held by character id
/// (4 bytes per id the world has issued, so no hashing on the refresh path); the work of a
/// refresh is proportional to the characters the query found plus those still tracked.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TierTracker {
    /// By character id.
    slots: Vec<Slot>,
    /// The ids (and assets) with a tier other than off, wanted or sent.
    listed: Vec<(u32, u16)>,
}

impl TierTracker {
    /// Tracks nothing.
    pub fn new() -> Self {
        Self::default()
    }

    /// The tier the viewer receives for character `id`.
    pub fn sent(&self, id: u32) -> Tier {
        self.slots.get(id as usize).map_or(Tier::OFF, |s| s.sent)
    }

    /// The number of characters tracked (wanted or sent in some tier).
    pub fn tracked_len(&self) -> usize {
        self.listed.len()
    }

    /// One refresh: every character in `seen` (a query with `frustum`) steps its hysteresis
    /// towards the tier its significance asks for, every tracked character the query did not
    /// find steps towards off; `out` gets every character with a tier other than off, wanted
    /// or sent, with `assigned = wanted`.
    pub fn refresh(
        &mut self,
        seen: &[Seen],
        frustum: &Frustum,
        table: &TierTable,
        out: &mut Vec<Tracked>,
    ) {
        out.clear();
        for s in seen {
            let (target, px) = table.target(s, frustum);
            let i = s.id as usize;
            if i >= self.slots.len() {
                self.slots.resize(i + 1, Slot::EMPTY);
            }
            let slot = &mut self.slots[i];
            if slot.flags & SEEN != 0 {
                continue;
            }
            slot.step(target, px, table);
            if slot.wanted.is_off() && slot.sent.is_off() && slot.flags & LISTED == 0 {
                continue;
            }
            if slot.flags & LISTED == 0 {
                self.listed.push((s.id, s.asset));
            }
            slot.flags |= LISTED | SEEN;
            out.push(Tracked {
                id: s.id,
                asset: s.asset,
                significance: px,
                wanted: slot.wanted,
                sent: slot.sent,
                assigned: slot.wanted,
            });
        }
        let slots = &mut self.slots;
        self.listed.retain(|&(id, asset)| {
            let slot = &mut slots[id as usize];
            if slot.flags & SEEN != 0 {
                slot.flags &= !SEEN;
                return true;
            }
            slot.step(Tier::OFF, 0.0, table);
            if slot.wanted.is_off() && slot.sent.is_off() {
                slot.flags = 0;
                return false;
            }
            out.push(Tracked {
                id,
                asset,
                significance: 0.0,
                wanted: slot.wanted,
                sent: slot.sent,
                assigned: slot.wanted,
            });
            true
        });
    }

    /// Records what the viewer receives from now on (`assigned` of each entry a refresh
    /// returned); a character both wanted and sent off is dropped at the next refresh.
    pub fn commit(&mut self, tracked: &[Tracked]) {
        for t in tracked {
            if let Some(slot) = self.slots.get_mut(t.id as usize) {
                slot.sent = t.assigned;
            }
        }
    }

    /// Forgets character `id` (it left the world): its slot is cleared and it is no longer
    /// tracked.
    pub fn forget(&mut self, id: u32) {
        if let Some(slot) = self.slots.get_mut(id as usize) {
            *slot = Slot::EMPTY;
            self.listed.retain(|&(i, _)| i != id);
        }
    }
}

#[cfg(test)]
mod tests {
    use rigstream_anim::glam::{Quat, Vec3};

    use super::*;
    use crate::Camera;

    fn frustum() -> Frustum {
        Frustum::new(
            &Camera {
                position: Vec3::ZERO,
                orientation: Quat::IDENTITY,
                vfov_rad: 60f32.to_radians(),
                viewport_height_px: 1080,
                viewport_width_px: None,
            },
            2000.0,
        )
    }

    /// A character straight ahead whose radius on screen is `px`.
    fn seen_at_px(f: &Frustum, px: f32) -> Seen {
        Seen {
            id: 5,
            asset: 0,
            distance: f.distance_for_px(0.9, px),
            radius: 0.9,
            visibility: Visibility::Inside,
        }
    }

    #[test]
    fn the_standard_table_is_valid_and_maps_sizes_to_tiers() {
        let t = TierTable::standard();
        t.validate().unwrap();
        assert_eq!(t.tier_for(100.0), Tier::FULL);
        assert_eq!(t.tier_for(24.0), Tier(0));
        assert_eq!(t.tier_for(23.9), Tier(1));
        assert_eq!(t.tier_for(3.0), Tier(2));
        assert_eq!(t.tier_for(0.5), Tier::COARSEST);
        assert_eq!(t.tier_for(0.49), Tier::OFF);
        assert_eq!(t.tier_for(f32::NAN), Tier::OFF);
        assert_eq!(t.error_bound_m(Tier(1), 0.9), Some(0.9 / 24.0));
        assert_eq!(t.error_bound_m(Tier::FULL, 0.9), None);
        assert_eq!(t.grace_ticks(), 12);
    }

    #[test]
    fn every_tier_bound_is_at_most_one_pixel_anywhere_in_the_tier() {
        let t = TierTable::standard();
        let f = frustum();
        for px in [0.5f32, 1.0, 1.99, 2.0, 5.0, 7.9, 8.0, 12.0, 23.9] {
            let tier = t.tier_for(px);
            let d = f.distance_for_px(0.9, px);
            let bound = t.error_bound_m(tier, 0.9).unwrap();
            assert!(bound <= f.metres_per_px(d) * 1.0001, "{px} px: {bound} m");
        }
    }

    #[test]
    fn bad_tables_are_refused_naming_the_field() {
        let mut t = TierTable::standard();
        t.tiers[2].min_px = 9.0;
        assert!(
            t.validate()
                .unwrap_err()
                .to_string()
                .starts_with("tiers[2].min_px")
        );
        let mut t = TierTable::standard();
        t.tiers[1].max_rate_divisor = 4;
        assert!(
            t.validate()
                .unwrap_err()
                .to_string()
                .starts_with("tiers[1].max_rate_divisor")
        );
        let mut t = TierTable::standard();
        t.down_ratio = 0.0;
        assert!(
            t.validate()
                .unwrap_err()
                .to_string()
                .starts_with("down_ratio")
        );
    }

    #[test]
    fn a_character_grows_up_at_once_and_shrinks_down_after_k_refreshes() {
        let t = TierTable::standard();
        let f = frustum();
        let mut tr = TierTracker::new();
        let mut out = Vec::new();
        tr.refresh(&[seen_at_px(&f, 30.0)], &f, &t, &mut out);
        assert_eq!(out[0].wanted, Tier::FULL);
        tr.commit(&out);
        // Shrunk to 10 px (below 0.8 × 24): one refresh pending, down on the second.
        tr.refresh(&[seen_at_px(&f, 10.0)], &f, &t, &mut out);
        assert_eq!(out[0].wanted, Tier::FULL);
        tr.refresh(&[seen_at_px(&f, 10.0)], &f, &t, &mut out);
        assert_eq!(out[0].wanted, Tier(1));
        // Grown again: up at once.
        tr.refresh(&[seen_at_px(&f, 25.0)], &f, &t, &mut out);
        assert_eq!(out[0].wanted, Tier::FULL);
    }

    #[test]
    fn hysteresis_does_not_flap_on_a_character_oscillating_around_a_boundary() {
        let t = TierTable::standard();
        let f = frustum();
        let mut tr = TierTracker::new();
        let mut out = Vec::new();
        let mut changes = 0;
        let mut last = None;
        // ±15 % around the 24 px boundary, every refresh, for 200 refreshes.
        for k in 0..200 {
            let px = if k % 2 == 0 { 24.0 * 1.15 } else { 24.0 * 0.85 };
            tr.refresh(&[seen_at_px(&f, px)], &f, &t, &mut out);
            tr.commit(&out);
            if last.is_some_and(|l| l != out[0].wanted) {
                changes += 1;
            }
            last = Some(out[0].wanted);
        }
        assert_eq!(changes, 0, "stays in tier 0");
        // Slower oscillation that dips below the margin for one refresh at a time: still
        // no change (k = 2 refreshes in a row are needed).
        for k in 0..200 {
            let px = if k % 2 == 0 { 26.0 } else { 18.0 };
            tr.refresh(&[seen_at_px(&f, px)], &f, &t, &mut out);
            assert_eq!(out[0].wanted, Tier::FULL);
        }
        // Once down, it stays down while it oscillates below the upper bound.
        for _ in 0..2 {
            tr.refresh(&[seen_at_px(&f, 18.0)], &f, &t, &mut out);
        }
        assert_eq!(out[0].wanted, Tier(1));
        for k in 0..200 {
            let px = if k % 2 == 0 { 23.0 } else { 19.5 };
            tr.refresh(&[seen_at_px(&f, px)], &f, &t, &mut out);
            assert_eq!(out[0].wanted, Tier(1));
        }
    }

    #[test]
    fn an_off_screen_character_goes_off_after_the_grace() {
        let t = TierTable::standard();
        let f = frustum();
        let mut tr = TierTracker::new();
        let mut out = Vec::new();
        tr.refresh(&[seen_at_px(&f, 30.0)], &f, &t, &mut out);
        tr.commit(&out);
        assert_eq!(tr.tracked_len(), 1);
        // Gone from the query: still tracked through the grace, then off and dropped.
        tr.refresh(&[], &f, &t, &mut out);
        assert_eq!(out[0].wanted, Tier::FULL);
        tr.commit(&out);
        tr.refresh(&[], &f, &t, &mut out);
        assert_eq!(out[0].wanted, Tier::OFF);
        assert_eq!(out[0].sent, Tier::FULL);
        tr.commit(&out);
        assert_eq!(tr.sent(5), Tier::OFF);
        tr.refresh(&[], &f, &t, &mut out);
        assert!(out.is_empty());
        assert_eq!(tr.tracked_len(), 0);
    }

    #[test]
    fn near_frustum_characters_get_the_coarsest_tier_and_tiny_ones_nothing() {
        let t = TierTable::standard();
        let f = frustum();
        let mut near = seen_at_px(&f, 30.0);
        near.visibility = Visibility::Near;
        assert_eq!(t.target(&near, &f), (Tier::COARSEST, 0.0));
        let tiny = seen_at_px(&f, 0.3);
        assert_eq!(t.target(&tiny, &f).0, Tier::OFF);
        let mut tr = TierTracker::new();
        let mut out = Vec::new();
        tr.refresh(&[tiny], &f, &t, &mut out);
        assert!(out.is_empty());
        assert_eq!(tr.tracked_len(), 0);
        assert!(t.refresh_due(12, 0) && t.refresh_due(13, 7) && !t.refresh_due(13, 0));
    }
}
