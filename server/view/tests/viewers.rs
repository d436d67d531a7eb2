//! Viewers in a crowd, simulated tick by tick with exact byte costs (each chain's frames a
//! fixed size at its tier's rate, keyframes, `CharacterAdded` and skeletons as the cost table
//! says): budgets are met in every 1 s window, mostly used while demand exceeds them, a
//! halved budget is met from the first refresh after the change, a viewer that turns round
//! gets the characters it now faces at once, and off-screen characters cost nothing after
//! the grace.

use std::time::Duration;

use rigstream_anim::glam::{Quat, Vec3};
use rigstream_view::{
    AssetCosts, Body, Camera, Grid, TIER_COUNT, Tier, TierTable, View, Viewer, Visibility,
};

const HZ: u32 = 60;
/// Frame bytes per tier; with the standard table's divisors (1, 2, 3, 6) the rates follow.
const FRAME: [u32; TIER_COUNT] = [40, 25, 15, 10];
const BUDGET: u32 = 250_000;

fn costs(table: &TierTable) -> Vec<AssetCosts> {
    let mut rate = [0f32; TIER_COUNT];
    for t in 0..TIER_COUNT {
        let d = table.tiers[t].max_rate_divisor;
        rate[t] = (FRAME[t] * HZ) as f32 / f32::from(d);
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

fn crowd(n: u32, side: f32) -> Vec<Body> {
    let mut s = 12345u64;
    let mut next = move || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 40) as f32 / (1u64 << 24) as f32
    };
    (0..n)
        .map(|id| {
            let (x, z) = (next() * side - side / 2.0, next() * side - side / 2.0);
            Body {
                id,
                asset: (id % 2) as u16,
                centre: Vec3::new(x, 0.9, z),
                radius: 0.9,
            }
        })
        .filter(|b| b.centre.length() > 2.0)
        .collect()
}

fn view(yaw: f32, budget: u32) -> View {
    View {
        camera: Camera {
            position: Vec3::new(0.0, 1.7, 0.0),
            orientation: Quat::from_rotation_y(yaw) * Quat::from_rotation_x(-0.1),
            vfov_rad: 60f32.to_radians(),
            viewport_height_px: 1080,
            viewport_width_px: None,
        },
        budget_bytes_per_s: budget,
    }
}

/// One simulated viewer: ticks it, sends exactly what its plan says, records per-tick bytes.
struct Sim {
    table: TierTable,
    costs: Vec<AssetCosts>,
    grid: Grid,
    viewer: Viewer,
    skeletons: Vec<bool>,
    per_tick: Vec<u64>,
    tick: u64,
}

impl Sim {
    fn new(n: u32) -> Self {
        let table = TierTable::standard();
        let mut grid = Grid::new(8.0).unwrap();
        grid.rebuild(&crowd(n, 120.0));
        let mut viewer = Viewer::new(0, HZ, Duration::ZERO);
        viewer
            .offer_view(view(0.0, BUDGET), Duration::ZERO)
            .unwrap();
        Self {
            costs: costs(&table),
            table,
            grid,
            viewer,
            skeletons: vec![false; 2],
            per_tick: Vec::new(),
            tick: 0,
        }
    }

    fn now(&self) -> Duration {
        Duration::from_secs_f64(self.tick as f64 / f64::from(HZ)) + Duration::from_secs(1)
    }

    /// One tick: refresh when due, then this tick's exact bytes.
    fn step(&mut self) {
        let refreshed = self
            .viewer
            .refresh(self.tick, &self.grid, &self.table, &self.costs)
            .unwrap();
        let mut one_off = 0u32;
        if refreshed {
            for t in self.viewer.tracked() {
                if t.assigned.is_off() || t.assigned == t.sent {
                    continue;
                }
                let a = &self.costs[usize::from(t.asset)];
                one_off += a.keyframe_bytes[t.assigned.index()];
                if t.sent.is_off() {
                    one_off += a.added_bytes;
                }
                if !self.skeletons[usize::from(t.asset)] {
                    self.skeletons[usize::from(t.asset)] = true;
                    one_off += a.skeleton_bytes;
                }
            }
        }
        let mut frames = 0u32;
        for t in self.viewer.tracked() {
            if t.assigned.is_off() {
                continue;
            }
            let d = u64::from(self.table.tiers[t.assigned.index()].max_rate_divisor);
            if self.tick.is_multiple_of(d) {
                frames += FRAME[t.assigned.index()];
            }
        }
        self.viewer.record_tick(frames + one_off, one_off);
        self.per_tick.push(u64::from(frames + one_off));
        self.tick += 1;
    }

    /// Bytes of the 1 s window starting at `start`.
    fn window(&self, start: usize) -> u64 {
        self.per_tick[start..start + HZ as usize].iter().sum()
    }
}

