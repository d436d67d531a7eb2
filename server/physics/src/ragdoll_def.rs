//! The ragdoll builder: from a skeleton (and, when there is one, its skinned mesh) to rigid
//! bodies, shapes, masses and limited joints ([`RagdollDef`]), shared by every character of
//! an asset.

use rigstream_anim::glam::{Affine3A, Quat, Vec3};
use rigstream_anim::{NO_PARENT, Skeleton, local_to_model};

use crate::PhysicsError;
use crate::profile::{JointLimits, Overrides, Role, Side, side_of};

/// The body mass when an asset names none, kg.
pub const DEFAULT_MASS_KG: f32 = 70.0;

/// One rigid body of a ragdoll. Lengths are in model units (metres for the bundled assets);
/// a character placed with a scale multiplies them.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct BodyDef {
    /// The lead joint's name.
    pub name: String,
    /// What part of the body it is.
    pub role: Role,
    /// Left or right, for limbs.
    pub side: Option<Side>,
    /// The joint whose frame the body follows (its orientation is written back to it).
    pub lead: u16,
    /// The parent body (None for the root body).
    pub parent: Option<u16>,
    /// Depth in the body tree (root 0).
    pub depth: u16,
    /// Every skeleton joint this body carries (lead first; merged joints after).
    pub joints: Vec<u16>,
    /// Capsule radius.
    pub radius: f32,
    /// Capsule half height (of the cylinder part).
    pub half_height: f32,
    /// Capsule centre in the lead joint's frame.
    pub shape_offset: Vec3,
    /// Capsule orientation in the lead joint's frame (its axis is the rotated y axis).
    pub shape_rotation: Quat,
    /// Mass in kg.
    pub mass: f32,
    /// The joint to the parent body.
    pub limits: JointLimits,
    /// The joint frame's orientation in model space at the build pose (x: twist axis or
    /// hinge), before fitting to the motion.
    pub joint_frame: Quat,
    /// The joint frame in the parent body's frame (limits are measured between this and
    /// [`BodyDef::frame_child`]).
    pub frame_parent: Quat,
    /// The joint frame in this body's frame.
    pub frame_child: Quat,
    /// Whether the body's vertices (true) or its bone length (false) sized it.
    pub from_mesh: bool,
}

/// A ragdoll description for one rig.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct RagdollDef {
    /// Bodies, parents first; body 0 is the root (pelvis).
    pub bodies: Vec<BodyDef>,
    /// For each skeleton joint, the body carrying it (None above the root body).
    pub body_of_joint: Vec<Option<u16>>,
    /// The rig's size (largest extent of the build pose), model units.
    pub size: f32,
    /// The character's forward direction in model space at the build pose.
    pub forward: Vec3,
    /// Whether the humanoid profile recognised the rig (false: generic bodies).
    pub humanoid: bool,
    /// Soft limits (stiffness, damping), if chosen.
    pub soft_limits: Option<[f32; 2]>,
    /// Build-pose model transforms of every joint (rest pose).
    pub build_pose: Vec<Affine3A>,
}

/// What the builder reads besides the skeleton.
#[derive(Debug, Clone, Default)]
pub struct RigInput {
    /// Joints that may carry bodies (glTF: skin joints; BVH: joints but not End Sites).
    /// Empty means every joint.
    pub candidates: Vec<bool>,
    /// Skinned vertices at the rest pose in model space, each with its heaviest joint.
    pub points: Vec<(Vec3, u16)>,
    /// Sample poses (local transforms) of the asset's clips: knee and elbow hinge axes and
    /// ranges are fitted to how the clips actually bend them. May be empty.
    pub motion: Vec<Vec<rigstream_anim::Transform>>,
}

