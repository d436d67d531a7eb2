//! What a camera's viewer displays, against the exact poses: the decoded frames a decoding
//! viewer kept, interpolated to every tick as a client displays them, and the same crowd
//! replayed here (the simulation is deterministic), both projected with that viewer's camera.
//!
//! Per viewer and displayed tick it measures:
//! - the **displayed error** of each on-screen character that is displayed: the largest
//!   distance, in pixels, between a joint of the displayed pose and the same joint of the
//!   exact pose (dropped joints at their rest transform, as the wire says);
//! - whether each of the **nearest on-screen characters** received a frame at that very
//!   tick (60 Hz);
//! - how many on-screen characters are displayed within 1 pixel.
//!
//! A character is on screen when any of its joints projects inside the viewport; nearness is
//! the distance of its joints' centre from the eye.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

use rigstream_anim::glam::{Affine3A, Vec3};
use rigstream_anim::{Transform, lerp_quat, local_to_model};
use rigstream_codec::DecodedPose;
use rigstream_scenario::{Runner, Scenario};
use serde::Serialize;

use crate::BoxError;
use crate::camera::ViewerCamera;

/// The longest gap between two received frames of a character that a client blends across,
/// ticks: the slowest tier's divisor, as the browser viewer's `SLOWEST_GAP_TICKS`; past it
/// the client holds the last pose.
pub const MAX_GAP: u64 = 6;
/// How many of the nearest on-screen characters must arrive at 60 Hz.
pub const NEAREST: usize = 50;

/// One received frame of one character, as the client holds it.
struct Sample {
    tick: u64,
    world: Transform,
    /// The layout's joints, in layout order.
    local: Vec<Transform>,
    /// The skeleton joint of each layout joint (empty: every joint in skeleton order).
    coded: Arc<[u32]>,
}

/// The frames one decoding viewer kept: those of ticks `first ..= first + span`.
pub struct ViewerSamples {
    camera: ViewerCamera,
    first: Option<u64>,
    /// The last tick it saw a frame of while keeping.
    last: u64,
    span: u64,
    by_character: BTreeMap<u64, Vec<Sample>>,
    /// The ticks whose frames listed a character as removed.
    removed: BTreeMap<u64, Vec<u64>>,
}

impl ViewerSamples {
    /// Nothing kept yet; `error_ticks` displayed ticks are to be measured.
    pub fn new(camera: ViewerCamera, error_ticks: u64) -> Self {
        Self {
            camera,
            first: None,
            last: 0,
            span: error_ticks + 2 * MAX_GAP,
            by_character: BTreeMap::new(),
            removed: BTreeMap::new(),
        }
    }

    /// Whether the frames of `tick` are kept; the first tick asked about starts the span.
    pub fn wants(&mut self, tick: u64) -> bool {
        let first = *self.first.get_or_insert(tick);
        let kept = tick >= first && tick <= first + self.span;
        if kept {
            self.last = self.last.max(tick);
        }
        kept
    }

    /// Character `id` left this viewer's stream with the frame of `tick`.
    pub fn remove(&mut self, id: u64, tick: u64) {
        self.removed.entry(id).or_default().push(tick);
    }

    /// Keeps character `id`'s decoded pose of `tick`.
    pub fn push(&mut self, id: u64, tick: u64, pose: &DecodedPose, coded: &Arc<[u32]>) {
        self.by_character.entry(id).or_default().push(Sample {
            tick,
            world: pose.world,
            local: pose.local.clone(),
            coded: coded.clone(),
        });
    }

    /// The displayed ticks: after a gap's worth of kept frames, `error_ticks` of them, and
    /// none within a gap of the last frame kept (a scene slower than real time may not reach
    /// the end of the span while measuring).
    fn displayed_ticks(&self) -> Option<std::ops::Range<u64>> {
        let first = self.first? + MAX_GAP;
        let end = (first + self.span - 2 * MAX_GAP).min((self.last + 1).saturating_sub(MAX_GAP));
        Some(first..end.max(first))
    }

