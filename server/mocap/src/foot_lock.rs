//! Foot contacts and foot locking: a foot is planted while its joint (the ankle) is slow and
//! near the lowest height that foot reaches in the take; during a plant the leg's two-bone
//! IK (hip, knee, ankle) holds the ankle on one spot, and the change fades in and out over
//! the frames beside the plant, so the leg never snaps (after Kovar, Schreiner and Gleicher,
//! "Footskate cleanup for motion capture editing", 2002: plants held exactly, adjustments
//! blended into neighbouring frames). The ankle keeps its animated world rotation.
//!
//! Offline the spot is the mean of the ankle's positions over the plant; live it is where
//! the ankle was when the plant began (no later frame is read), and a plant is seen only
//! from the frames so far.

use rigstream_anim::glam::{Affine3A, DQuat, DVec3, Quat, Vec3};
use rigstream_anim::{Skeleton, Transform, local_to_model};

use crate::{Mode, Take};

/// The fixed thresholds of contact detection and the lock's blend.
#[derive(Debug, Clone, Copy)]
pub struct Contact {
    /// Fastest an ankle may move and count as planted, m/s.
    pub max_speed: f64,
    /// Highest above the foot's lowest point in the take it may be and count as planted, m.
    pub max_height: f64,
    /// Shortest plant kept, s (shorter slow spells are passing, not standing).
    pub min_plant_s: f64,
    /// Frames over which a lock fades in before a plant and out after it, s.
    pub blend_s: f64,
    /// Farthest the joint may move from where a contact began and still be in it, m (a
    /// hand that creeps away has let go; feet: unbounded, their height says it).
    pub max_drift: f64,
}

/// One foot: the ankle joint and the two above it (knee, hip).
#[derive(Debug, Clone, Copy)]
pub struct Leg {
    /// Upper leg (hip) joint.
    pub hip: usize,
    /// Knee joint.
    pub knee: usize,
    /// Ankle joint, the one held.
    pub ankle: usize,
    /// Whether the bend leans towards where the joint's first child points when the limb
    /// straightens (a knee over the toes); an arm's elbow keeps its animated plane.
    pub pole_ahead: bool,
}

impl Leg {
    /// The leg ending at `ankle`: its parent and grandparent, or `None` without them.
    pub fn of(skeleton: &Skeleton, ankle: usize) -> Option<Self> {
        let knee = skeleton.parent(ankle)?;
        let hip = skeleton.parent(knee)?;
        Some(Self {
            hip,
            knee,
            ankle,
            pole_ahead: true,
        })
    }
}

/// Every frame's model-space joint positions.
fn positions(take: &Take) -> Vec<Vec<Vec3>> {
    let sk = &take.skeleton;
    let mut model = vec![Affine3A::IDENTITY; sk.joint_count()];
    take.frames
        .iter()
        .map(|p| {
            let _ = local_to_model(sk, p, &Affine3A::IDENTITY, &mut model);
            model.iter().map(|m| Vec3::from(m.translation)).collect()
        })
        .collect()
}

/// The ankle's speed at each frame, m/s: central differences offline, backward live.
fn speeds(path: &[Vec3], rate: f64, mode: Mode) -> Vec<f64> {
    let n = path.len();
    (0..n)
        .map(|t| {
            let (a, b) = match mode {
                Mode::Offline => (t.saturating_sub(1), (t + 1).min(n - 1)),
                Mode::Live => (t.saturating_sub(1), t),
            };
            if a == b {
                return 0.0;
            }
            (path[b] - path[a]).length() as f64 * rate / (b - a) as f64
        })
        .collect()
}

