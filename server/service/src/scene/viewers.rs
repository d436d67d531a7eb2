//! Viewer budgets in the scene (`docs/viewer-budgets.md`, "The service's part"): each tick,
//! before membership, the scene rebuilds one [`Grid`] of its characters' bounding spheres
//! and runs every viewer's [`Viewer::refresh`] (each on its own phase of the refresh
//! period); a viewer's members are then the characters it assigned a tier that sends, each
//! on its asset's chain for that tier. After the fan-out each viewer records what it was
//! sent ([`Viewer::record_tick`]).
//!
//! A subscriber becomes a viewer with its first valid view (in `SubscribeRequest.view` or a
//! later `view` message). From then on it is due every tick, and its request's
//! `rate_divisor` and `joints` are the finest a tier may use: a tier's chain key is
//! `(profile, max(request divisor, LodSet::rate_divisor), LodSet::joints ∩ request
//! joints)`, with every joint written as "all" so tier 0 shares the chains of plain
//! subscribers.
//!
//! What a viewer is sent is estimated per asset and tier ([`AssetCosts`]): a first estimate
//! of [`FIRST_DELTA_BYTES_PER_JOINT`] and [`FIRST_KEYFRAME_BYTES_PER_JOINT`] bytes per coded
//! joint, replaced by what the scene's chains measure (a running mean of each tier's frame
//! and keyframe sizes, [`MEASURE_WEIGHT`] per sample); the viewer's accountant corrects the
//! rest from what was really sent. A subscriber gets each skeleton in full once (in the
//! first `CharacterAdded` of its asset), so `skeleton_bytes` is the description's size and
//! `added_bytes` what a `CharacterAdded` measures without it.

use std::collections::{BTreeMap, HashMap};
use std::sync::Arc;
use std::time::Duration;

use prometheus_client::metrics::gauge::Gauge;
use rigstream_codec::ChainKey;
use rigstream_sim::World;
use rigstream_view::{AssetCosts, Body, Grid, JointLod, TIER_COUNT, Tier, TierTable, View, Viewer};

use super::assets::AssetTable;
use super::subscriber::{Filter, Sub};
use crate::metrics::Metrics;

/// The ground grid's cell size in metres (a crowd's spacing is a few metres).
const GRID_CELL_M: f32 = 8.0;

/// The first estimate of a delta's bytes per coded joint, before the chains measure it.
pub(super) const FIRST_DELTA_BYTES_PER_JOINT: f32 = 2.0;

/// The first estimate of a keyframe's bytes per coded joint.
pub(super) const FIRST_KEYFRAME_BYTES_PER_JOINT: f32 = 12.0;

/// Each measured sample's weight in the running mean of a tier's sizes.
pub(super) const MEASURE_WEIGHT: f32 = 0.05;

/// Bytes a character's entry in a frame adds beyond its payload (id, length, tags).
const FRAME_ENTRY_BYTES: f32 = 8.0;

/// The scene's side of viewer budgets: the grid, the tier table and the refresh phases.
#[derive(Debug)]
pub(super) struct ViewStage {
    grid: Grid,
    table: TierTable,
    bodies: Vec<Body>,
    /// The next viewer's refresh phase.
    next_phase: u32,
    /// Per asset index and tier: the measured (or first-estimate) frame and keyframe bytes.
    sizes: HashMap<(u16, usize), Sizes>,
    /// Per asset index: the measured bytes of its `CharacterAdded`.
    added: HashMap<u16, u32>,
}

/// One asset's tier's sizes, as measured.
#[derive(Debug, Clone, Copy)]
struct Sizes {
    frame: f32,
    keyframe: f32,
    /// Samples taken of each.
    frames: u32,
    keyframes: u32,
}

impl Sizes {
    /// Folds a sample into a running mean: the plain mean of the first samples, then
    /// [`MEASURE_WEIGHT`] per sample.
    fn fold(mean: &mut f32, n: &mut u32, sample: f32) {
        *n = n.saturating_add(1);
        let w = (1.0 / *n as f32).max(MEASURE_WEIGHT);
        *mean += w * (sample - *mean);
    }
}

impl Default for ViewStage {
    fn default() -> Self {
        Self {
            grid: Grid::new(GRID_CELL_M).unwrap_or_else(|_| unreachable!("8 m is a size")),
            table: TierTable::standard(),
            bodies: Vec::new(),
            next_phase: 0,
            sizes: HashMap::new(),
            added: HashMap::new(),
        }
    }
}

