//! [`FilterStack`]: a take's cleanup as data, a list of [`FilterSpec`]s applied in order,
//! offline (zero-phase, the whole take) or live (causal: each output frame reads only the
//! frames so far). The take itself is never changed; each application gives a new take and
//! a [`FilterReport`] per filter with before/after figures.

use serde::{Deserialize, Serialize};

use crate::apply::{apply_one, selection};
use crate::figures::Figure;
use crate::{MocapError, Take};

/// The most filters a stack may hold.
pub const MAX_FILTERS: usize = 32;

/// How a stack runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Over the whole take: zero-phase Butterworth, centred spike windows, trims and loops.
    Offline,
    /// Causal, as frames arrive: forward-only Butterworth, spike windows of past frames; no
    /// trims or loops.
    Live,
}

fn two() -> u32 {
    2
}
fn d_one_euro_min() -> f64 {
    1.0
}
fn d_beta() -> f64 {
    0.3
}
fn d_half_window() -> usize {
    3
}
fn d_sigma() -> f64 {
    4.0
}
fn d_floor_deg() -> f64 {
    5.0
}
fn d_root_cutoff() -> f64 {
    1.5
}
fn d_blend() -> f64 {
    0.25
}
fn d_speed() -> f64 {
    0.25
}
fn d_height() -> f64 {
    0.06
}
fn d_min_plant() -> f64 {
    0.05
}
fn d_lock_blend() -> f64 {
    0.1
}
fn d_hand_speed() -> f64 {
    0.05
}
fn d_hand_hold() -> f64 {
    0.25
}
fn d_hand_drift() -> f64 {
    0.03
}

