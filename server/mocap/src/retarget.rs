//! Retargeting a take onto another humanoid skeleton: each mapped bone of the target gets
//! the source bone's world rotation relative to its rest pose, after a rest alignment that
//! turns the target's rest bone onto the source's rest bone (so a T-pose source drives an
//! A-pose target, and a BVH whose rest pose does not stand drives anything); unmapped target
//! joints keep their rest rotations. The hips travel the source's path scaled by the ratio
//! of leg lengths, its height measured from the ground (the source's lowest foot in the
//! take, the target's rest feet). The hips and chest are aligned by two directions (up the spine, across
//! the thighs or upper arms), every other bone by the one towards its mapped child.
//!
//! In matrices: with `S(t)`, `S₀` the source bone's world rotation at frame t and at rest,
//! `T₀` the target's at rest and `A` the alignment (`A · T₀` points the target bone as `S₀`
//! points the source's), the target bone's world rotation is `G(t) = S(t) · S₀⁻¹ · A · T₀`.

use std::collections::BTreeMap;

use rigstream_anim::glam::{DMat3, DQuat, DVec3};
use rigstream_anim::{Skeleton, Transform};

use crate::bone_map::BoneMap;
use crate::{MocapError, Take};

/// The child bone whose direction a bone is aligned by.
const NEXT: [(&str, &[&str]); 16] = [
    ("Spine", &["Chest", "Neck", "Head"]),
    ("Chest", &["Neck", "Head"]),
    ("Neck", &["Head"]),
    ("LeftUpperLeg", &["LeftLowerLeg"]),
    ("LeftLowerLeg", &["LeftFoot"]),
    ("LeftFoot", &["LeftToes"]),
    ("RightUpperLeg", &["RightLowerLeg"]),
    ("RightLowerLeg", &["RightFoot"]),
    ("RightFoot", &["RightToes"]),
    ("LeftShoulder", &["LeftUpperArm"]),
    ("LeftUpperArm", &["LeftLowerArm"]),
    ("LeftLowerArm", &["LeftHand"]),
    ("RightShoulder", &["RightUpperArm"]),
    ("RightUpperArm", &["RightLowerArm"]),
    ("RightLowerArm", &["RightHand"]),
    ("Hips", &["Spine", "Chest", "Neck", "Head"]),
];

/// World rotations and positions of every joint of one pose, in f64.
fn globals(sk: &Skeleton, pose: &[Transform]) -> (Vec<DQuat>, Vec<DVec3>) {
    let n = sk.joint_count();
    let (mut rot, mut pos) = (vec![DQuat::IDENTITY; n], vec![DVec3::ZERO; n]);
    for j in 0..n {
        let t = &pose[j];
        let (pr, pp) = sk
            .parent(j)
            .map_or((DQuat::IDENTITY, DVec3::ZERO), |p| (rot[p], pos[p]));
        pos[j] = pp + pr * (t.translation.as_dvec3());
        rot[j] = (pr * t.rotation.as_dquat()).normalize();
    }
    (rot, pos)
}

/// The rotation whose frame has `primary` as its x axis and `secondary` (made orthogonal)
/// as its y axis.
fn frame(primary: DVec3, secondary: DVec3) -> DQuat {
    let x = primary.normalize_or_zero();
    let y = (secondary - x * secondary.dot(x)).normalize_or_zero();
    if x == DVec3::ZERO || y == DVec3::ZERO {
        return DQuat::IDENTITY;
    }
    DQuat::from_mat3(&DMat3::from_cols(x, y, x.cross(y))).normalize()
}

/// How a bone is aimed in one pose: towards its mapped child, and for the hips and chest
/// also across the body.
struct Aim {
    child: Option<usize>,
    across: Option<(usize, usize)>,
}

/// The two skeletons' maps and rest positions, which choose each bone's aim.
struct Pair<'a> {
    smap: &'a BoneMap,
    tmap: &'a BoneMap,
    src_rest: &'a [DVec3],
    tgt_rest: &'a [DVec3],
}