/// One subscriber's viewer: its budget state, what its request allows, and what it now
/// receives.
#[derive(Debug)]
pub(super) struct ViewerState {
    /// The budget state.
    pub viewer: Viewer,
    /// Its refresh phase.
    phase: u32,
    /// The request's rate divisor: the finest a tier may use.
    finest_rate: u32,
    /// The members the last refresh chose, with their chain key.
    pub desired: BTreeMap<u32, ChainKey>,
    /// Each member's asset index and tier (what measurements are filed under).
    tiers: HashMap<u32, (u16, Tier)>,
    /// The world epoch its tracking belongs to.
    epoch: u64,
    /// Its share of the per-tier gauges, as of its last refresh.
    per_tier: [u32; TIER_COUNT],
    gauges: [Gauge; TIER_COUNT],
}

impl Drop for ViewerState {
    fn drop(&mut self) {
        for (g, n) in self.gauges.iter().zip(self.per_tier) {
            g.dec_by(i64::from(n));
        }
    }
}

/// What a viewer's frame this tick held, as the fan-out counts it.
#[derive(Debug, Default, Clone)]
pub(super) struct Sent {
    /// Bytes queued this tick.
    pub bytes: u32,
    /// Of them, `CharacterAdded` and keyframes.
    pub one_off: u32,
    /// Keyframes sent, by character: (id, payload bytes), for the measurements.
    pub keyframes: Vec<(u32, u32)>,
    /// `CharacterAdded` sent, by character: (id, message bytes).
    pub added: Vec<(u32, u32)>,
}

impl ViewStage {
    /// Takes each subscriber's new views and makes viewers of subscribers with a first
    /// one; then, when any subscriber is a viewer, rebuilds the grid and refreshes every
    /// viewer due at `tick`, setting the members each one wants.
    pub fn refresh(
        &mut self,
        subs: &mut [Sub],
        world: &World,
        epoch: u64,
        assets: &mut AssetTable,
        metrics: &Metrics,
    ) {
        // Stage 1: views from the transports; viewers for subscribers with a first one.
        let mut any = false;
        for s in subs.iter_mut() {
            let view = s.control.take_view().or_else(|| s.options.view.take());
            if let Some(view) = view {
                self.apply_view(s, view, world, epoch, metrics);
            }
            any |= s.viewer.is_some();
        }
        if !any {
            return;
        }
        let tick = world.tick();
        // Stage 2: one grid of every character's bounding sphere.
        self.rebuild_grid(world, assets);
        // Stage 3: each due viewer's refresh, and the members it now wants.
        let hz = world.tick_hz();
        for s in subs.iter_mut() {
            let Some(v) = s.viewer.as_mut() else {
                continue;
            };
            if v.epoch != epoch {
                v.reset(epoch, hz);
            }
            let costs = self.costs(assets, v.finest_rate, hz);
            match v.viewer.refresh(tick, &self.grid, &self.table, &costs) {
                Ok(true) => {
                    v.choose_members(&s.options, world, assets);
                    v.count(metrics);
                }
                Ok(false) => {}
                Err(e) => tracing::error!("viewer refresh: {e}"),
            }
        }
    }

    /// Puts `view` in force for `s`, making it a viewer on its first one.
    fn apply_view(&mut self, s: &mut Sub, view: View, world: &World, epoch: u64, m: &Metrics) {
        let v = s.viewer.get_or_insert_with(|| {
            let phase = self.next_phase;
            self.next_phase = self.next_phase.wrapping_add(1);
            let finest_rate = s.options.rate;
            s.options.rate = 1;
            ViewerState {
                viewer: Viewer::new(phase, world.tick_hz(), Duration::ZERO),
                phase,
                finest_rate,
                desired: BTreeMap::new(),
                tiers: HashMap::new(),
                epoch,
                per_tier: [0; TIER_COUNT],
                gauges: std::array::from_fn(|t| m.viewer_characters_in(t)),
            }
        });
        if let Err(e) = v.viewer.set_view(view) {
            // Views are checked where they arrive; this would be a bug.
            tracing::error!("a checked view was refused: {e}");
        }
    }

