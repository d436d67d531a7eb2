//! Each filter of a [`crate::FilterStack`] applied to a take: the joints it selects, their
//! rotations as rotation vectors and moving translations through the filter, and its
//! figures before and after.

use rigstream_anim::glam::{DVec3, Quat, Vec3};

use crate::butterworth::Butterworth;
use crate::figures::{self, Figure};
use crate::foot_lock::{self, Contact, Leg};
use crate::one_euro::OneEuro;
use crate::rotation_space::RotationTrack;
use crate::spikes::Hampel;
use crate::{FilterSpec, MocapError, Mode, Take};

/// The joints `joints` and `chains` name (every joint when both are empty).
pub(crate) fn selection(
    take: &Take,
    joints: &[String],
    chains: &[String],
    jp: &str,
    cp: &str,
) -> Result<Vec<usize>, MocapError> {
    let sk = &take.skeleton;
    if joints.is_empty() && chains.is_empty() {
        return Ok((0..sk.joint_count()).collect());
    }
    let mut on = vec![false; sk.joint_count()];
    for name in joints {
        on[take.joint(name, jp)?] = true;
    }
    for name in chains {
        let root = take.joint(name, cp)?;
        for (j, o) in on.iter_mut().enumerate() {
            *o |= sk.is_in_subtree(j, root);
        }
    }
    Ok((0..on.len()).filter(|&j| on[j]).collect())
}

/// The legs ending at the ankles `feet` names, or at the bone map's feet when it names none.
pub(crate) fn legs(take: &Take, feet: &[String], parameter: &str) -> Result<Vec<Leg>, MocapError> {
    limbs(take, feet, parameter, Limb::Leg)
}

/// Which limbs a lock holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Limb {
    Leg,
    Arm,
}

/// The two-bone chains ending at the joints `ends` names, or at the bone map's feet or
/// hands when it names none.
pub(crate) fn limbs(
    take: &Take,
    ends: &[String],
    parameter: &str,
    limb: Limb,
) -> Result<Vec<Leg>, MocapError> {
    if ends.is_empty() {
        let found = match limb {
            Limb::Leg => crate::BoneMap::feet(&take.skeleton),
            Limb::Arm => crate::BoneMap::hands(&take.skeleton),
        };
        let legs: Vec<Leg> = found
            .into_iter()
            .filter_map(|a| Leg::of(&take.skeleton, a))
            .collect();
        if legs.is_empty() {
            let parameter = parameter.to_string();
            return Err(match limb {
                Limb::Leg => MocapError::NoFeet { parameter },
                Limb::Arm => MocapError::NoHands { parameter },
            });
        }
        return Ok(legs);
    }
    let feet = ends;
    feet.iter()
        .map(|name| {
            let ankle = take.joint(name, parameter)?;
            Leg::of(&take.skeleton, ankle).ok_or_else(|| MocapError::UnknownJoint {
                parameter: format!("{parameter} (a joint with a knee and a hip above it)"),
                joint: name.clone(),
            })
        })
        .collect()
}

/// Joints of `selected` whose translation moves during the take.
fn moving(take: &Take, selected: &[usize]) -> Vec<usize> {
    selected
        .iter()
        .copied()
        .filter(|&j| {
            take.frames
                .iter()
                .any(|p| p[j].translation != take.frames[0][j].translation)
        })
        .collect()
}