#[test]
fn a_budget_is_met_in_every_window_and_mostly_used_when_demand_exceeds_it() {
    let mut sim = Sim::new(3000);
    for _ in 0..HZ * 6 {
        sim.step();
    }
    let plan = *sim.viewer.plan();
    assert!(plan.demotions > 0, "demand exceeds the budget: {plan:?}");
    let w = HZ as usize;
    let mut worst_sliding = 0f64;
    for start in 0..=sim.per_tick.len() - w {
        let bytes = sim.window(start) as f64;
        worst_sliding = worst_sliding.max(bytes / f64::from(BUDGET));
        if start % 6 == 0 {
            assert!(
                bytes <= f64::from(BUDGET) + 1.0,
                "window at {start}: {bytes}"
            );
        }
        if start >= 2 * w {
            assert!(
                bytes >= 0.8 * f64::from(BUDGET),
                "window at {start} used {bytes}"
            );
        }
    }
    assert!(
        worst_sliding <= 1.05,
        "worst sliding window {worst_sliding}"
    );
    assert!((sim.viewer.accountant().correction() - 1.0).abs() < 1e-3);
}

#[test]
fn a_budget_halved_mid_stream_is_met_from_the_next_refresh() {
    let mut sim = Sim::new(3000);
    for _ in 0..HZ * 3 + 17 {
        sim.step();
    }
    let change = sim.tick as usize;
    let half = BUDGET / 2;
    let now = sim.now();
    sim.viewer.offer_view(view(0.0, half), now).unwrap();
    for _ in 0..HZ * 4 {
        sim.step();
    }
    let w = HZ as usize;
    let refresh = sim.table.refresh_ticks as usize;
    // The first refresh after the change: at most refresh_ticks later.
    let first = change.next_multiple_of(refresh);
    assert!(first - change < refresh);
    for start in first..=sim.per_tick.len() - w {
        let bytes = sim.window(start) as f64;
        if start % refresh == 0 {
            assert!(bytes <= f64::from(half) + 1.0, "window at {start}: {bytes}");
        }
        assert!(
            bytes <= 1.05 * f64::from(half),
            "sliding window at {start}: {bytes}"
        );
        if start >= first + w {
            assert!(
                bytes >= 0.8 * f64::from(half),
                "window at {start} used {bytes}"
            );
        }
    }
}

#[test]
fn a_viewer_turning_round_gets_the_characters_it_now_faces_at_the_next_refresh() {
    let mut sim = Sim::new(3000);
    for _ in 0..HZ * 3 {
        sim.step();
    }
    // Turn round between refreshes (off the viewer's refresh tick).
    sim.step();
    let now = sim.now();
    sim.viewer
        .offer_view(view(std::f32::consts::PI, BUDGET), now)
        .unwrap();
    let turned = sim.tick;
    loop {
        let due = sim.table.refresh_due(sim.tick, 0);
        sim.step();
        if due {
            break;
        }
    }
    assert!(sim.tick - turned <= u64::from(sim.table.refresh_ticks));
    // The 50 nearest characters now on screen all stream, the nearest at tier 0 (60 Hz).
    let v = view(std::f32::consts::PI, BUDGET);
    let f = Viewer::frustum(&v.camera, 0.9, &sim.table);
    let mut ahead: Vec<&Body> = sim
        .grid
        .bodies()
        .iter()
        .filter(|b| f.classify(b.centre, b.radius, 0.0) == Visibility::Inside)
        .collect();
    ahead.sort_by(|a, b| a.centre.length().total_cmp(&b.centre.length()));
    // Demand exceeds the budget, so the farther of them may be a tier down, in order.
    let mut last = Tier::FULL;
    let mut full = 0;
    for b in ahead.iter().take(50) {
        let t = sim.viewer.tracked().iter().find(|t| t.id == b.id).unwrap();
        assert!(
            !t.assigned.is_off(),
            "character {} at {:?} is off",
            b.id,
            b.centre
        );
        assert!(t.assigned >= last, "a nearer character got less detail");
        last = t.assigned;
        full += usize::from(t.assigned == Tier::FULL);
    }
    assert!(full >= 25, "{full} of the 50 nearest at tier 0");
}

#[test]
fn off_screen_characters_cost_nothing_after_the_grace() {
    let mut sim = Sim::new(3000);
    for _ in 0..HZ * 2 {
        sim.step();
    }
    let behind: Vec<u32> = sim
        .viewer
        .tracked()
        .iter()
        .filter(|t| !t.assigned.is_off())
        .map(|t| t.id)
        .collect();
    // Look straight up: no character is in the frustum or near it.
    let mut up = view(0.0, BUDGET);
    up.camera.orientation = Quat::from_rotation_x(std::f32::consts::FRAC_PI_2);
    up.camera.position.y = 50.0;
    let now = sim.now();
    sim.viewer.offer_view(up, now).unwrap();
    let turned = sim.tick;
    let grace = u64::from(sim.table.grace_ticks()) + u64::from(sim.table.refresh_ticks);
    while sim.tick < turned + grace {
        sim.step();
    }
    assert!(!behind.is_empty());
    assert!(sim.viewer.tracked().iter().all(|t| t.assigned.is_off()));
    let after = sim.tick as usize;
    for _ in 0..HZ {
        sim.step();
    }
    assert_eq!(sim.per_tick[after..].iter().sum::<u64>(), 0);
}