    /// Every character with a library asset as a sphere: the asset's bounding sphere
    /// ([`ViewAsset::sphere`]) placed and scaled by the character's world transform.
    fn rebuild_grid(&mut self, world: &World, assets: &mut AssetTable) {
        self.bodies.clear();
        for c in world.characters() {
            let Some((index, va)) = assets.lod(&c.asset, world.tick_hz(), &self.table) else {
                continue;
            };
            let (centre, radius) = va.sphere;
            let w = &c.world;
            self.bodies.push(Body {
                id: c.id,
                asset: index,
                centre: w.translation + w.rotation * (w.scale * centre),
                radius: radius * w.scale.abs().max_element(),
            });
        }
        self.grid.rebuild(&self.bodies);
    }

    /// What each asset's characters cost a viewer whose finest rate is `finest_rate`, from
    /// the measured sizes (first estimates until measured).
    fn costs(&self, assets: &AssetTable, finest_rate: u32, hz: u32) -> Vec<AssetCosts> {
        (0..assets.len())
            .map(|i| {
                let i = i as u16;
                let Some(va) = assets.view_asset(i) else {
                    return zero_costs();
                };
                let mut c = AssetCosts {
                    rate_bytes_per_s: [0.0; TIER_COUNT],
                    keyframe_bytes: [0; TIER_COUNT],
                    added_bytes: self.added.get(&i).copied().unwrap_or(va.added_bytes),
                    skeleton_bytes: va.skeleton_bytes,
                };
                for t in 0..TIER_COUNT {
                    let set = &va.lod.sets[t];
                    let sizes = self.sizes(i, t, set.joints.len());
                    let divisor = u32::from(set.rate_divisor).max(finest_rate);
                    c.rate_bytes_per_s[t] = sizes.frame * hz as f32 / divisor as f32;
                    c.keyframe_bytes[t] = sizes.keyframe as u32;
                }
                c
            })
            .collect()
    }

    fn sizes(&self, asset: u16, tier: usize, joints: usize) -> Sizes {
        self.sizes
            .get(&(asset, tier))
            .copied()
            .unwrap_or_else(|| first_sizes(joints))
    }

    /// The entry of `asset`'s `tier` sizes, first estimates until measured.
    fn sizes_mut(&mut self, assets: &AssetTable, asset: u16, tier: Tier) -> &mut Sizes {
        let joints = assets
            .view_asset(asset)
            .map_or(0, |va| va.lod.sets[tier.index()].joints.len());
        self.sizes
            .entry((asset, tier.index()))
            .or_insert_with(|| first_sizes(joints))
    }

    /// After the fan-out: each viewer records what it was sent this tick, and the sizes of
    /// its members' frames and keyframes of `tick` refine the estimates.
    pub fn record(
        &mut self,
        subs: &mut [Sub],
        chains: &super::membership::ChainTable,
        assets: &AssetTable,
        tick: u64,
        metrics: &Metrics,
    ) {
        for s in subs.iter_mut() {
            let sent = std::mem::take(&mut s.state.sent);
            let Some(v) = s.viewer.as_mut() else {
                continue;
            };
            if let Some(w) = v.viewer.record_tick(sent.bytes, sent.one_off)
                && let Some(view) = v.viewer.view()
            {
                let budget = f64::from(view.budget_bytes_per_s);
                metrics
                    .viewer_window_ratio
                    .observe(w.sent_bytes as f64 / budget);
            }
            for &(id, bytes) in &sent.keyframes {
                if let Some(&(asset, tier)) = v.tiers.get(&id) {
                    let e = self.sizes_mut(assets, asset, tier);
                    Sizes::fold(
                        &mut e.keyframe,
                        &mut e.keyframes,
                        bytes as f32 + FRAME_ENTRY_BYTES,
                    );
                }
            }
            for &(id, bytes) in &sent.added {
                if let Some(&(asset, _)) = v.tiers.get(&id) {
                    self.added.insert(asset, bytes);
                }
            }
            // Every member's delta of this tick.
            for (&id, key) in &s.state.members {
                let Some(&(asset, tier)) = v.tiers.get(&id) else {
                    continue;
                };
                if s.state.fresh.contains(&id) {
                    continue;
                }
                let Some((t, payload)) = chains.get(id).and_then(|c| c.get(key)?.latest()) else {
                    continue;
                };
                if t != tick {
                    continue;
                }
                let e = self.sizes_mut(assets, asset, tier);
                Sizes::fold(
                    &mut e.frame,
                    &mut e.frames,
                    payload.len() as f32 + FRAME_ENTRY_BYTES,
                );
            }
        }
    }
}

