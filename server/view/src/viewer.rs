//! One subscriber's side of viewer budgets ([`Viewer`]): its view as updates arrive, its
//! tier state, its allocation and its byte accountant, with the refresh that ties them
//! together. The service holds one per subscriber that sent a view, calls
//! [`Viewer::refresh`] every tick (it acts on the viewer's phase only) and
//! [`Viewer::record_tick`] with what it sent.

use std::time::Duration;

use crate::budget::{Allocator, AssetCosts, ByteAccountant, Plan, WindowReport};
use crate::grid::{Grid, Seen};
use crate::tier::{TierTable, TierTracker, Tracked};
use crate::{Camera, Frustum, View, ViewError, ViewUpdates};

/// One viewer's budget state.
#[derive(Debug, Clone)]
pub struct Viewer {
    /// Which tick of each refresh period this viewer refreshes on.
    phase: u32,
    updates: ViewUpdates,
    tracker: TierTracker,
    allocator: Allocator,
    accountant: ByteAccountant,
    /// The last query's result (kept for its buffer).
    seen: Vec<Seen>,
    /// The last refresh's characters and their assigned tiers.
    tracked: Vec<Tracked>,
    /// Per asset: whether the viewer holds its skeleton.
    skeleton_sent: Vec<bool>,
    plan: Plan,
    /// One-off bytes the last refresh planned, not yet recorded as sent.
    planned_one_off: f64,
}

impl Viewer {
    /// A viewer with no view yet, refreshing on `phase` (spread viewers over the period, e.g.
    /// by subscription number), in a stream of `ticks_per_s` ticks; `now` starts its
    /// view-rate bucket.
    pub fn new(phase: u32, ticks_per_s: u32, now: Duration) -> Self {
        Self {
            phase,
            updates: ViewUpdates::new(now),
            tracker: TierTracker::new(),
            allocator: Allocator::new(),
            accountant: ByteAccountant::new(ticks_per_s),
            seen: Vec::new(),
            tracked: Vec::new(),
            skeleton_sent: Vec::new(),
            plan: Plan::default(),
            planned_one_off: 0.0,
        }
    }

    /// Offers a view update ([`ViewUpdates::offer`]); a new budget resets the accountant's
    /// look-back.
    ///
    /// # Errors
    /// As [`ViewUpdates::offer`]; the view in force stays.
    pub fn offer_view(&mut self, view: View, now: Duration) -> Result<(), ViewError> {
        let before = self.updates.current().map(|v| v.budget_bytes_per_s);
        let after = self.updates.offer(view, now)?.budget_bytes_per_s;
        if before != Some(after) {
            self.accountant.budget_changed();
        }
        Ok(())
    }

    /// Puts in force a view that a [`ViewUpdates`] where it arrived already rate-limited
    /// (the service admits views on the transport's task, as they come, and hands the
    /// accepted ones to the scene); a new budget resets the accountant's look-back.
    ///
    /// # Errors
    /// Any error of [`View::validate`]; the view in force stays.
    pub fn set_view(&mut self, view: View) -> Result<(), ViewError> {
        view.validate()?;
        let before = self.updates.current().map(|v| v.budget_bytes_per_s);
        self.updates.set(view);
        if before != Some(view.budget_bytes_per_s) {
            self.accountant.budget_changed();
        }
        Ok(())
    }

    /// The view in force.
    pub fn view(&self) -> Option<&View> {
        self.updates.current()
    }

    /// The last refresh's characters: each with the tier it had (`sent`) and the tier to
    /// send from now on (`assigned`); off-to-on needs `CharacterAdded` and a keyframe,
    /// a tier change a keyframe of the new chain, on-to-off a removal.
    pub fn tracked(&self) -> &[Tracked] {
        &self.tracked
    }

    /// The last refresh's plan.
    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    /// The byte accountant.
    pub fn accountant(&self) -> &ByteAccountant {
        &self.accountant
    }

    /// The frustum a refresh queries: out to where the largest body shrinks below the off
    /// size.
    pub fn frustum(camera: &Camera, max_radius: f32, table: &TierTable) -> Frustum {
        let k = camera.viewport_height_px as f32 / (2.0 * (camera.vfov_rad * 0.5).tan());
        let far = max_radius * k / table.off_below_px + max_radius;
        Frustum::new(camera, far)
    }

    /// Refreshes tiers and allocation when `tick` is this viewer's (and it has a view);
    /// returns whether it did. `costs` is indexed by the grid bodies' asset index.
    ///
    /// # Errors
    /// [`ViewError::UnknownAsset`] when a body names an asset `costs` lacks.
    pub fn refresh(
        &mut self,
        tick: u64,
        grid: &Grid,
        table: &TierTable,
        costs: &[AssetCosts],
    ) -> Result<bool, ViewError> {
        if !table.refresh_due(tick, self.phase) {
            return Ok(false);
        }
        let Some(view) = self.updates.current().copied() else {
            return Ok(false);
        };
        // Stage 1: the frustum, out to where the largest character is below the off size.
        let frustum = Self::frustum(&view.camera, grid.max_radius(), table);
        // Stage 2: what is in it or near it, from the grid's cells it touches.
        self.seen.clear();
        grid.query(&frustum, table.near_margin_m, &mut self.seen);
        // Stage 3: significance to tiers, with hysteresis.
        self.tracker
            .refresh(&self.seen, &frustum, table, &mut self.tracked);
        // Stage 4: the budget: tiers coarsened until the period fits.
        let room = self
            .accountant
            .room(view.budget_bytes_per_s, u32::from(table.refresh_ticks));
        let correction = self.accountant.correction();
        self.allocator.set_table(table);
        self.plan = self.allocator.allocate(
            &mut self.tracked,
            costs,
            &self.skeleton_sent,
            room,
            correction,
        )?;
        // Stage 5: what the viewer receives from now on.
        self.tracker.commit(&self.tracked);
        self.skeleton_sent.resize(costs.len(), false);
        for t in &self.tracked {
            if !t.assigned.is_off() {
                self.skeleton_sent[usize::from(t.asset)] = true;
            }
        }
        self.planned_one_off = self.plan.one_off_bytes;
        Ok(true)
    }

    /// Records what the service sent this viewer in one tick (`one_off_bytes` of it
    /// keyframes, `CharacterAdded` and skeletons); returns the report of a 1 s window it
    /// closes.
    pub fn record_tick(&mut self, sent_bytes: u32, one_off_bytes: u32) -> Option<WindowReport> {
        let per_tick = self.plan.steady_bytes_per_s / f64::from(self.accountant.window_ticks());
        let estimated = per_tick + std::mem::take(&mut self.planned_one_off);
        self.accountant.record(sent_bytes, one_off_bytes, estimated)
    }

    /// Forgets character `id` (it left the world).
    pub fn forget(&mut self, id: u32) {
        self.tracker.forget(id);
    }
}