impl Pair<'_> {
    /// The child bone `bone` aims at: the first in its list that both skeletons map at a
    /// real distance at rest (5 % of the hips-to-head length or more: BVH rigs put some
    /// joints on top of each other, CMU's LowerBack on its Hips, whose direction means nothing).
    fn aim_child(&self, bone: &str) -> Option<&'static str> {
        let far = |map: &BoneMap, rest: &[DVec3], c: &str| -> bool {
            let (Some(b), Some(c)) = (map.get(bone), map.get(c)) else {
                return false;
            };
            let size = match (map.get("Hips"), map.get("Head")) {
                (Some(h), Some(d)) => rest[h].distance(rest[d]),
                _ => 0.0,
            };
            rest[b].distance(rest[c]) >= 0.05 * size && rest[b].distance(rest[c]) > 1e-9
        };
        let (_, next) = NEXT.iter().find(|(b, _)| *b == bone)?;
        next.iter()
            .copied()
            .find(|c| far(self.smap, self.src_rest, c) && far(self.tmap, self.tgt_rest, c))
    }
}

impl Aim {
    /// `bone`'s aim on the skeleton of `map`, at `child` (see [`Pair::aim_child`]).
    fn of(bone: &str, map: &BoneMap, child: Option<&str>) -> Self {
        let child = child.and_then(|c| map.get(c));
        let across = match bone {
            "Hips" => map.get("LeftUpperLeg").zip(map.get("RightUpperLeg")),
            "Chest" => map.get("LeftUpperArm").zip(map.get("RightUpperArm")),
            _ => None,
        };
        Self { child, across }
    }

    /// The rotation that turns `target`'s aim (at `t`, in `tgt_pos`) onto this one's (at
    /// `s`, in `src_pos`): by two directions (a frame) for the hips and chest, by the
    /// shortest arc for a bone aimed by one, which adds no twist about it.
    fn align(
        &self,
        target: &Aim,
        (s, src_pos): (usize, &[DVec3]),
        (t, tgt_pos): (usize, &[DVec3]),
    ) -> Option<DQuat> {
        let (sc, tc) = (self.child?, target.child?);
        let (sd, td) = (src_pos[sc] - src_pos[s], tgt_pos[tc] - tgt_pos[t]);
        Some(match (self.across, target.across) {
            (Some((sl, sr)), Some((tl, tr))) => {
                frame(sd, src_pos[sl] - src_pos[sr])
                    * frame(td, tgt_pos[tl] - tgt_pos[tr]).inverse()
            }
            _ => DQuat::from_rotation_arc(td.normalize_or_zero(), sd.normalize_or_zero()),
        })
    }
}

/// One retargeted bone: its target joint, the source joint driving it, and `S₀⁻¹ · A · T₀`.
struct Driven {
    target: usize,
    source: usize,
    offset: DQuat,
    /// The source child the bone aims at, and the rest direction to it in the source
    /// bone's own frame: joints between them that the map leaves out still move it, so each
    /// frame turns the rotation by the arc from where `S(t)` alone would point onto where
    /// the child is.
    aim: Option<(usize, DVec3)>,
}

/// What a retarget measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RetargetFigures {
    /// Bones mapped on both skeletons.
    pub bones: usize,
    /// The largest angle between a mapped bone's world direction on the target and on the
    /// source, over frames, degrees.
    pub direction_max_deg: f64,
    /// Target leg length over source leg length (the hips' path is scaled by it).
    pub scale: f64,
}