    /// What the client displays of character `id` at `tick`, as the browser viewer's
    /// `FrameBuffer::sample` does: its last received pose at or before `tick`, blended towards
    /// its next one when that came within [`MAX_GAP`] ticks (translations and scales lerped,
    /// rotations nlerped), held otherwise, every skeleton joint filled (`rest` where the
    /// layout leaves one out); `None` before its first pose and after it left the stream.
    fn displayed(
        &self,
        id: u64,
        tick: u64,
        rest: &[Transform],
    ) -> Option<(Transform, Vec<Transform>)> {
        let s = self.by_character.get(&id)?;
        let after = s.partition_point(|x| x.tick <= tick);
        let a = &s[after.checked_sub(1)?];
        let left = self
            .removed
            .get(&id)
            .is_some_and(|r| r.iter().any(|&at| at > a.tick && at <= tick));
        if left {
            return None;
        }
        let la = fill(a, rest);
        match s.get(after) {
            Some(b) if a.tick < tick && b.tick - a.tick <= MAX_GAP => {
                let w = ((tick - a.tick) as f32 / (b.tick - a.tick) as f32).min(1.0);
                let lb = fill(b, rest);
                let local = la.iter().zip(&lb).map(|(x, y)| mix(x, y, w)).collect();
                Some((mix(&a.world, &b.world, w), local))
            }
            _ => Some((a.world, la)),
        }
    }

    /// Whether character `id` received a frame of `tick`.
    fn received(&self, id: u64, tick: u64) -> bool {
        self.by_character
            .get(&id)
            .is_some_and(|s| s.binary_search_by_key(&tick, |x| x.tick).is_ok())
    }
}

/// A sample's pose over the whole skeleton: the rest pose, the coded joints replaced.
fn fill(s: &Sample, rest: &[Transform]) -> Vec<Transform> {
    if s.coded.is_empty() {
        return s.local.clone();
    }
    let mut full = rest.to_vec();
    for (&j, t) in s.coded.iter().zip(&s.local) {
        if let Some(slot) = full.get_mut(j as usize) {
            *slot = *t;
        }
    }
    full
}

/// `a` to `b` at `w`, as the clients interpolate.
fn mix(a: &Transform, b: &Transform, w: f32) -> Transform {
    Transform {
        translation: a.translation.lerp(b.translation, w),
        rotation: lerp_quat(a.rotation, b.rotation, w),
        scale: a.scale.lerp(b.scale, w),
    }
}

/// What the decoding viewers displayed over their measured ticks.
#[derive(Debug, Clone, Default, Serialize)]
pub struct DisplayedReport {
    /// Viewer-ticks measured (decoding viewers × displayed ticks).
    pub viewer_ticks: u64,
    /// On-screen characters per viewer-tick, mean.
    pub on_screen_mean: f64,
    /// On-screen characters displayed per viewer-tick, mean.
    pub displayed_mean: f64,
    /// On-screen characters displayed within 1 pixel per viewer-tick, mean.
    pub within_1px_mean: f64,
    /// Displayed on-screen character-ticks measured.
    pub error_samples: u64,
    /// The displayed error, pixels: p50, p99 and max over those.
    pub error_px_p50: f64,
    /// p99 of the displayed error, pixels.
    pub error_px_p99: f64,
    /// The largest displayed error, pixels.
    pub error_px_max: f64,
    /// Of each viewer-tick's nearest on-screen characters (up to [`NEAREST`]), the share
    /// that received a frame of that tick.
    pub nearest_at_60hz_share: f64,
    /// The share of viewer-ticks whose nearest on-screen characters all received one.
    pub nearest_all_share: f64,
}

/// Replays the crowd (`scenario`, its files under `assets`) to the last displayed tick and
/// measures every viewer's displayed ticks against it.
pub fn measure(
    scenario: &str,
    assets: &Path,
    viewers: &[ViewerSamples],
) -> Result<DisplayedReport, BoxError> {
    let windows: Vec<_> = viewers.iter().filter_map(|v| v.displayed_ticks()).collect();
    let Some(end) = windows.iter().map(|w| w.end).max() else {
        return Ok(DisplayedReport::default());
    };
    let s = Scenario::from_str(scenario, &assets.join("loadgen-crowd.toml"), 0)?;
    let mut runner = Runner::new(s);
    let mut tally = Tally::default();
    while runner.scenario.world.tick() + 1 < end {
        runner.step();
        let t = runner.scenario.world.tick();
        if !viewers
            .iter()
            .any(|v| v.displayed_ticks().is_some_and(|w| w.contains(&t)))
        {
            continue;
        }
        let exact = ExactTick::of(&runner)?;
        for v in viewers {
            if v.displayed_ticks().is_some_and(|w| w.contains(&t)) {
                tally.viewer_tick(v, t, &exact)?;
            }
        }
    }
    Ok(tally.report())
}