/// The plants of one ankle path: inclusive frame ranges.
pub fn plants(path: &[Vec3], rate: f64, c: &Contact, mode: Mode) -> Vec<(usize, usize)> {
    let lowest = match mode {
        Mode::Offline => path.iter().map(|p| p.y).fold(f32::INFINITY, f32::min),
        // Live: the lowest so far is read frame by frame below.
        Mode::Live => f32::INFINITY,
    };
    let v = speeds(path, rate, mode);
    let mut low_so_far = f32::INFINITY;
    let slow: Vec<bool> = (0..path.len())
        .map(|t| {
            low_so_far = low_so_far.min(path[t].y);
            let floor = if mode == Mode::Live {
                low_so_far
            } else {
                lowest
            };
            v[t] <= c.max_speed && ((path[t].y - floor) as f64) <= c.max_height
        })
        .collect();
    let min_len = (c.min_plant_s * rate).ceil() as usize;
    let mut out = Vec::new();
    let mut t = 0;
    let mut prev_drifted = false;
    while t < slow.len() {
        if !slow[t] {
            t += 1;
            continue;
        }
        let s = t;
        while t < slow.len() && slow[t] && f64::from(path[t].distance(path[s])) <= c.max_drift {
            t += 1;
        }
        let drifted = t < slow.len() && slow[t];
        match mode {
            // A gap shorter than a plant between two slow spells is one plant (a frame or
            // two of noise over the thresholds); a spell ended by drifting stands alone.
            Mode::Offline => match out.last_mut() {
                Some((_, e)) if s - *e <= min_len.max(2) && !prev_drifted => *e = t - 1,
                _ => out.push((s, t - 1)),
            },
            // Live, a plant is known once it has lasted `min_len` frames: it is held from
            // then on (frames before were already sent), and gaps are not filled.
            Mode::Live => {
                let confirmed = s + min_len.max(2) - 1;
                if confirmed < t {
                    out.push((confirmed, t - 1));
                }
            }
        }
        prev_drifted = drifted;
    }
    if mode == Mode::Offline {
        out.retain(|&(s, e)| e + 1 - s >= min_len.max(2));
    }
    out
}

/// How much of the leg's reach a held ankle may need: past it the knee is nearly straight,
/// and holding the foot there would snap the knee when the lock lets go.
const REACH_SHARE: f32 = 0.98;

/// Where the ankle is held during a plant: the mean of its positions offline, where the
/// plant began live.
fn spot(path: &[Vec3], (s, e): (usize, usize), mode: Mode) -> Vec3 {
    match mode {
        Mode::Offline => {
            let sum: DVec3 = path[s..=e].iter().map(|p| p.as_dvec3()).sum();
            (sum / (e - s + 1) as f64).as_vec3()
        }
        Mode::Live => path[s],
    }
}

/// Plants cut to the frames whose hip can reach the plant's spot within [`REACH_SHARE`] of
/// the leg's length (the heel rising at the end of a stance is not standing): offline the
/// ends are trimmed and the spot found again until they hold; live a plant ends at its
/// first frame out of reach. Plants left shorter than `min_len` are dropped.
fn within_reach(
    found: Vec<(usize, usize)>,
    path: &[Vec3],
    pos: &[Vec<Vec3>],
    leg: &Leg,
    mode: Mode,
    min_len: usize,
) -> Vec<(usize, usize)> {
    let reachable = |t: usize, at: Vec3| {
        let reach = pos[t][leg.hip].distance(pos[t][leg.knee])
            + pos[t][leg.knee].distance(pos[t][leg.ankle]);
        pos[t][leg.hip].distance(at) <= REACH_SHARE * reach
    };
    let mut out = Vec::new();
    for (mut s, mut e) in found {
        match mode {
            Mode::Live => {
                let at = path[s];
                if let Some(off) = (s..=e).find(|&t| !reachable(t, at)) {
                    e = off.saturating_sub(1).max(s);
                }
            }
            Mode::Offline => {
                for _ in 0..8 {
                    let at = spot(path, (s, e), mode);
                    let (s0, e0) = (s, e);
                    while s < e && !reachable(s, at) {
                        s += 1;
                    }
                    while e > s && !reachable(e, at) {
                        e -= 1;
                    }
                    if (s, e) == (s0, e0) {
                        break;
                    }
                }
            }
        }
        let long_enough = mode == Mode::Live || e + 1 - s >= min_len;
        let at = spot(path, (s, e), mode);
        if long_enough && (s..=e).all(|t| reachable(t, at)) {
            out.push((s, e));
        }
    }
    out
}

/// What [`lock`] measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LockFigures {
    /// Frames with at least one foot planted, as a share of the take.
    pub coverage: f64,
    /// Mean ankle speed over planted frames before the lock, m/s.
    pub sliding_before: f64,
    /// The same after it.
    pub sliding_after: f64,
    /// Fastest a knee turns between two frames, before and after, rad/s.
    pub knee_peak: (f64, f64),
}