impl RigInput {
    /// `per_clip` poses sampled evenly over each of (at most 8 of) `clips`: what
    /// [`RigInput::motion`] fits hinges and limits to.
    pub fn sample_motion(
        skeleton: &Skeleton,
        clips: &[rigstream_anim::Clip],
        per_clip: usize,
    ) -> Vec<Vec<rigstream_anim::Transform>> {
        let mut out = Vec::new();
        for clip in clips.iter().take(8) {
            let mut cursor = rigstream_anim::SamplingCursor::new(clip);
            let mut morph = vec![0.0; skeleton.morph_weight_count()];
            for k in 0..per_clip {
                let mut pose = skeleton.rest_pose().to_vec();
                let t = clip.duration() * k as f32 / per_clip.max(1) as f32;
                if rigstream_anim::sample_clip(
                    clip,
                    skeleton,
                    t,
                    &mut cursor,
                    &mut pose,
                    &mut morph,
                )
                .is_ok()
                {
                    out.push(pose);
                }
            }
        }
        out
    }
}

impl RagdollDef {
    /// Builds the ragdoll of `skeleton` in the build pose `pose` (local transforms: a glTF's
    /// rest pose, a BVH's first frame, since BVH rest poses need not be standing), which
    /// also centres the joint limits.
    ///
    /// # Errors
    /// [`PhysicsError::Rig`] for a rig with no candidate joint or no extent,
    /// [`PhysicsError::UnknownJoint`] for an override naming a joint the rig lacks.
    pub fn build(
        skeleton: &Skeleton,
        pose: &[rigstream_anim::Transform],
        input: &RigInput,
        overrides: &Overrides,
    ) -> Result<Self, PhysicsError> {
        let n = skeleton.joint_count();
        let cand = |j: usize| input.candidates.is_empty() || input.candidates.get(j) == Some(&true);
        let mut model = vec![Affine3A::IDENTITY; n];
        local_to_model(skeleton, pose, &Affine3A::IDENTITY, &mut model)
            .map_err(|e| PhysicsError::Rig(e.to_string()))?;
        let pos: Vec<Vec3> = model.iter().map(|m| Vec3::from(m.translation)).collect();
        let rot: Vec<Quat> = model
            .iter()
            .map(|m| m.to_scale_rotation_translation().1.normalize())
            .collect();
        let parents = skeleton.parents();
        let mut children: Vec<Vec<usize>> = vec![Vec::new(); n];
        for j in 0..n {
            if parents[j] != NO_PARENT {
                children[parents[j] as usize].push(j);
            }
        }
        let root = (0..n)
            .find(|&j| cand(j))
            .ok_or_else(|| PhysicsError::Rig("no joint can carry a body".into()))?;
        // Subtree statistics (children have larger indices, so one backward pass).
        let mut size = vec![1usize; n];
        let mut min_y: Vec<f32> = pos.iter().map(|p| p.y).collect();
        let mut max_y = min_y.clone();
        for j in (0..n).rev() {
            if parents[j] != NO_PARENT {
                let p = parents[j] as usize;
                size[p] += size[j];
                min_y[p] = min_y[p].min(min_y[j]);
                max_y[p] = max_y[p].max(max_y[j]);
            }
        }
        let (mut lo, mut hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
        for (j, p) in pos.iter().enumerate().skip(root) {
            if skeleton.is_in_subtree(j, root) {
                lo = lo.min(*p);
                hi = hi.max(*p);
            }
        }
        let extent = (hi - lo).max_element();
        if !extent.is_finite() || extent <= 1e-6 {
            return Err(PhysicsError::Rig(
                "the rest pose has no extent (every joint at one point)".into(),
            ));
        }
        let cands =
            |j: usize| -> Vec<usize> { children[j].iter().copied().filter(|&c| cand(c)).collect() };

        // Pelvis: follow single-child chains from the root to the first branching.
        let mut pelvis = root;
        while cands(pelvis).len() == 1 {
            pelvis = cands(pelvis)[0];
        }
        let mut lead: Vec<Option<(Role, Option<Side>)>> = vec![None; n];
        let mut humanoid = false;
        let mut thighs: Vec<(usize, Option<Side>)> = Vec::new();
        if cands(pelvis).len() < 3 {
            pelvis = root;
        }
        lead[pelvis] = Some((Role::Pelvis, None));

        let chain_side = |start: usize| -> Option<Side> {
            (start..n)
                .filter(|&j| skeleton.is_in_subtree(j, start))
                .find_map(|j| side_of(&skeleton.names()[j]))
        };
        // A limb: the two longest consecutive bones, then the extremity.
        let limb = |start: usize,
                    roles: [Role; 3],
                    lead: &mut Vec<Option<(Role, Option<Side>)>>|
         -> Option<usize> {
            let mut chain = vec![start];
            let mut j = start;
            loop {
                let next = cands(j).into_iter().max_by_key(|&c| size[c]);
                match next {
                    Some(c) => {
                        chain.push(c);
                        j = c;
                    }
                    None => break,
                }
            }
            if chain.len() < 3 {
                return None;
            }
            let len = |i: usize| (pos[chain[i + 1]] - pos[chain[i]]).length();
            // Names first: clavicles and hip bones lead into the limb and join the torso.
            let names = skeleton.names();
            let pre = chain
                .iter()
                .enumerate()
                .take_while(|&(k, &j)| {
                    is_pre_limb(&names[j], chain.get(k + 1).map(|&c| names[c].as_str()))
                })
                .count();
            if pre > 0 && chain.len() >= pre + 2 {
                let side = chain_side(start);
                for (k, role) in roles.iter().enumerate() {
                    if let Some(&j) = chain.get(pre + k) {
                        lead[j] = Some((*role, side));
                    }
                }
                return Some(chain[pre]);
            }
            let mut best = 0;
            let mut best_len = -1.0;
            // The pair whose shorter bone is longest: a clavicle or hip bone is short
            // beside the upper limb, a hand or foot short beside the lower limb.
            for i in 0..chain.len() - 2 {
                let l = len(i).min(len(i + 1));
                if l > best_len {
                    (best, best_len) = (i, l);
                }
            }
            let side = chain_side(start);
            for (k, role) in roles.iter().enumerate() {
                if let Some(&j) = chain.get(best + k) {
                    lead[j] = Some((*role, side));
                }
            }
            Some(chain[best])
        };

        let kids = cands(pelvis);
        if pelvis != root || kids.len() >= 3 {
            let below = pos[pelvis].y - 0.15 * extent;
            let mut legs: Vec<usize> = kids.iter().copied().filter(|&k| min_y[k] < below).collect();
            legs.sort_by(|a, b| min_y[*a].total_cmp(&min_y[*b]));
            legs.truncate(2);
            let spine = kids
                .iter()
                .copied()
                .filter(|k| !legs.contains(k))
                .max_by(|a, b| max_y[*a].total_cmp(&max_y[*b]));
            if let (2, Some(spine)) = (legs.len(), spine) {
                humanoid = true;
                for &leg in &legs {
                    if let Some(t) = limb(leg, [Role::Thigh, Role::Shin, Role::Foot], &mut lead) {
                        thighs.push((t, chain_side(leg)));
                    }
                }
                let mut chain = vec![spine];
                let mut s = spine;
                while cands(s).len() == 1 {
                    s = cands(s)[0];
                    chain.push(s);
                }
                let chest = s;
                if chain.len() >= 2 {
                    lead[chain[0]] = Some((Role::Spine, None));
                }
                lead[chest] = Some((Role::Chest, None));
                let ckids = cands(chest);
                let neck = ckids
                    .iter()
                    .copied()
                    .max_by(|a, b| max_y[*a].total_cmp(&max_y[*b]));
                if let Some(neck) = neck {
                    lead[neck] = Some((Role::Head, None));
                }
                for k in ckids {
                    if Some(k) == neck {
                        continue;
                    }
                    if size[k] < 3
                        || limb(k, [Role::UpperArm, Role::Forearm, Role::Hand], &mut lead).is_none()
                    {
                        generic(k, &cands, &pos, extent, &mut lead);
                    }
                }
                for &k in &kids {
                    if k != spine && !legs.contains(&k) {
                        generic(k, &cands, &pos, extent, &mut lead);
                    }
                }
            }
        }
        if !humanoid {
            for k in cands(pelvis) {
                generic(k, &cands, &pos, extent, &mut lead);
            }
        }
        // Overrides.
        for name in &overrides.merge {
            let j = skeleton
                .find(name)
                .ok_or_else(|| PhysicsError::UnknownJoint(name.clone()))?;
            if j != pelvis {
                lead[j] = None;
            }
        }
        for name in &overrides.split {
            let j = skeleton
                .find(name)
                .ok_or_else(|| PhysicsError::UnknownJoint(name.clone()))?;
            if skeleton.is_in_subtree(j, pelvis) && lead[j].is_none() {
                lead[j] = Some((Role::Other, side_of(name)));
            }
        }
        for name in overrides.joints.keys().chain(overrides.radius_m.keys()) {
            skeleton
                .find(name)
                .ok_or_else(|| PhysicsError::UnknownJoint(name.clone()))?;
        }

        // Bodies in joint order (parents first), and the joint → body map.
        let mut body_of_joint: Vec<Option<u16>> = vec![None; n];
        let mut bodies: Vec<BodyDef> = Vec::new();
        for j in 0..n {
            if !skeleton.is_in_subtree(j, pelvis) {
                continue;
            }
            let parent_body = if j == pelvis {
                None
            } else {
                body_of_joint[parents[j] as usize]
            };
            if let Some((role, side)) = lead[j] {
                let b = bodies.len() as u16;
                let depth = parent_body.map_or(0, |p| bodies[p as usize].depth + 1);
                bodies.push(BodyDef {
                    name: skeleton.names()[j].clone(),
                    role,
                    side,
                    lead: j as u16,
                    parent: parent_body,
                    depth,
                    joints: vec![j as u16],
                    radius: 0.0,
                    half_height: 0.0,
                    shape_offset: Vec3::ZERO,
                    shape_rotation: Quat::IDENTITY,
                    mass: 0.0,
                    limits: overrides
                        .joints
                        .get(&skeleton.names()[j])
                        .copied()
                        .unwrap_or(role.default_joint()),
                    joint_frame: Quat::IDENTITY,
                    frame_parent: Quat::IDENTITY,
                    frame_child: Quat::IDENTITY,
                    from_mesh: false,
                });
                body_of_joint[j] = Some(b);
            } else {
                body_of_joint[j] = parent_body;
                if let Some(p) = parent_body {
                    bodies[p as usize].joints.push(j as u16);
                }
            }
        }
        if let JointLimits::Free = bodies[0].limits {
        } else {
            bodies[0].limits = JointLimits::Free;
        }

        // The character's forward: where the feet point (toes are forward on every rig),
        // else left × up from the thighs' sides.
        let up = Vec3::Y;
        let mut forward = Vec3::Z;
        let feet: Vec3 = bodies
            .iter()
            .filter(|b| b.role == Role::Foot)
            .map(|b| {
                let l = pos[b.lead as usize];
                let far = b
                    .joints
                    .iter()
                    .map(|&j| pos[j as usize])
                    .chain(children[b.lead as usize].iter().map(|&c| pos[c]))
                    .max_by(|x, y| {
                        (*x - l)
                            .length_squared()
                            .total_cmp(&(*y - l).length_squared())
                    })
                    .unwrap_or(l);
                let d = far - l;
                Vec3::new(d.x, 0.0, d.z).normalize_or_zero()
            })
            .sum();
        if feet.length() > 0.5 {
            forward = feet.normalize();
        } else if thighs.len() == 2 {
            let (a, b) = (thighs[0], thighs[1]);
            let (l, r) = match (a.1, b.1) {
                (Some(Side::Right), _) | (_, Some(Side::Left)) => (b.0, a.0),
                (Some(Side::Left), _) | (_, Some(Side::Right)) => (a.0, b.0),
                _ if pos[a.0].x >= pos[b.0].x => (a.0, b.0),
                _ => (b.0, a.0),
            };
            let f = (pos[l] - pos[r]).cross(up);
            if f.length() > 1e-6 {
                forward = f.normalize();
            }
        }

        // Shapes: from the mesh where it has enough vertices, else from the bones.
        let mut per_body: Vec<Vec<Vec3>> = vec![Vec::new(); bodies.len()];
        for (p, j) in &input.points {
            if let Some(Some(b)) = body_of_joint.get(*j as usize) {
                per_body[*b as usize].push(*p);
            }
        }
        let child_bodies = |b: usize, bodies: &[BodyDef]| -> Vec<usize> {
            (0..bodies.len())
                .filter(|&c| bodies[c].parent == Some(b as u16))
                .collect()
        };
        for b in 0..bodies.len() {
            let lead_j = bodies[b].lead as usize;
            let kids = child_bodies(b, &bodies);
            // The bone's far end: the one child body, the head/spine child of a branching,
            // else the farthest joint the body carries.
            let end = match kids.len() {
                1 => pos[bodies[kids[0]].lead as usize],
                0 => bodies[b]
                    .joints
                    .iter()
                    .map(|&j| pos[j as usize])
                    .chain(children[lead_j].iter().map(|&c| pos[c]))
                    .max_by(|x, y| {
                        (*x - pos[lead_j])
                            .length_squared()
                            .total_cmp(&(*y - pos[lead_j]).length_squared())
                    })
                    .unwrap_or(pos[lead_j]),
                _ => {
                    let pick = kids
                        .iter()
                        .copied()
                        .find(|&c| matches!(bodies[c].role, Role::Spine | Role::Chest | Role::Head))
                        .unwrap_or_else(|| {
                            *kids
                                .iter()
                                .max_by_key(|&&c| size[bodies[c].lead as usize])
                                .unwrap_or(&kids[0])
                        });
                    pos[bodies[pick].lead as usize]
                }
            };
            let role = bodies[b].role;
            let inv = rot[lead_j].inverse();
            let to_local = |p: Vec3| inv * (p - pos[lead_j]);
            let fixed_radius = overrides.radius_m.get(&bodies[b].name).copied();
            let pts = &per_body[b];
            let (axis, center, half, radius, from_mesh) = if pts.len() >= 12 {
                capsule_from_points(pts)
            } else {
                let (p0, p1) = if role == Role::Pelvis && thighs.len() == 2 {
                    let (a, c) = (pos[thighs[0].0], pos[thighs[1].0]);
                    let lift = (pos[lead_j].y - (a.y + c.y) * 0.5).max(0.0);
                    (a + Vec3::Y * lift * 0.5, c + Vec3::Y * lift * 0.5)
                } else {
                    (pos[lead_j], end)
                };
                let r = role.radius_fraction() * extent;
                let d = p1 - p0;
                let len = d.length();
                let axis = if len > 1e-6 { d / len } else { Vec3::Y };
                let half = (len * 0.5 - r * 0.5).max(0.005 * extent);
                (axis, (p0 + p1) * 0.5, half, r, false)
            };
            let radius = fixed_radius.unwrap_or(radius).max(0.005 * extent);
            let body = &mut bodies[b];
            body.radius = radius;
            body.half_height = half;
            body.shape_offset = to_local(center);
            body.shape_rotation = Quat::from_rotation_arc(Vec3::Y, (inv * axis).normalize());
            body.from_mesh = from_mesh;
            // Joint frame: x along the bone (twist) or the hinge; y toward forward.
            let bone = (end - pos[lead_j]).normalize_or(axis);
            body.joint_frame = match body.limits {
                JointLimits::Revolute { .. } => {
                    let bend = if role == Role::Shin {
                        -forward
                    } else {
                        forward
                    };
                    let mut hinge = bone.cross(bend);
                    if hinge.length() < 1e-4 {
                        hinge = bone.any_orthonormal_vector();
                    }
                    frame_from(hinge.normalize(), bone)
                }
                _ => {
                    let mut y = forward - bone * forward.dot(bone);
                    if y.length() < 1e-4 {
                        y = up - bone * up.dot(bone);
                    }
                    frame_from(bone, y.normalize_or(bone.any_orthonormal_vector()))
                }
            };
        }
        // Joint frames in both bodies at the build pose.
        for b in 1..bodies.len() {
            let (c, p) = (
                bodies[b].lead as usize,
                bodies[bodies[b].parent.unwrap_or(0) as usize].lead as usize,
            );
            bodies[b].frame_parent = (rot[p].inverse() * bodies[b].joint_frame).normalize();
            bodies[b].frame_child = (rot[c].inverse() * bodies[b].joint_frame).normalize();
        }
        // Fitted to the motion when the asset has clips: a hinge turns about the principal
        // axis of the child's rotation vectors (signed like the geometric hinge), a ball
        // joint's limits centre on the clips' mean relative rotation; every range covers
        // what the clips do plus a margin, and at least the profile's range.
        let motion_models: Vec<Vec<Affine3A>> = input
            .motion
            .iter()
            .filter(|p| p.len() == n)
            .filter_map(|p| {
                let mut m = vec![Affine3A::IDENTITY; n];
                local_to_model(skeleton, p, &Affine3A::IDENTITY, &mut m)
                    .ok()
                    .map(|_| m)
            })
            .collect();
        if motion_models.len() >= 8 {
            let r_of = |m: &Affine3A| m.to_scale_rotation_translation().1.normalize();
            for b in 1..bodies.len() {
                if overrides.joints.contains_key(&bodies[b].name) {
                    continue;
                }
                let (c, p) = (
                    bodies[b].lead as usize,
                    bodies[bodies[b].parent.unwrap_or(0) as usize].lead as usize,
                );
                // The child's frame in the parent's, per sample.
                let rels: Vec<Quat> = motion_models
                    .iter()
                    .map(|m| (r_of(&m[p]).inverse() * r_of(&m[c])).normalize())
                    .collect();
                let rel0 = rot[p].inverse() * rot[c];
                match bodies[b].limits {
                    JointLimits::Revolute { limits_deg } => {
                        let vs: Vec<Vec3> = rels
                            .iter()
                            .map(|r| {
                                let d = (*r * rel0.inverse()).normalize();
                                if d.w < 0.0 { -d } else { d }.to_scaled_axis()
                            })
                            .collect();
                        let mut cov = rigstream_anim::glam::Mat3::ZERO;
                        for v in &vs {
                            cov +=
                                rigstream_anim::glam::Mat3::from_cols(*v * v.x, *v * v.y, *v * v.z);
                        }
                        let mut h = Vec3::new(0.6, 0.7, 0.4);
                        for _ in 0..32 {
                            h = (cov * h).normalize_or(h);
                        }
                        let geometric = bodies[b].frame_parent * Vec3::X;
                        if h.dot(geometric) < 0.0 {
                            h = -h;
                        }
                        let angles: Vec<f32> = vs.iter().map(|v| v.dot(h).to_degrees()).collect();
                        let (lo, hi) = min_max(&angles);
                        if hi - lo < 5.0 {
                            continue;
                        }
                        let bone = bodies[b].frame_parent * Vec3::Y;
                        bodies[b].frame_parent = frame_from(h, bone);
                        bodies[b].frame_child =
                            (rel0.inverse() * bodies[b].frame_parent).normalize();
                        let span = limits_deg[1] - limits_deg[0];
                        bodies[b].limits = JointLimits::Revolute {
                            limits_deg: [
                                (lo - 10.0).max(-175.0),
                                (hi + 10.0).max(lo + span - 10.0).min(175.0),
                            ],
                        };
                    }
                    JointLimits::Spherical {
                        twist_deg,
                        swing_deg,
                    } => {
                        // Mean relative rotation (sign-aligned quaternion average).
                        let mut acc = rigstream_anim::glam::Vec4::ZERO;
                        for r in &rels {
                            let v = rigstream_anim::glam::Vec4::from(*r);
                            acc += if v.dot(rel0.into()) < 0.0 { -v } else { v };
                        }
                        let mean = Quat::from_vec4(acc).normalize();
                        if !mean.is_finite() {
                            continue;
                        }
                        // Same frame in the child; the parent's frame is where the child's
                        // frame sits at the mean pose.
                        let fc = bodies[b].frame_child;
                        let fp = (mean * fc).normalize();
                        let (mut tw, mut sw) = ([f32::INFINITY, f32::NEG_INFINITY], 0.0f32);
                        for r in &rels {
                            let mut q = fp.inverse() * *r * fc;
                            if q.w < 0.0 {
                                q = -q;
                            }
                            let t = (2.0 * q.x.atan2(q.w)).to_degrees();
                            tw = [tw[0].min(t), tw[1].max(t)];
                            sw = sw.max((q * Vec3::X).angle_between(Vec3::X).to_degrees());
                        }
                        bodies[b].frame_parent = fp;
                        bodies[b].limits = JointLimits::Spherical {
                            // Past 90° of swing the twist angle loses its meaning (and
                            // the solver's limit rows with it): cones stay under 85°,
                            // twist within ±90°.
                            twist_deg: [
                                (tw[0] - 10.0).min(twist_deg[0]).max(-90.0),
                                (tw[1] + 10.0).max(twist_deg[1]).min(90.0),
                            ],
                            swing_deg: (sw + 10.0).max(swing_deg).min(85.0),
                        };
                    }
                    _ => {}
                }
            }
        }

        // Masses: a body mass shared out by segment fractions for the humanoid parts
        // (fitted volumes vary with how each rig is weighted: RiggedFigure's head capsule
        // would weigh 35 times its pelvis) and by volume for the others.
        let vol: Vec<f32> = bodies
            .iter()
            .map(|b| {
                std::f32::consts::PI * b.radius * b.radius * (2.0 * b.half_height)
                    + 4.0 / 3.0 * std::f32::consts::PI * b.radius.powi(3)
            })
            .collect();
        let total_vol: f32 = vol.iter().sum::<f32>().max(1e-12);
        let mass = overrides.mass_kg.unwrap_or(DEFAULT_MASS_KG);
        if !(mass.is_finite() && mass > 0.0) {
            return Err(PhysicsError::BadValue {
                what: "ragdoll mass_kg",
                expect: "finite and > 0",
                value: mass,
            });
        }
        let has_spine = bodies.iter().any(|b| b.role == Role::Spine);
        let share: Vec<f32> = bodies
            .iter()
            .zip(&vol)
            .map(|(b, v)| match (humanoid, b.role) {
                (true, Role::Chest) if !has_spine => {
                    Role::Chest.mass_fraction() + Role::Spine.mass_fraction()
                }
                (true, Role::Other) | (false, _) => v / total_vol * 0.3,
                (true, r) => r.mass_fraction(),
            })
            .collect();
        let total_share: f32 = share.iter().sum::<f32>().max(1e-12);
        for (b, s) in bodies.iter_mut().zip(&share) {
            b.mass = (mass * s / total_share).max(1e-3);
        }
        Ok(Self {
            bodies,
            body_of_joint,
            size: extent,
            forward,
            humanoid,
            soft_limits: overrides.soft_limits,
            build_pose: model,
        })
    }

    /// The body carrying `joint`.
    ///
    /// # Errors
    /// [`PhysicsError::JointOutOfRange`] or [`PhysicsError::NoBody`].
    pub fn body_for(&self, skeleton: &Skeleton, joint: usize) -> Result<usize, PhysicsError> {
        match self.body_of_joint.get(joint) {
            None => Err(PhysicsError::JointOutOfRange {
                index: joint,
                count: self.body_of_joint.len(),
            }),
            Some(None) => Err(PhysicsError::NoBody(skeleton.names()[joint].clone())),
            Some(Some(b)) => Ok(*b as usize),
        }
    }

    /// Bodies in the subtree of body `b` (itself included).
    pub fn subtree(&self, b: usize) -> Vec<bool> {
        let mut inside = vec![false; self.bodies.len()];
        inside[b] = true;
        for c in b + 1..self.bodies.len() {
            if let Some(p) = self.bodies[c].parent {
                inside[c] = inside[p as usize];
            }
        }
        inside
    }
}

/// Whether a limb chain's joint is a clavicle or hip bone by its name (`LeftCollar`,
/// `clavicle_l`, `lCollar`, CMU's `LHipJoint`, Daz's `rButtock`, or a `…Shoulder` followed by
/// an `…Arm`, as in Mixamo and CMU Motionbuilder rigs).
fn is_pre_limb(name: &str, next: Option<&str>) -> bool {
    let n = name.to_ascii_lowercase();
    if ["collar", "clavicle", "clav", "hipjoint", "buttock"]
        .iter()
        .any(|k| n.contains(k))
    {
        return true;
    }
    let next = next.map(str::to_ascii_lowercase).unwrap_or_default();
    n.contains("shoulder") && next.contains("arm") && !next.contains("fore")
}

fn min_max(v: &[f32]) -> (f32, f32) {
    v.iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &x| {
            (lo.min(x), hi.max(x))
        })
}