/// One filter, as the API and scenarios write it (`{"kind": "butterworth", "cutoff_hz": 6}`).
/// `joints` names joints and `chains` names joints whose whole subtree is meant; with
/// neither, every joint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum FilterSpec {
    /// Jitter: a Butterworth low-pass of rotations (as rotation vectors) and of moving
    /// joints' translations. `cutoff_hz` 0.1 Hz..=0.45 × the take's rate; `order` 2 or 4.
    Butterworth {
        /// The cut-off, Hz.
        cutoff_hz: f64,
        /// 2 or 4.
        #[serde(default = "two")]
        order: u32,
        /// Joints filtered.
        #[serde(default)]
        joints: Vec<String>,
        /// Chains filtered.
        #[serde(default)]
        chains: Vec<String>,
    },
    /// Jitter, causal and speed-adaptive (always causal, offline too).
    OneEuro {
        /// The cut-off at rest, 0.01 Hz..=0.45 × the rate.
        #[serde(default = "d_one_euro_min")]
        min_cutoff_hz: f64,
        /// Cut-off rise per rad/s (or m/s), 0..=100.
        #[serde(default = "d_beta")]
        beta: f64,
        /// Joints filtered.
        #[serde(default)]
        joints: Vec<String>,
        /// Chains filtered.
        #[serde(default)]
        chains: Vec<String>,
    },
    /// Spikes and pops, replaced by the line between the good frames beside them.
    Spikes {
        /// Frames each side of the tested one, 1..=30.
        #[serde(default = "d_half_window")]
        half_window: usize,
        /// Robust deviations past which a frame is a spike, 1..=50.
        #[serde(default = "d_sigma")]
        threshold_sigma: f64,
        /// The smallest rotation off the window's median that counts, 0..=180 degrees.
        #[serde(default = "d_floor_deg")]
        floor_deg: f64,
        /// Joints tested.
        #[serde(default)]
        joints: Vec<String>,
        /// Chains tested.
        #[serde(default)]
        chains: Vec<String>,
    },
    /// Foot contacts found and held: while an ankle is slower than `max_speed_m_s` and
    /// within `max_height_m` of its lowest point, for at least `min_plant_s`, its leg's
    /// two-bone IK holds it still, fading in and out over `blend_s`. Lengths in metres (a
    /// take imported at its unit scale).
    FootLock {
        /// The ankle joints (each with a knee and hip above it); by default the humanoid
        /// feet of the skeleton's bone map (`BoneMap`).
        #[serde(default)]
        feet: Vec<String>,
        /// 0.01..=2 m/s (0.25).
        #[serde(default = "d_speed")]
        max_speed_m_s: f64,
        /// 0.005..=0.5 m (0.06).
        #[serde(default = "d_height")]
        max_height_m: f64,
        /// 0..=2 s (0.05).
        #[serde(default = "d_min_plant")]
        min_plant_s: f64,
        /// 0..=1 s (0.1).
        #[serde(default = "d_lock_blend")]
        blend_s: f64,
    },
    /// Hand contacts found and held: while a wrist is slower than `max_speed_m_s` for at
    /// least `min_plant_s` (a hand on a rail, a table, a hip), its arm's two-bone IK
    /// (shoulder, elbow, wrist) holds it on one spot, fading in and out over `blend_s`, as
    /// `foot_lock` holds feet. Lengths in metres.
    HandLock {
        /// The wrist joints (each with an elbow and a shoulder above it); by default the
        /// humanoid hands of the skeleton's bone map (`BoneMap`).
        #[serde(default)]
        hands: Vec<String>,
        /// 0.005..=1 m/s (0.05).
        #[serde(default = "d_hand_speed")]
        max_speed_m_s: f64,
        /// How far a held wrist may creep from where the hold began, 0.001..=0.5 m (0.03):
        /// past it the hand has let go.
        #[serde(default = "d_hand_drift")]
        max_drift_m: f64,
        /// 0..=5 s (0.25).
        #[serde(default = "d_hand_hold")]
        min_plant_s: f64,
        /// 0..=1 s (0.1).
        #[serde(default = "d_lock_blend")]
        blend_s: f64,
    },
    /// The roots' translation low-passed (a wobbling hip path), 0.05 Hz..=0.45 × the rate.
    RootSmooth {
        /// The cut-off, Hz.
        #[serde(default = "d_root_cutoff")]
        cutoff_hz: f64,
    },
    /// Only the frames from `start_s` to `end_s` (offline only).
    Trim {
        /// First kept time, seconds.
        start_s: f64,
        /// Last kept time, seconds.
        end_s: f64,
    },
    /// The frames from `start_s` to `end_s` as a loop whose last `blend_s` seconds blend
    /// into the frames before `start_s` (or into the first frame where the range starts the
    /// take), so playing it round has no seam (offline only).
    Loop {
        /// Loop start, seconds.
        start_s: f64,
        /// Loop end, seconds.
        end_s: f64,
        /// Blend length, 0..=half the loop, seconds.
        #[serde(default = "d_blend")]
        blend_s: f64,
    },
}

impl FilterSpec {
    /// The filter's `kind` as written.
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Butterworth { .. } => "butterworth",
            Self::OneEuro { .. } => "one_euro",
            Self::Spikes { .. } => "spikes",
            Self::FootLock { .. } => "foot_lock",
            Self::HandLock { .. } => "hand_lock",
            Self::RootSmooth { .. } => "root_smooth",
            Self::Trim { .. } => "trim",
            Self::Loop { .. } => "loop",
        }
    }
}

/// What one filter did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FilterReport {
    /// The filter's kind.
    pub filter: &'static str,
    /// Figures before and after it.
    pub figures: Vec<Figure>,
}

/// Filters applied in order.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FilterStack {
    /// The filters.
    pub filters: Vec<FilterSpec>,
    /// The cut-off the jitter figures split at, Hz (default 6).
    #[serde(default)]
    pub report_cutoff_hz: Option<f64>,
}

/// The most names a filter's `joints` or `chains` may list (`feet`: 8).
pub const MAX_NAMES: usize = 256;