/// `take` with every leg's plants held; and the figures.
pub fn lock(take: &Take, legs: &[Leg], c: &Contact, mode: Mode) -> (Take, LockFigures) {
    let rate = take.rate_hz as f64;
    let before = positions(take);
    let mut out = take.clone();
    let blend = (c.blend_s * rate).round() as usize;
    let mut planted_any = vec![false; take.frame_count()];
    let mut leg_plants = Vec::new();
    for leg in legs {
        let path: Vec<Vec3> = before.iter().map(|p| p[leg.ankle]).collect();
        let min_len = ((c.min_plant_s * rate).ceil() as usize).max(2);
        let found = within_reach(
            plants(&path, rate, c, mode),
            &path,
            &before,
            leg,
            mode,
            min_len,
        );
        for &(s, e) in &found {
            planted_any[s..=e].iter_mut().for_each(|p| *p = true);
        }
        // Inside plants the ankle is held exactly; beside them the hip and knee carry the
        // correction of the plant's nearest frame, faded (so the knee turns no faster than
        // the correction's size over the blend).
        let mut corrections = Vec::with_capacity(found.len());
        for &(s, e) in &found {
            let at = spot(&path, (s, e), mode);
            for t in s..=e {
                hold(&out.skeleton, &mut out.frames[t], leg, at);
            }
            let of = |t: usize| Correction::between(&take.frames[t], &out.frames[t], leg);
            corrections.push((of(s), of(e)));
        }
        for (t, fade) in fades(&found, blend, take.frame_count(), mode)
            .into_iter()
            .enumerate()
        {
            if let Some((i, at_start, w)) = fade {
                let (first, last) = corrections[i];
                let corr = if at_start { first } else { last };
                corr.apply(&out.skeleton, &mut out.frames[t], leg, w);
            }
        }
        leg_plants.push((*leg, found));
    }
    let after = positions(&out);
    let sliding = |pos: &[Vec<Vec3>]| {
        let (mut sum, mut n) = (0.0, 0usize);
        for (leg, found) in &leg_plants {
            for &(s, e) in found {
                for t in s..e {
                    sum += (pos[t + 1][leg.ankle] - pos[t][leg.ankle]).length() as f64 * rate;
                    n += 1;
                }
            }
        }
        if n == 0 { 0.0 } else { sum / n as f64 }
    };
    let knee_peak = |t: &Take| {
        legs.iter()
            .map(|l| {
                t.rotations(l.knee)
                    .windows(2)
                    .map(|w| w[0].angle_between(w[1]) as f64 * rate)
                    .fold(0.0, f64::max)
            })
            .fold(0.0, f64::max)
    };
    let figures = LockFigures {
        coverage: planted_any.iter().filter(|p| **p).count() as f64
            / take.frame_count().max(1) as f64,
        sliding_before: sliding(&before),
        sliding_after: sliding(&after),
        knee_peak: (knee_peak(take), knee_peak(&out)),
    };
    (out, figures)
}

/// Per frame outside the plants, the strongest fade reaching it: the plant's index, whether
/// it is that plant's fade-in (before its start) or fade-out, and the weight (smoothstep,
/// 1 at the plant, 0 `blend + 1` frames away). Live there are no fade-ins.
fn fades(
    found: &[(usize, usize)],
    blend: usize,
    n: usize,
    mode: Mode,
) -> Vec<Option<(usize, bool, f32)>> {
    let mut out: Vec<Option<(usize, bool, f32)>> = vec![None; n];
    let mut planted = vec![false; n];
    for &(s, e) in found {
        planted[s..=e].iter_mut().for_each(|p| *p = true);
    }
    let inside = |t: usize| planted[t];
    for (i, &(s, e)) in found.iter().enumerate() {
        for k in 1..=blend {
            let w = smoothstep(1.0 - k as f32 / (blend + 1) as f32);
            let mut put = |t: usize, at_start: bool| {
                if !inside(t) && out[t].is_none_or(|(_, _, w0)| w0 < w) {
                    out[t] = Some((i, at_start, w));
                }
            };
            if mode == Mode::Offline && s >= k {
                put(s - k, true);
            }
            if e + k < n {
                put(e + k, false);
            }
        }
    }
    out
}

/// How a hold turned a leg's hip and knee at one frame (local rotation deltas).
#[derive(Debug, Clone, Copy)]
struct Correction {
    hip: Quat,
    knee: Quat,
}

impl Correction {
    /// `held`'s leg against `animated`'s: `animated⁻¹ · held` per joint.
    fn between(animated: &[Transform], held: &[Transform], leg: &Leg) -> Self {
        let d = |j: usize| (animated[j].rotation.inverse() * held[j].rotation).normalize();
        Self {
            hip: d(leg.hip),
            knee: d(leg.knee),
        }
    }

    /// `w` of the correction applied on top of `pose`'s own leg, the ankle's world rotation
    /// kept.
    fn apply(&self, sk: &Skeleton, pose: &mut [Transform], leg: &Leg, w: f32) {
        let (ankle_rot, _) = global(sk, pose, leg.ankle);
        let part = |q: Quat| Quat::IDENTITY.slerp(q, w);
        pose[leg.hip].rotation = (pose[leg.hip].rotation * part(self.hip)).normalize();
        pose[leg.knee].rotation = (pose[leg.knee].rotation * part(self.knee)).normalize();
        let (parent, _) = global(sk, pose, leg.knee);
        pose[leg.ankle].rotation = (parent.inverse() * ankle_rot).normalize().as_quat();
    }
}