/// `take` through one filter, with the filter's figures (`cutoff`: where jitter figures split).
pub(crate) fn apply_one(
    f: &FilterSpec,
    take: &Take,
    mode: Mode,
    cutoff: f64,
) -> Result<(Take, Vec<Figure>), MocapError> {
    let rate = take.rate_hz as f64;
    let low_pass = |hz: f64, order: u32| {
        let bw = Butterworth::new(hz, rate, order);
        move |x: &mut [f64]| match mode {
            Mode::Offline => bw.zero_phase(x),
            Mode::Live => bw.causal(x),
        }
    };
    match f {
        FilterSpec::Butterworth {
            cutoff_hz,
            order,
            joints,
            chains,
        } => {
            let sel = selection(take, joints, chains, "joints", "chains")?;
            let run = low_pass(*cutoff_hz, *order);
            Ok(smoothed(take, &sel, mode, cutoff, |v| per_axis(v, &run)))
        }
        FilterSpec::OneEuro {
            min_cutoff_hz,
            beta,
            joints,
            chains,
        } => {
            let sel = selection(take, joints, chains, "joints", "chains")?;
            let oe = OneEuro {
                min_cutoff_hz: *min_cutoff_hz,
                beta: *beta,
                d_cutoff_hz: 1.0,
            };
            Ok(smoothed(take, &sel, Mode::Live, cutoff, |v| {
                oe.run(v, rate)
            }))
        }
        FilterSpec::Spikes {
            half_window,
            threshold_sigma,
            floor_deg,
            joints,
            chains,
        } => {
            let sel = selection(take, joints, chains, "joints", "chains")?;
            let h = Hampel {
                half_window: *half_window,
                threshold_sigma: *threshold_sigma,
                floor: floor_deg.to_radians(),
            };
            Ok(spikes(take, &sel, h, mode))
        }
        FilterSpec::FootLock { .. } | FilterSpec::HandLock { .. } => apply_lock(f, take, mode),
        FilterSpec::RootSmooth { cutoff_hz } => Ok(root_smooth(take, low_pass(*cutoff_hz, 2))),
        FilterSpec::Trim { start_s, end_s } => {
            let (a, b) = frame_range(take, *start_s, *end_s);
            Ok(trimmed(take, a, b))
        }
        FilterSpec::Loop {
            start_s,
            end_s,
            blend_s,
        } => {
            let (a, b) = frame_range(take, *start_s, *end_s);
            Ok(looped(take, a, b, (blend_s * rate).round() as usize))
        }
    }
}

/// A `foot_lock` or `hand_lock`: the limbs it holds and the contacts it looks for.
fn apply_lock(f: &FilterSpec, take: &Take, mode: Mode) -> Result<(Take, Vec<Figure>), MocapError> {
    match f {
        FilterSpec::FootLock {
            feet,
            max_speed_m_s,
            max_height_m,
            min_plant_s,
            blend_s,
        } => {
            let c = Contact {
                max_speed: *max_speed_m_s,
                max_height: *max_height_m,
                min_plant_s: *min_plant_s,
                blend_s: *blend_s,
                max_drift: f64::INFINITY,
            };
            Ok(locked(
                take,
                &legs(take, feet, "feet")?,
                &c,
                mode,
                Limb::Leg,
            ))
        }
        FilterSpec::HandLock {
            hands,
            max_speed_m_s,
            max_drift_m,
            min_plant_s,
            blend_s,
        } => {
            // A hand rests at any height: its speed and how far it creeps say it holds on.
            let c = Contact {
                max_speed: *max_speed_m_s,
                max_height: f64::INFINITY,
                min_plant_s: *min_plant_s,
                blend_s: *blend_s,
                max_drift: *max_drift_m,
            };
            let mut arms = limbs(take, hands, "hands", Limb::Arm)?;
            for a in &mut arms {
                a.pole_ahead = false;
            }
            Ok(locked(take, &arms, &c, mode, Limb::Arm))
        }
        _ => Ok((take.clone(), Vec::new())),
    }
}

/// `take` with its contacts held, with coverage, sliding and the middle joints' peak speed.
fn locked(take: &Take, legs: &[Leg], c: &Contact, mode: Mode, limb: Limb) -> (Take, Vec<Figure>) {
    let (out, f) = foot_lock::lock(take, legs, c, mode);
    let (planted, end, middle) = match limb {
        Limb::Leg => ("a foot planted", "ankle sliding during plants", "knee"),
        Limb::Arm => ("a hand held", "wrist sliding during holds", "elbow"),
    };
    let figs = vec![
        Figure {
            name: format!("frames with {planted} (share of the take)"),
            before: f.coverage,
            after: f.coverage,
        },
        Figure {
            name: format!("{end}, mean (cm/s)"),
            before: f.sliding_before * 100.0,
            after: f.sliding_after * 100.0,
        },
        Figure {
            name: format!("{middle} peak angular speed (degrees/s)"),
            before: f.knee_peak.0.to_degrees(),
            after: f.knee_peak.1.to_degrees(),
        },
    ];
    (out, figs)
}