/// The lists of names `f` holds, with their parameter names and the most each may hold.
fn names_of(f: &FilterSpec) -> Vec<(&'static str, &[String], usize)> {
    match f {
        FilterSpec::Butterworth { joints, chains, .. }
        | FilterSpec::OneEuro { joints, chains, .. }
        | FilterSpec::Spikes { joints, chains, .. } => {
            vec![("joints", joints, MAX_NAMES), ("chains", chains, MAX_NAMES)]
        }
        FilterSpec::FootLock { feet, .. } => vec![("feet", feet, 8)],
        FilterSpec::HandLock { hands, .. } => vec![("hands", hands, 8)],
        _ => Vec::new(),
    }
}

/// One filter's parameters checked against `take` and `mode`.
pub(crate) fn validate_filter(
    i: usize,
    f: &FilterSpec,
    take: &Take,
    mode: Mode,
) -> Result<(), MocapError> {
    for (name, list, most) in names_of(f) {
        check(
            format!("filters[{i}].{name} (count)"),
            list.len() as f64,
            0.0,
            most as f64,
        )?;
    }
    let rate = take.rate_hz as f64;
    let at = |name: &str| format!("filters[{i}].{name}");
    match f {
        FilterSpec::Butterworth {
            cutoff_hz,
            order,
            joints,
            chains,
        } => {
            check(at("cutoff_hz"), *cutoff_hz, 0.1, 0.45 * rate)?;
            if *order != 2 && *order != 4 {
                return Err(MocapError::BadParameter {
                    parameter: at("order"),
                    value: *order as f64,
                    range: "2 or 4".into(),
                });
            }
            selection(take, joints, chains, &at("joints"), &at("chains"))?;
        }
        FilterSpec::OneEuro {
            min_cutoff_hz,
            beta,
            joints,
            chains,
        } => {
            check(at("min_cutoff_hz"), *min_cutoff_hz, 0.01, 0.45 * rate)?;
            check(at("beta"), *beta, 0.0, 100.0)?;
            selection(take, joints, chains, &at("joints"), &at("chains"))?;
        }
        FilterSpec::Spikes {
            half_window,
            threshold_sigma,
            floor_deg,
            joints,
            chains,
        } => {
            check(at("half_window"), *half_window as f64, 1.0, 30.0)?;
            check(at("threshold_sigma"), *threshold_sigma, 1.0, 50.0)?;
            check(at("floor_deg"), *floor_deg, 0.0, 180.0)?;
            selection(take, joints, chains, &at("joints"), &at("chains"))?;
        }
        FilterSpec::FootLock { .. } | FilterSpec::HandLock { .. } => validate_lock(i, f, take)?,
        FilterSpec::RootSmooth { cutoff_hz } => {
            check(at("cutoff_hz"), *cutoff_hz, 0.05, 0.45 * rate)?;
        }
        FilterSpec::Trim { .. } | FilterSpec::Loop { .. } => validate_range(i, f, take, mode)?,
    }
    Ok(())
}

/// A `foot_lock`'s or `hand_lock`'s parameters and limbs checked against `take`.
fn validate_lock(i: usize, f: &FilterSpec, take: &Take) -> Result<(), MocapError> {
    let at = |name: &str| format!("filters[{i}].{name}");
    match f {
        FilterSpec::FootLock {
            feet,
            max_speed_m_s,
            max_height_m,
            min_plant_s,
            blend_s,
        } => {
            check(at("max_speed_m_s"), *max_speed_m_s, 0.01, 2.0)?;
            check(at("max_height_m"), *max_height_m, 0.005, 0.5)?;
            check(at("min_plant_s"), *min_plant_s, 0.0, 2.0)?;
            check(at("blend_s"), *blend_s, 0.0, 1.0)?;
            crate::apply::legs(take, feet, &at("feet"))?;
        }
        FilterSpec::HandLock {
            hands,
            max_speed_m_s,
            max_drift_m,
            min_plant_s,
            blend_s,
        } => {
            check(at("max_speed_m_s"), *max_speed_m_s, 0.005, 1.0)?;
            check(at("max_drift_m"), *max_drift_m, 0.001, 0.5)?;
            check(at("min_plant_s"), *min_plant_s, 0.0, 5.0)?;
            check(at("blend_s"), *blend_s, 0.0, 1.0)?;
            let arm = crate::apply::Limb::Arm;
            crate::apply::limbs(take, hands, &at("hands"), arm)?;
        }
        _ => {}
    }
    Ok(())
}

