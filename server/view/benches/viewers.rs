//! The per-tick cost of viewer budgets on one core: 10,000 characters over 200 m × 200 m,
//! 1,000 viewers placed in the crowd (1080 px, 60° cameras, 2 Mbit/s budgets), each tick the
//! grid rebuilt and a sixth of the viewers refreshed (frustum query, tiers with hysteresis,
//! allocation: the stages of `Viewer::refresh`, timed apart), every viewer's bytes recorded.
//!
//! ```text
//! CARGO_TARGET_DIR=$HOME/.cache/rigstream-target cargo bench -j 1 -p rigstream-view --bench viewers
//! ```
//!
//! Without `--bench` (as `cargo test --all-targets` runs it) it runs a few ticks only, to
//! show it still runs.

use std::time::{Duration, Instant};

use rigstream_anim::glam::{Quat, Vec3};
use rigstream_view::{
    Allocator, AssetCosts, Body, ByteAccountant, Camera, Grid, Seen, TIER_COUNT, TierTable,
    TierTracker, Tracked, View, Viewer,
};

const CHARACTERS: u32 = 10_000;
const VIEWERS: u32 = 1_000;
const SIDE_M: f32 = 200.0;
const HZ: u32 = 60;
const WARM_TICKS: u64 = 120;
const TICKS: u64 = 600;
/// The ticks of a run without `--bench` (under `cargo test`): warm-up and measured.
const SMOKE_TICKS: (u64, u64) = (6, 6);

/// A small deterministic generator (the bench needs no dependency for it).
struct Lcg(u64);

impl Lcg {
    fn unit(&mut self) -> f32 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 40) as f32 / (1u64 << 24) as f32
    }
}

fn costs(table: &TierTable) -> Vec<AssetCosts> {
    let frame = [40u32, 25, 15, 10];
    let mut rate = [0f32; TIER_COUNT];
    for t in 0..TIER_COUNT {
        rate[t] = (frame[t] * HZ) as f32 / f32::from(table.tiers[t].max_rate_divisor);
    }
    vec![
        AssetCosts {
            rate_bytes_per_s: rate,
            keyframe_bytes: [200, 120, 80, 50],
            added_bytes: 40,
            skeleton_bytes: 3000,
        };
        2
    ]
}

fn percentile(sorted: &[Duration], p: f64) -> f64 {
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i].as_secs_f64() * 1e3
}

/// The crowd and the viewers placed in it.
fn scene(rng: &mut Lcg) -> (Vec<Body>, Vec<Viewer>) {
    let bodies = (0..CHARACTERS)
        .map(|id| Body {
            id,
            asset: (id % 2) as u16,
            centre: Vec3::new(
                (rng.unit() - 0.5) * SIDE_M,
                0.9,
                (rng.unit() - 0.5) * SIDE_M,
            ),
            radius: 0.9,
        })
        .collect();
    let viewers = (0..VIEWERS)
        .map(|i| {
            let mut v = Viewer::new(i, HZ, Duration::ZERO);
            let view = View {
                camera: Camera {
                    position: Vec3::new(
                        (rng.unit() - 0.5) * SIDE_M,
                        1.7,
                        (rng.unit() - 0.5) * SIDE_M,
                    ),
                    orientation: Quat::from_rotation_y(rng.unit() * std::f32::consts::TAU)
                        * Quat::from_rotation_x(-0.1),
                    vfov_rad: 60f32.to_radians(),
                    viewport_height_px: 1080,
                    viewport_width_px: Some(1920),
                },
                budget_bytes_per_s: 250_000,
            };
            v.offer_view(view, Duration::ZERO).expect("a valid view");
            v
        })
        .collect();
    (bodies, viewers)
}

/// What the measured ticks took and what the refreshes found.
#[derive(Default)]
struct Figures {
    ticks: Vec<Duration>,
    builds: Vec<Duration>,
    /// Per tick: frustum queries, tier refreshes, allocations (and commits).
    stages: Vec<[Duration; 3]>,
    refreshed: u64,
    tracked: u64,
    per_tier: [u64; TIER_COUNT],
}

/// One viewer's state, its stages timed apart: the steps of `Viewer::refresh`, in order.
struct Staged {
    phase: u32,
    view: View,
    tracker: TierTracker,
    allocator: Allocator,
    accountant: ByteAccountant,
    seen: Vec<Seen>,
    tracked: Vec<Tracked>,
    skeletons: Vec<bool>,
    steady: f64,
}

impl Staged {
    fn new(phase: u32, viewer: &Viewer) -> Self {
        Self {
            phase,
            view: *viewer.view().expect("a view"),
            tracker: TierTracker::new(),
            allocator: Allocator::new(),
            accountant: ByteAccountant::new(HZ),
            seen: Vec::new(),
            tracked: Vec::new(),
            skeletons: vec![true; 2],
            steady: 0.0,
        }
    }