/// `sel`'s rotations (in `mode`'s rotation space) and moving translations through `run`,
/// with the jitter figures.
fn smoothed(
    take: &Take,
    sel: &[usize],
    mode: Mode,
    cutoff: f64,
    mut run: impl FnMut(&mut [DVec3]),
) -> (Take, Vec<Figure>) {
    let mut out = take.clone();
    map_rotations(&mut out, sel, mode, &mut run);
    map_translations(&mut out, &moving(take, sel), &mut run);
    let figs = jitter_figures(take, &out, sel, cutoff);
    (out, figs)
}

/// Jitter above `cutoff` before and after, and the change below it.
fn jitter_figures(take: &Take, out: &Take, joints: &[usize], cutoff: f64) -> Vec<Figure> {
    vec![
        Figure {
            name: format!("angular acceleration energy above {cutoff} Hz (rad²/s⁴)"),
            before: figures::jitter_energy(take, take, joints, cutoff),
            after: figures::jitter_energy(take, out, joints, cutoff),
        },
        Figure {
            name: format!("largest rotation change below {cutoff} Hz (degrees)"),
            before: 0.0,
            after: figures::low_band_change_deg(take, out, joints, cutoff),
        },
    ]
}

/// Spikes of `sel`'s rotations (and moving translations, at a tenth of the floor in metres) replaced.
fn spikes(take: &Take, sel: &[usize], h: Hampel, mode: Mode) -> (Take, Vec<Figure>) {
    let causal = mode == Mode::Live;
    let mut out = take.clone();
    let mut count = 0;
    map_rotations(&mut out, sel, mode, |v| count += h.remove(v, causal));
    let ht = Hampel {
        floor: h.floor * 0.1,
        ..h
    };
    map_translations(&mut out, &moving(take, sel), |v| {
        count += ht.remove(v, causal)
    });
    let figs = vec![
        Figure {
            name: "spikes replaced (joint-frames)".into(),
            before: 0.0,
            after: count as f64,
        },
        Figure {
            name: "peak angular speed (degrees/s)".into(),
            before: figures::peak_angular_speed_deg(take, sel),
            after: figures::peak_angular_speed_deg(&out, sel),
        },
    ];
    (out, figs)
}

/// The roots' translations through `run`, with their peak acceleration before and after.
fn root_smooth(take: &Take, run: impl Fn(&mut [f64])) -> (Take, Vec<Figure>) {
    let rate = take.rate_hz as f64;
    let roots: Vec<usize> = (0..take.skeleton.joint_count())
        .filter(|&j| take.skeleton.parent(j).is_none())
        .collect();
    let mut out = take.clone();
    map_translations(&mut out, &roots, |v| per_axis(v, &run));
    let accel = |t: &Take| -> f64 {
        let peak = |r: usize| {
            let p = t.translations(r);
            p.windows(3)
                .map(|w| ((w[2] - 2.0 * w[1] + w[0]).as_dvec3() * rate * rate).length())
                .fold(0.0, f64::max)
        };
        roots.iter().map(|&r| peak(r)).fold(0.0, f64::max)
    };
    let fig = Figure {
        name: "peak root acceleration (m/s²)".into(),
        before: accel(take),
        after: accel(&out),
    };
    (out, vec![fig])
}

/// Frames `a..=b` only.
fn trimmed(take: &Take, a: usize, b: usize) -> (Take, Vec<Figure>) {
    let out = Take {
        frames: take.frames[a..=b].to_vec(),
        ..take.clone()
    };
    let frames = Figure {
        name: "frames".into(),
        before: take.frame_count() as f64,
        after: out.frame_count() as f64,
    };
    (out, vec![frames])
}