/// A trim's or loop's range checked against `take` (offline only; at least 2 frames).
fn validate_range(i: usize, f: &FilterSpec, take: &Take, mode: Mode) -> Result<(), MocapError> {
    let (FilterSpec::Trim { start_s, end_s } | FilterSpec::Loop { start_s, end_s, .. }) = f else {
        return Ok(());
    };
    let rate = take.rate_hz as f64;
    let duration = take.duration() as f64;
    let at = |name: &str| format!("filters[{i}].{name}");
    if mode == Mode::Live {
        return Err(MocapError::OfflineOnly {
            parameter: format!("filters[{i}]"),
            kind: f.kind(),
        });
    }
    check(
        at("start_s"),
        *start_s,
        0.0,
        (duration - 1.0 / rate).max(0.0),
    )?;
    check(
        at("end_s"),
        *end_s,
        *start_s + 1.0 / rate,
        duration.max(*start_s + 1.0 / rate),
    )?;
    if let FilterSpec::Loop { blend_s, .. } = f {
        check(at("blend_s"), *blend_s, 0.0, 0.5 * (end_s - start_s))?;
    }
    Ok(())
}

/// `value` within `lo..=hi`, or the error naming `parameter`.
fn check(parameter: String, value: f64, lo: f64, hi: f64) -> Result<(), MocapError> {
    if value.is_finite() && (lo..=hi).contains(&value) {
        return Ok(());
    }
    Err(MocapError::BadParameter {
        parameter,
        value,
        range: format!("{lo}..={hi}"),
    })
}

impl FilterStack {
    /// Every parameter checked against `take` (its rate, its length, its joint names) and
    /// `mode`, before any work.
    ///
    /// # Errors
    /// [`MocapError::BadParameter`], [`MocapError::UnknownJoint`] or
    /// [`MocapError::OfflineOnly`] naming the parameter (`filters[1].cutoff_hz`).
    pub fn validate(&self, take: &Take, mode: Mode) -> Result<(), MocapError> {
        check(
            "filters (count)".into(),
            self.filters.len() as f64,
            0.0,
            MAX_FILTERS as f64,
        )?;
        let rate = take.rate_hz as f64;
        if let Some(c) = self.report_cutoff_hz {
            check("report_cutoff_hz".into(), c, 0.1, 0.45 * rate)?;
        }
        for (i, f) in self.filters.iter().enumerate() {
            validate_filter(i, f, take, mode)?;
        }
        Ok(())
    }

    /// `take` with every filter applied in order, and each filter's report.
    ///
    /// # Errors
    /// What [`FilterStack::validate`] finds; [`MocapError::TooShort`] for a take of fewer
    /// than 2 frames.
    pub fn apply(&self, take: &Take, mode: Mode) -> Result<(Take, Vec<FilterReport>), MocapError> {
        if take.frame_count() < 2 {
            return Err(MocapError::TooShort {
                what: "filtering".into(),
                frames: take.frame_count(),
                needed: 2,
            });
        }
        self.validate(take, mode)?;
        let cutoff = self
            .report_cutoff_hz
            .unwrap_or(6.0)
            .min(0.45 * take.rate_hz as f64);
        let mut now = take.clone();
        let mut reports = Vec::with_capacity(self.filters.len());
        for (i, f) in self.filters.iter().enumerate() {
            // Checked again on the take the filters before it made (a trim shortens it).
            validate_filter(i, f, &now, mode)?;
            let before = now.clone();
            let (next, figures) = apply_one(f, &before, mode, cutoff)?;
            now = next;
            reports.push(FilterReport {
                filter: f.kind(),
                figures,
            });
        }
        Ok((now, reports))
    }
}