fn smoothstep(x: f32) -> f32 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// Moves `leg` of one frame's pose so its ankle is at `target`, keeping the ankle's world
/// rotation.
fn hold(sk: &Skeleton, pose: &mut [Transform], leg: &Leg, target: Vec3) {
    let (ankle_rot, now) = global(sk, pose, leg.ankle);
    // The bend plane through a pole ahead of the knee, where the toes point (the animated
    // knee alone leaves the plane undefined when the leg is straight, and the knee flips).
    let toe = (0..sk.joint_count())
        .find(|&j| sk.parent(j) == Some(leg.ankle))
        .filter(|_| leg.pole_ahead);
    let ahead = toe
        .map(|t| global(sk, pose, t).1 - now)
        .map(|d| DVec3::new(d.x, 0.0, d.z).normalize_or_zero())
        .unwrap_or(DVec3::ZERO);
    two_bone(sk, pose, leg, target.as_dvec3(), ahead);
    let (parent, _) = global(sk, pose, leg.knee);
    let local = (parent.inverse() * ankle_rot).normalize();
    pose[leg.ankle].rotation = local.as_quat();
}

/// Joint `j`'s world rotation and position in f64, from the roots down (the joints' scales
/// are taken as 1: mocap rigs have none).
fn global(sk: &Skeleton, pose: &[Transform], j: usize) -> (DQuat, DVec3) {
    let mut chain = vec![j];
    while let Some(p) = sk.parent(*chain.last().unwrap_or(&j)) {
        chain.push(p);
    }
    let (mut rot, mut pos) = (DQuat::IDENTITY, DVec3::ZERO);
    for &k in chain.iter().rev() {
        pos += rot * pose[k].translation.as_dvec3();
        rot = (rot * pose[k].rotation.as_dquat()).normalize();
    }
    (rot, pos)
}

/// Two-bone IK in f64 (the service's solver works in f32, whose `acos` near a straight leg
/// leaves a few tenths of a millimetre, and sliding is measured frame to frame): the knee
/// placed by the law of cosines in the plane of the target and `ahead` (or the animated
/// knee), the hip turned by the shortest arc onto it, then the knee onto the target.
fn two_bone(sk: &Skeleton, pose: &mut [Transform], leg: &Leg, target: DVec3, ahead: DVec3) {
    let (ga, a) = global(sk, pose, leg.hip);
    let (gb, b) = global(sk, pose, leg.knee);
    let (_, c) = global(sk, pose, leg.ankle);
    let (lab, lcb) = (a.distance(b), b.distance(c));
    let to = target - a;
    if lab < 1e-9 || lcb < 1e-9 || to.length() < 1e-9 {
        return;
    }
    let eps = 1e-9 * (lab + lcb);
    let lat = to.length().clamp((lab - lcb).abs() + eps, lab + lcb - eps);
    let u = to / to.length();
    // The animated bend plane, leaning towards `ahead` as the animated knee straightens
    // (where its own plane is undefined); continuous, so the knee never flips sides.
    let bent = (b - a) - u * (b - a).dot(u);
    let plane = bent + ahead * (0.05 * lab);
    let v = (plane - u * plane.dot(u)).normalize_or_zero();
    let v = if v == DVec3::ZERO {
        u.any_orthonormal_vector()
    } else {
        v
    };
    let cos_hip = ((lab * lab + lat * lat - lcb * lcb) / (2.0 * lab * lat)).clamp(-1.0, 1.0);
    let knee = a + lab * (cos_hip * u + (1.0 - cos_hip * cos_hip).sqrt() * v);
    let ankle = a + lat * u;
    let turn_hip = DQuat::from_rotation_arc((b - a) / lab, (knee - a) / lab);
    let moved_shin = turn_hip * (c - b);
    let turn_knee = DQuat::from_rotation_arc(moved_shin / lcb, (ankle - knee).normalize());
    let ga2 = (turn_hip * ga).normalize();
    let gb2 = (turn_knee * turn_hip * gb).normalize();
    let parent = sk
        .parent(leg.hip)
        .map_or(DQuat::IDENTITY, |p| global(sk, pose, p).0);
    pose[leg.hip].rotation = (parent.inverse() * ga2).normalize().as_quat();
    pose[leg.knee].rotation = (ga2.inverse() * gb2).normalize().as_quat();
}