/// Every character's joints in world space at one tick of the replay.
struct ExactTick<'a> {
    runner: &'a Runner,
    /// Per character (by id): its joints in world metres, and their centre.
    joints: BTreeMap<u64, (Vec<Vec3>, Vec3)>,
}

impl<'a> ExactTick<'a> {
    fn of(runner: &'a Runner) -> Result<Self, BoxError> {
        let mut joints = BTreeMap::new();
        let mut model = Vec::new();
        for c in runner.scenario.world.characters() {
            let pts = world_joints(&c.asset.skeleton, &c.world, &c.pose, &mut model)?;
            let centre = pts.iter().copied().sum::<Vec3>() / pts.len().max(1) as f32;
            joints.insert(u64::from(c.id), (pts, centre));
        }
        Ok(Self { runner, joints })
    }

    /// The rest pose of character `id`'s skeleton.
    fn rest(&self, id: u64) -> Option<&'a [Transform]> {
        let c = self
            .runner
            .scenario
            .world
            .character(u32::try_from(id).ok()?)?;
        Some(c.asset.skeleton.rest_pose())
    }

    /// Character `id`'s skeleton.
    fn skeleton(&self, id: u64) -> Option<&'a rigstream_anim::Skeleton> {
        let c = self
            .runner
            .scenario
            .world
            .character(u32::try_from(id).ok()?)?;
        Some(&c.asset.skeleton)
    }
}

/// A pose's joints in world metres (forward kinematics under `world`).
fn world_joints(
    skeleton: &rigstream_anim::Skeleton,
    world: &Transform,
    local: &[Transform],
    model: &mut Vec<Affine3A>,
) -> Result<Vec<Vec3>, BoxError> {
    model.resize(skeleton.joint_count(), Affine3A::IDENTITY);
    local_to_model(skeleton, local, &world.to_affine(), model)?;
    Ok(model.iter().map(|m| Vec3::from(m.translation)).collect())
}

/// The counts and errors of the measured viewer-ticks.
#[derive(Default)]
struct Tally {
    viewer_ticks: u64,
    on_screen: u64,
    displayed: u64,
    within_1px: u64,
    errors_px: Vec<f32>,
    nearest_slots: u64,
    nearest_received: u64,
    nearest_all: u64,
}

impl Tally {
    /// One viewer at one tick: its on-screen characters, nearest first.
    fn viewer_tick(
        &mut self,
        v: &ViewerSamples,
        t: u64,
        exact: &ExactTick<'_>,
    ) -> Result<(), BoxError> {
        let cam = &v.camera;
        let mut seen: Vec<(f32, u64)> = exact
            .joints
            .iter()
            .filter(|(_, (joints, _))| joints.iter().any(|p| cam.sees(*p)))
            .map(|(&id, (_, centre))| (centre.distance_squared(cam.position), id))
            .collect();
        seen.sort_by(|a, b| a.0.total_cmp(&b.0));
        self.viewer_ticks += 1;
        self.on_screen += seen.len() as u64;
        let nearest = &seen[..seen.len().min(NEAREST)];
        let arrived = nearest.iter().filter(|(_, id)| v.received(*id, t)).count();
        self.nearest_slots += nearest.len() as u64;
        self.nearest_received += arrived as u64;
        self.nearest_all += u64::from(arrived == nearest.len());
        let mut model = Vec::new();
        for &(_, id) in &seen {
            let (Some(rest), Some(skeleton)) = (exact.rest(id), exact.skeleton(id)) else {
                continue;
            };
            let Some((world, local)) = v.displayed(id, t, rest) else {
                continue;
            };
            let shown = world_joints(skeleton, &world, &local, &mut model)?;
            let err = pixel_error(cam, &shown, &exact.joints[&id].0);
            self.displayed += 1;
            self.within_1px += u64::from(err <= 1.0);
            self.errors_px.push(err);
        }
        Ok(())
    }

    fn report(mut self) -> DisplayedReport {
        self.errors_px.sort_by(f32::total_cmp);
        let q = |p: f64| -> f64 {
            match self.errors_px.len() {
                0 => 0.0,
                n => f64::from(self.errors_px[((n as f64 * p) as usize).min(n - 1)]),
            }
        };
        let per_tick = |x: u64| x as f64 / self.viewer_ticks.max(1) as f64;
        DisplayedReport {
            viewer_ticks: self.viewer_ticks,
            on_screen_mean: per_tick(self.on_screen),
            displayed_mean: per_tick(self.displayed),
            within_1px_mean: per_tick(self.within_1px),
            error_samples: self.errors_px.len() as u64,
            error_px_p50: q(0.5),
            error_px_p99: q(0.99),
            error_px_max: self.errors_px.last().map_or(0.0, |&e| f64::from(e)),
            nearest_at_60hz_share: self.nearest_received as f64 / self.nearest_slots.max(1) as f64,
            nearest_all_share: per_tick(self.nearest_all),
        }
    }
}