/// The first estimate of a tier's sizes with `joints` coded joints.
fn first_sizes(joints: usize) -> Sizes {
    Sizes {
        frame: joints as f32 * FIRST_DELTA_BYTES_PER_JOINT + FRAME_ENTRY_BYTES,
        keyframe: joints as f32 * FIRST_KEYFRAME_BYTES_PER_JOINT + FRAME_ENTRY_BYTES,
        frames: 0,
        keyframes: 0,
    }
}

fn zero_costs() -> AssetCosts {
    AssetCosts {
        rate_bytes_per_s: [0.0; TIER_COUNT],
        keyframe_bytes: [0; TIER_COUNT],
        added_bytes: 0,
        skeleton_bytes: 0,
    }
}

impl ViewerState {
    /// A new world epoch: the tracking starts over (every member was removed with the old
    /// world), with the view in force.
    fn reset(&mut self, epoch: u64, hz: u32) {
        let view = self.viewer.view().copied();
        self.viewer = Viewer::new(self.phase, hz, Duration::ZERO);
        if let Some(view) = view {
            let _ = self.viewer.set_view(view);
        }
        self.epoch = epoch;
        self.tiers.clear();
        self.desired.clear();
    }

    /// The members the last refresh chose: every tracked character with a tier that sends,
    /// within the subscription's interest, on its asset's chain for that tier.
    fn choose_members(
        &mut self,
        options: &super::subscriber::SubOptions,
        world: &World,
        assets: &AssetTable,
    ) {
        self.desired.clear();
        self.tiers.clear();
        for t in self.viewer.tracked() {
            if t.assigned.is_off() {
                continue;
            }
            let Some(c) = world.character(t.id) else {
                continue;
            };
            let inside = match &options.filter {
                Filter::All => true,
                Filter::Ids(ids) => ids.contains(&t.id),
                Filter::Sphere(centre, r) => c.world.translation.distance(*centre) <= *r,
            };
            if !inside {
                continue;
            }
            let Some(va) = assets.view_asset(t.asset) else {
                continue;
            };
            let key = va.chain_key(options, &c.asset, self.finest_rate, t.assigned);
            self.desired.insert(t.id, key);
            self.tiers.insert(t.id, (t.asset, t.assigned));
        }
    }

    /// The refresh's plan into the metrics.
    fn count(&mut self, metrics: &Metrics) {
        let plan = self.viewer.plan();
        for ((g, old), new) in self
            .gauges
            .iter()
            .zip(&mut self.per_tier)
            .zip(plan.per_tier)
        {
            g.inc_by(i64::from(new) - i64::from(*old));
            *old = new;
        }
        metrics.viewer_tier_changes.inc_by(u64::from(plan.changes));
    }
}

/// An asset's viewer-budget side, built once per asset: its levels of detail and the size
/// of its `CharacterAdded`.
#[derive(Debug)]
pub(super) struct ViewAsset {
    /// The levels of detail per tier.
    pub lod: JointLod,
    /// The bounding sphere `(centre, radius)` in model metres that sizes a character of this
    /// asset on screen: its meshes at the rest pose, else its joints, at least
    /// `MIN_SPHERE_RADIUS_M`.
    pub sphere: (rigstream_anim::glam::Vec3, f32),
    /// Joints in the skeleton.
    pub joint_count: usize,
    /// Bytes of a `CharacterAdded` of this asset without the skeleton: a first estimate.
    pub added_bytes: u32,
    /// Bytes of the asset's skeleton description, sent once per subscriber.
    pub skeleton_bytes: u32,
}

impl ViewAsset {
    /// The chain a character of this asset is streamed on in `tier` for a subscription
    /// with `options` (see the module docs).
    pub fn chain_key(
        &self,
        options: &super::subscriber::SubOptions,
        asset: &rigstream_sim::CharacterAsset,
        finest_rate: u32,
        tier: Tier,
    ) -> ChainKey {
        let set = &self.lod.sets[tier.index().min(TIER_COUNT - 1)];
        let allowed = options.chain_key(asset).joints;
        let mut joints: Vec<u16> = set.joints.clone();
        if let Some(allowed) = &allowed {
            joints.retain(|j| allowed.binary_search(j).is_ok());
        }
        let joints = (joints.len() != self.joint_count || allowed.is_some())
            .then(|| Arc::<[u16]>::from(joints));
        ChainKey {
            profile: options.profile,
            rate_divisor: u32::from(set.rate_divisor).max(finest_rate),
            joints,
        }
    }
}