/// `take` on `target` (its rest pose, `target_overrides` and `source_overrides` mapping
/// bones the names and structure do not find).
///
/// # Errors
/// [`MocapError::Unmappable`] or [`MocapError::UnknownJoint`] from either bone map.
pub fn retarget(
    take: &Take,
    target: &Skeleton,
    source_overrides: &BTreeMap<String, String>,
    target_overrides: &BTreeMap<String, String>,
) -> Result<(Take, RetargetFigures), MocapError> {
    // Stage 1: both bone maps and rest poses.
    let smap = BoneMap::new(&take.skeleton, source_overrides)?;
    let tmap = BoneMap::new(target, target_overrides)?;
    let src_rest = globals(&take.skeleton, take.skeleton.rest_pose());
    let tgt_rest = globals(target, target.rest_pose());
    let pair = Pair {
        smap: &smap,
        tmap: &tmap,
        src_rest: &src_rest.1,
        tgt_rest: &tgt_rest.1,
    };
    // Stage 2: each mapped bone's rest alignment.
    let driven = drive(&pair, target, &src_rest, &tgt_rest);
    // Stage 3: the hips' path, scaled by leg length, heights from the ground.
    let leg = |map: &BoneMap, pos: &[DVec3]| -> f64 {
        let (Some(u), Some(l), Some(f)) = (
            map.get("LeftUpperLeg"),
            map.get("LeftLowerLeg"),
            map.get("LeftFoot"),
        ) else {
            return 1.0;
        };
        pos[u].distance(pos[l]) + pos[l].distance(pos[f])
    };
    let scale = leg(&tmap, &tgt_rest.1) / leg(&smap, &src_rest.1).max(1e-9);
    let posed: Vec<(Vec<DQuat>, Vec<DVec3>)> = take
        .frames
        .iter()
        .map(|p| globals(&take.skeleton, p))
        .collect();
    let path = hips_path(&pair, &posed, scale);
    // Stage 4: every frame posed on the target.
    let t_hips = tmap.get("Hips").unwrap_or(0);
    let frames = posed
        .iter()
        .zip(path)
        .map(|((srot, spos), hips_at)| pose_target(target, &driven, (srot, spos), t_hips, hips_at))
        .collect();
    let out = Take {
        skeleton: target.clone(),
        rate_hz: take.rate_hz,
        frames,
    };
    let direction_max_deg = direction_error(take, &out, &pair);
    Ok((
        out,
        RetargetFigures {
            bones: driven.len(),
            direction_max_deg,
            scale,
        },
    ))
}

/// Each bone both maps have, with `S₀⁻¹ · A · T₀` and its aim. A turns the target's rest aim
/// onto the source's; a bone without an aim (the head, the hands, feet without toes) takes
/// the alignment of its nearest aimed ancestor, so it keeps its rest pose relative to it.
fn drive(
    pair: &Pair<'_>,
    target: &Skeleton,
    (src_rot, src_pos): &(Vec<DQuat>, Vec<DVec3>),
    (tgt_rot, tgt_pos): &(Vec<DQuat>, Vec<DVec3>),
) -> Vec<Driven> {
    let (smap, tmap) = (pair.smap, pair.tmap);
    let mut aligns: BTreeMap<usize, DQuat> = BTreeMap::new();
    let mut aims: BTreeMap<usize, Option<(usize, DVec3)>> = BTreeMap::new();
    for (&bone, &t) in &tmap.joints {
        let Some(s) = smap.get(bone) else { continue };
        let child = pair.aim_child(bone);
        let (sa, ta) = (Aim::of(bone, smap, child), Aim::of(bone, tmap, child));
        if let Some(a) = sa.align(&ta, (s, src_pos), (t, tgt_pos)) {
            aligns.insert(t, a);
        }
        let aim = sa.child.map(|c| {
            (
                c,
                src_rot[s].inverse() * (src_pos[c] - src_pos[s]).normalize_or_zero(),
            )
        });
        aims.insert(t, aim);
    }
    let mut driven = Vec::new();
    for (&bone, &t) in &tmap.joints {
        let Some(s) = smap.get(bone) else { continue };
        let mut up = Some(t);
        let align = loop {
            match up {
                Some(j) if aligns.contains_key(&j) => break aligns[&j],
                Some(j) => up = target.parent(j),
                None => break DQuat::IDENTITY,
            }
        };
        let offset = src_rot[s].inverse() * align * tgt_rot[t];
        driven.push(Driven {
            target: t,
            source: s,
            offset,
            aim: aims.get(&t).copied().flatten(),
        });
    }
    driven.sort_by_key(|d| d.target);
    driven
}