/// The largest on-screen distance between a displayed joint and the exact one, pixels
/// (joints behind the camera in either pose are left out).
fn pixel_error(cam: &ViewerCamera, shown: &[Vec3], exact: &[Vec3]) -> f32 {
    shown
        .iter()
        .zip(exact)
        .filter_map(|(a, b)| {
            let (pa, _) = cam.project(*a)?;
            let (pb, _) = cam.project(*b)?;
            Some(((pa[0] - pb[0]).powi(2) + (pa[1] - pb[1]).powi(2)).sqrt())
        })
        .fold(0.0, f32::max)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rigstream_anim::glam::Quat;

    fn pose_at(x: f32) -> DecodedPose {
        DecodedPose {
            world: Transform {
                translation: Vec3::new(x, 0.0, 0.0),
                ..Transform::IDENTITY
            },
            local: vec![Transform::IDENTITY; 2],
            morph: Vec::new(),
            physics: 0.0,
        }
    }

    #[test]
    fn a_client_displays_the_frame_of_a_tick_or_interpolates_the_two_around_it() {
        let cam = ViewerCamera {
            position: Vec3::ZERO,
            orientation: Quat::IDENTITY,
        };
        let mut v = ViewerSamples::new(cam, 30);
        let all: Arc<[u32]> = Arc::from(Vec::new());
        assert!(v.wants(100));
        assert!(
            !v.wants(99) && !v.wants(100 + 30 + 2 * MAX_GAP + 1),
            "outside the span"
        );
        for t in [106, 130, 131] {
            assert!(v.wants(t));
        }
        v.push(1, 100, &pose_at(0.0), &all);
        v.push(1, 106, &pose_at(6.0), &all);
        v.push(1, 130, &pose_at(30.0), &all);
        let rest = [Transform::IDENTITY; 2];
        let (w, _) = v.displayed(1, 104, &rest).unwrap();
        assert!((w.translation.x - 4.0).abs() < 1e-6, "interpolated: {w:?}");
        assert_eq!(v.displayed(1, 106, &rest).unwrap().0.translation.x, 6.0);
        let (held, _) = v.displayed(1, 120, &rest).unwrap();
        assert_eq!(
            held.translation.x, 6.0,
            "held over a gap of more than {MAX_GAP}"
        );
        assert!(v.displayed(2, 104, &rest).is_none(), "never received");
        v.remove(1, 110);
        assert!(v.displayed(1, 120, &rest).is_none(), "left the stream");
        assert!(v.received(1, 106) && !v.received(1, 104));
        // Up to a gap before the last frame kept (131), not to the span's end.
        assert_eq!(v.displayed_ticks(), Some(106..126));
    }

    #[test]
    fn joints_a_layout_leaves_out_are_displayed_at_rest() {
        let rest = [
            Transform {
                translation: Vec3::X,
                ..Transform::IDENTITY
            },
            Transform {
                translation: Vec3::Y,
                ..Transform::IDENTITY
            },
        ];
        let s = Sample {
            tick: 1,
            world: Transform::IDENTITY,
            local: vec![Transform::IDENTITY],
            coded: Arc::from(vec![1u32]),
        };
        let full = fill(&s, &rest);
        assert_eq!(full[0], rest[0], "left out: at rest");
        assert_eq!(full[1], Transform::IDENTITY, "coded");
    }

    #[test]
    fn the_error_is_the_largest_joint_distance_on_screen() {
        let cam = ViewerCamera {
            position: Vec3::ZERO,
            orientation: Quat::IDENTITY,
        };
        let exact = [Vec3::new(0.0, 0.0, -10.0), Vec3::new(1.0, 0.0, -10.0)];
        let focal = 540.0 / (std::f32::consts::PI / 6.0).tan();
        // 1 cm off at 10 m: focal / 1000 pixels.
        let shown = [exact[0], exact[1] + Vec3::new(0.01, 0.0, 0.0)];
        let e = pixel_error(&cam, &shown, &exact);
        assert!((e - focal / 1000.0).abs() < 1e-3, "{e}");
        assert_eq!(pixel_error(&cam, &exact, &exact), 0.0);
    }
}