/// Frames `a..b` as a loop (see `loop_frames`), with the seam before and after.
fn looped(take: &Take, a: usize, b: usize, blend: usize) -> (Take, Vec<Figure>) {
    let all: Vec<usize> = (0..take.skeleton.joint_count()).collect();
    let out = Take {
        frames: loop_frames(take, a, b, blend),
        ..take.clone()
    };
    let range = Take {
        frames: take.frames[a..=b].to_vec(),
        ..take.clone()
    };
    let figs = vec![
        Figure {
            name: "frames".into(),
            before: take.frame_count() as f64,
            after: out.frame_count() as f64,
        },
        Figure {
            name: "seam: last frame to first, largest joint angle (degrees)".into(),
            before: figures::seam_jump_deg(&range, &all),
            after: figures::seam_jump_deg(&out, &all),
        },
        Figure {
            name: "largest joint step between frames (degrees)".into(),
            before: figures::largest_step_deg(take, &all),
            after: figures::largest_step_deg(&out, &all),
        },
    ];
    (out, figs)
}

/// The first and last frame index of `start_s..=end_s`.
fn frame_range(take: &Take, start_s: f64, end_s: f64) -> (usize, usize) {
    let last = take.frame_count() - 1;
    let a = ((start_s * take.rate_hz as f64).round() as usize).min(last);
    let b = ((end_s * take.rate_hz as f64).round() as usize).clamp(a, last);
    (a, b)
}

/// Frames `a..b` (one fewer than the range: frame `b` is where the loop starts again),
/// the last `blend` of them blended into the frames leading up to `a`, or where the range
/// starts the take, into frame `a` itself; roots' translations carry the loop's
/// displacement `p[b] − p[a]`, so the path continues rather than snapping back.
fn loop_frames(
    take: &Take,
    a: usize,
    b: usize,
    blend: usize,
) -> Vec<Vec<rigstream_anim::Transform>> {
    let mut frames: Vec<_> = take.frames[a..b.max(a + 1)].to_vec();
    let len = frames.len();
    let blend = blend.min(len.saturating_sub(1));
    let roots: Vec<usize> = (0..take.skeleton.joint_count())
        .filter(|&j| take.skeleton.parent(j).is_none())
        .collect();
    for i in 0..blend {
        let k = len - blend + i;
        // Where frame `k` would be if the loop's start continued it: `a - (len - k)`.
        let lead = (a + k).checked_sub(len).unwrap_or(a);
        let w = smoothstep((i + 1) as f32 / (blend + 1) as f32);
        for (j, t) in frames[k].iter_mut().enumerate() {
            let target = take.frames[lead][j];
            t.rotation = t.rotation.slerp(target.rotation, w);
            let mut tt = target.translation;
            if roots.contains(&j) {
                tt += take.frames[b][j].translation - take.frames[a][j].translation;
            }
            t.translation = t.translation.lerp(tt, w);
            t.scale = t.scale.lerp(target.scale, w);
        }
    }
    frames
}

fn smoothstep(x: f32) -> f32 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// Each joint of `joints` through its rotation vectors: `f` filters them in place. Offline
/// the vectors are about the joint's mean rotation; live about its first frame's, so no
/// output reads a later frame.
fn map_rotations(take: &mut Take, joints: &[usize], mode: Mode, mut f: impl FnMut(&mut [DVec3])) {
    for &j in joints {
        let rotations = take.rotations(j);
        let track = match mode {
            Mode::Offline => RotationTrack::new(&rotations),
            Mode::Live => RotationTrack::about(rotations[0].as_dquat(), &rotations),
        };
        let mut v = track.vectors.clone();
        f(&mut v);
        for (p, v) in take.frames.iter_mut().zip(v) {
            let q: Quat = track.rotation(v);
            p[j].rotation = q;
        }
    }
}

/// Each joint of `joints` through its translations.
fn map_translations(take: &mut Take, joints: &[usize], mut f: impl FnMut(&mut [DVec3])) {
    for &j in joints {
        let mut v: Vec<DVec3> = take.translations(j).iter().map(|t| t.as_dvec3()).collect();
        f(&mut v);
        for (p, v) in take.frames.iter_mut().zip(v) {
            p[j].translation = Vec3::new(v.x as f32, v.y as f32, v.z as f32);
        }
    }
}

/// `run` on each axis of `v` in turn.
fn per_axis(v: &mut [DVec3], run: &impl Fn(&mut [f64])) {
    for axis in 0..3 {
        let mut c: Vec<f64> = v.iter().map(|x| x[axis]).collect();
        run(&mut c);
        for (x, c) in v.iter_mut().zip(c) {
            x[axis] = c;
        }
    }
}