/// A rotation whose x axis is `x` and whose y axis is `y` (made orthogonal to x).
fn frame_from(x: Vec3, y: Vec3) -> Quat {
    let y = (y - x * x.dot(y)).normalize_or(x.any_orthonormal_vector());
    let z = x.cross(y);
    Quat::from_mat3(&rigstream_anim::glam::Mat3::from_cols(x, y, z)).normalize()
}

/// Generic bodies for a chain: its start, then every joint whose bone is at least 5 % of the
/// rig's size.
fn generic(
    start: usize,
    cands: &dyn Fn(usize) -> Vec<usize>,
    pos: &[Vec3],
    extent: f32,
    lead: &mut [Option<(Role, Option<Side>)>],
) {
    let side = None;
    let mut stack = vec![start];
    while let Some(j) = stack.pop() {
        let kids = cands(j);
        let bone = kids
            .iter()
            .map(|&c| (pos[c] - pos[j]).length())
            .fold(0.0f32, f32::max);
        if lead[j].is_none() && (j == start || bone >= 0.05 * extent) {
            lead[j] = Some((Role::Other, side));
        }
        stack.extend(kids);
    }
}

/// Fits a capsule to points: axis = principal direction, radius = 75th percentile of the
/// distance to the axis, length = 2nd..98th percentile of the projection.
fn capsule_from_points(pts: &[Vec3]) -> (Vec3, Vec3, f32, f32, bool) {
    let mean = pts.iter().copied().sum::<Vec3>() / pts.len() as f32;
    let mut cov = [[0.0f32; 3]; 3];
    for p in pts {
        let d = (*p - mean).to_array();
        for (r, row) in cov.iter_mut().enumerate() {
            for (c, v) in row.iter_mut().enumerate() {
                *v += d[r] * d[c];
            }
        }
    }
    let m = rigstream_anim::glam::Mat3::from_cols_array_2d(&cov);
    let mut axis = Vec3::new(0.577, 0.577, 0.577);
    for _ in 0..32 {
        let next = m * axis;
        if next.length() < 1e-12 {
            break;
        }
        axis = next.normalize();
    }
    let mut t: Vec<f32> = pts.iter().map(|p| (*p - mean).dot(axis)).collect();
    let mut r: Vec<f32> = pts
        .iter()
        .map(|p| {
            let d = *p - mean;
            (d - axis * d.dot(axis)).length()
        })
        .collect();
    t.sort_by(f32::total_cmp);
    r.sort_by(f32::total_cmp);
    let pick = |v: &[f32], q: f32| v[((v.len() - 1) as f32 * q).round() as usize];
    let (t0, t1) = (pick(&t, 0.02), pick(&t, 0.98));
    let radius = pick(&r, 0.75).max(1e-4);
    let half = ((t1 - t0) * 0.5 - radius).max(radius * 0.1);
    (axis, mean + axis * ((t0 + t1) * 0.5), half, radius, true)
}