    /// A refresh (when due), adding each stage's time to `t`.
    fn refresh(
        &mut self,
        tick: u64,
        grid: &Grid,
        table: &TierTable,
        costs: &[AssetCosts],
        t: &mut [Duration; 3],
    ) -> Option<[u32; TIER_COUNT]> {
        if !table.refresh_due(tick, self.phase) {
            return None;
        }
        let t0 = Instant::now();
        let frustum = Viewer::frustum(&self.view.camera, grid.max_radius(), table);
        self.seen.clear();
        grid.query(&frustum, table.near_margin_m, &mut self.seen);
        let t1 = Instant::now();
        self.tracker
            .refresh(&self.seen, &frustum, table, &mut self.tracked);
        let t2 = Instant::now();
        let room = self
            .accountant
            .room(self.view.budget_bytes_per_s, u32::from(table.refresh_ticks));
        self.allocator.set_table(table);
        let plan = self
            .allocator
            .allocate(
                &mut self.tracked,
                costs,
                &self.skeletons,
                room,
                self.accountant.correction(),
            )
            .expect("known assets");
        self.tracker.commit(&self.tracked);
        let t3 = Instant::now();
        self.steady = plan.steady_bytes_per_s;
        for (acc, d) in t.iter_mut().zip([t1 - t0, t2 - t1, t3 - t2]) {
            *acc += d;
        }
        Some(plan.per_tier)
    }
}

/// The ticks: the crowd moves (not timed: the simulation's work), the grid is rebuilt, every
/// viewer is offered the tick (a sixth refresh) and records its bytes.
fn run(
    bodies: &mut [Body],
    viewers: &[Viewer],
    rng: &mut Lcg,
    (warm_ticks, ticks): (u64, u64),
) -> Figures {
    let table = TierTable::standard();
    let costs = costs(&table);
    let mut grid = Grid::new(8.0).expect("a valid cell size");
    let mut staged: Vec<Staged> = viewers
        .iter()
        .enumerate()
        .map(|(i, v)| Staged::new(i as u32, v))
        .collect();
    let mut fig = Figures::default();
    for tick in 0..warm_ticks + ticks {
        for b in bodies.iter_mut() {
            b.centre.x += (rng.unit() - 0.5) * 0.05;
            b.centre.z += (rng.unit() - 0.5) * 0.05;
        }
        let measured = tick >= warm_ticks;
        let t0 = Instant::now();
        grid.rebuild(bodies);
        let t1 = Instant::now();
        let mut stages = [Duration::ZERO; 3];
        for v in &mut staged {
            if let Some(per_tier) = v.refresh(tick, &grid, &table, &costs, &mut stages)
                && measured
            {
                fig.refreshed += 1;
                fig.tracked += v.tracked.len() as u64;
                for (s, n) in fig.per_tier.iter_mut().zip(per_tier) {
                    *s += u64::from(n);
                }
            }
            let sent = (v.steady / f64::from(HZ)) as u32;
            v.accountant.record(sent, 0, f64::from(sent));
        }
        let t2 = Instant::now();
        if measured {
            fig.ticks.push(t2 - t0);
            fig.builds.push(t1 - t0);
            fig.stages.push(stages);
        }
    }
    fig
}

fn main() {
    let mut rng = Lcg(7);
    let (mut bodies, viewers) = scene(&mut rng);
    let lengths = if std::env::args().any(|a| a == "--bench") {
        (WARM_TICKS, TICKS)
    } else {
        SMOKE_TICKS
    };
    let fig = run(&mut bodies, &viewers, &mut rng, lengths);
    let mean = |d: &[Duration]| d.iter().sum::<Duration>().as_secs_f64() * 1e3 / d.len() as f64;
    let mut sorted = fig.ticks.clone();
    sorted.sort_unstable();
    println!(
        "viewer budgets: {CHARACTERS} characters over {SIDE_M} m x {SIDE_M} m, {VIEWERS} viewers \
         (1080 px, 60 deg, 250 kB/s), a sixth refreshed per tick, {} ticks, one core",
        lengths.1
    );
    println!(
        "tick: mean {:.3} ms, p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms",
        mean(&fig.ticks),
        percentile(&sorted, 0.5),
        percentile(&sorted, 0.99),
        percentile(&sorted, 1.0)
    );
    let per = |x: u64| x as f64 / fig.refreshed.max(1) as f64;
    let stage = |k: usize| {
        fig.stages
            .iter()
            .map(|s| s[k])
            .sum::<Duration>()
            .as_secs_f64()
            * 1e6
            / fig.refreshed.max(1) as f64
    };
    println!(
        "  grid build {:.3} ms; per refreshed viewer: frustum query {:.1} us, tiers {:.1} us, \
         allocation {:.1} us",
        mean(&fig.builds),
        stage(0),
        stage(1),
        stage(2)
    );
    println!(
        "  per refresh: {:.0} characters tracked; assigned per tier {:.0} / {:.0} / {:.0} / {:.0}",
        per(fig.tracked),
        per(fig.per_tier[0]),
        per(fig.per_tier[1]),
        per(fig.per_tier[2]),
        per(fig.per_tier[3])
    );
}