/// Where the target's hips go each frame: the source's path scaled by `scale`, heights
/// taken from the ground (the lowest a source foot gets in the take: a BVH's rest pose
/// floats, its root at 0 and the feet below; the target's rest feet).
fn hips_path(pair: &Pair<'_>, posed: &[(Vec<DQuat>, Vec<DVec3>)], scale: f64) -> Vec<DVec3> {
    let feet = |map: &BoneMap| {
        [map.get("LeftFoot"), map.get("RightFoot")]
            .into_iter()
            .flatten()
            .collect::<Vec<_>>()
    };
    let src_ground = posed
        .iter()
        .flat_map(|(_, p)| feet(pair.smap).into_iter().map(move |f| p[f].y))
        .fold(f64::INFINITY, f64::min);
    let tgt_ground = feet(pair.tmap)
        .iter()
        .map(|&f| pair.tgt_rest[f].y)
        .fold(f64::INFINITY, f64::min);
    let s_hips = pair.smap.get("Hips").unwrap_or(0);
    posed
        .iter()
        .map(|(_, spos)| {
            let s = spos[s_hips];
            DVec3::new(
                s.x * scale,
                tgt_ground + (s.y - src_ground) * scale,
                s.z * scale,
            )
        })
        .collect()
}

/// The target's local pose from the driven bones' world rotations (others at rest), the
/// hips placed at `hips_at`.
fn pose_target(
    target: &Skeleton,
    driven: &[Driven],
    (srot, spos): (&[DQuat], &[DVec3]),
    hips: usize,
    hips_at: DVec3,
) -> Vec<Transform> {
    let mut local = target.rest_pose().to_vec();
    let n = target.joint_count();
    let (mut rot, mut pos) = (vec![DQuat::IDENTITY; n], vec![DVec3::ZERO; n]);
    let mut d = driven.iter().peekable();
    for j in 0..n {
        let (pr, pp) = target
            .parent(j)
            .map_or((DQuat::IDENTITY, DVec3::ZERO), |p| (rot[p], pos[p]));
        if let Some(dr) = d.next_if(|dr| dr.target == j) {
            let turn = dr.aim.map_or(DQuat::IDENTITY, |(c, dir)| {
                let now = (spos[c] - spos[dr.source]).normalize_or_zero();
                let rigid = srot[dr.source] * dir;
                if now == DVec3::ZERO || rigid == DVec3::ZERO {
                    DQuat::IDENTITY
                } else {
                    DQuat::from_rotation_arc(rigid, now)
                }
            });
            let world = (turn * srot[dr.source] * dr.offset).normalize();
            local[j].rotation = (pr.inverse() * world).normalize().as_quat();
        }
        if j == hips {
            local[j].translation = (pr.inverse() * (hips_at - pp)).as_vec3();
        }
        pos[j] = pp + pr * local[j].translation.as_dvec3();
        rot[j] = (pr * local[j].rotation.as_dquat()).normalize();
    }
    local
}

/// The largest angle between each mapped bone's direction (to the child it aims at) on the
/// target and on the source, over every frame, degrees.
fn direction_error(source: &Take, target: &Take, pair: &Pair<'_>) -> f64 {
    let mut worst = 0.0f64;
    for (s_pose, t_pose) in source.frames.iter().zip(&target.frames) {
        let (_, sp) = globals(&source.skeleton, s_pose);
        let (_, tp) = globals(&target.skeleton, t_pose);
        for (bone, _) in NEXT {
            let Some(c) = pair.aim_child(bone) else {
                continue;
            };
            let (Some(sb), Some(tb), Some(sc), Some(tc)) = (
                pair.smap.get(bone),
                pair.tmap.get(bone),
                pair.smap.get(c),
                pair.tmap.get(c),
            ) else {
                continue;
            };
            let (sd, td) = (sp[sc] - sp[sb], tp[tc] - tp[tb]);
            if sd.length() > 1e-9 && td.length() > 1e-9 {
                worst = worst.max(sd.angle_between(td).to_degrees());
            }
        }
    }
    worst
}
