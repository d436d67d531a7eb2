//! The ragdoll builder: from a skeleton (and, when there is one, its skinned mesh) to rigid
//! bodies, shapes, masses and limited joints ([`RagdollDef`]), shared by every character of
//! an asset.
//!
//! [`RagdollDef::build`] runs its stages in order over one [`Builder`] context: the build
//! pose measured, roles found (`roles.rs`), overrides applied, bodies made, the forward
//! direction found, capsules fitted (`shapes.rs`), joint frames placed, limits fitted to the
//! clips (`limit_fit.rs`), masses shared out.

mod limit_fit;
mod roles;
mod shapes;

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
    /// [`PhysicsError::UnknownJoint`] for an override naming a joint the rig lacks,
    /// [`PhysicsError::BadOverride`] for an override out of its range.
    pub fn build(
        skeleton: &Skeleton,
        pose: &[rigstream_anim::Transform],
        input: &RigInput,
        overrides: &Overrides,
    ) -> Result<Self, PhysicsError> {
        // Every override field in its range before any of it is used.
        overrides.validate()?;
        // The build pose in model space and the joint tree's subtree statistics.
        let rig = Rig::measure(skeleton, pose, input)?;
        let mut b = Builder::new(skeleton, input, overrides, rig);
        // Roles: pelvis, legs, spine, chest, head, arms; generic bodies for the rest.
        b.assign_roles();
        // Per-asset overrides: merged and split joints, every named joint checked.
        b.apply_overrides()?;
        // One body per lead joint, parents first; the other joints merge into their parent's.
        b.make_bodies();
        // The character's forward direction: where the feet point.
        b.find_forward();
        // Capsules from the skin where it has enough vertices, else from the bones.
        b.fit_shapes();
        // Joint frames (x: twist axis or hinge) at the build pose, in both bodies.
        b.place_joint_frames();
        // Hinge axes and limits fitted to the clips.
        b.fit_limits_to_motion();
        // Masses by segment fractions (humanoid parts) or volume (the rest).
        b.share_mass()?;
        Ok(b.finish())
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

/// The build pose in model space and what the stages read of the joint tree.
struct Rig {
    /// Model transforms of every joint.
    model: Vec<Affine3A>,
    /// Joint positions.
    pos: Vec<Vec3>,
    /// Joint orientations (scale removed).
    rot: Vec<Quat>,
    /// Child joints of each joint.
    children: Vec<Vec<usize>>,
    /// Whether each joint may carry a body.
    candidate: Vec<bool>,
    /// The first joint that may carry a body.
    root: usize,
    /// Joints in each joint's subtree (itself included).
    size: Vec<usize>,
    /// Lowest joint height in each subtree.
    min_y: Vec<f32>,
    /// Highest joint height in each subtree.
    max_y: Vec<f32>,
    /// Largest extent of the root's subtree.
    extent: f32,
}

impl Rig {
    /// Model-space pose, children, subtree sizes and heights, and the rig's extent.
    fn measure(
        skeleton: &Skeleton,
        pose: &[rigstream_anim::Transform],
        input: &RigInput,
    ) -> Result<Self, PhysicsError> {
        let n = skeleton.joint_count();
        let candidate: Vec<bool> = (0..n)
            .map(|j| input.candidates.is_empty() || input.candidates.get(j) == Some(&true))
            .collect();
        let mut model = vec![Affine3A::IDENTITY; n];
        local_to_model(skeleton, pose, &Affine3A::IDENTITY, &mut model)
            .map_err(|e| PhysicsError::Rig(e.to_string()))?;
        let pos: Vec<Vec3> = model.iter().map(|m| Vec3::from(m.translation)).collect();
        let rot: Vec<Quat> = model.iter().map(rotation_of).collect();
        let parents = skeleton.parents();
        let mut children: Vec<Vec<usize>> = vec![Vec::new(); n];
        for j in 0..n {
            if parents[j] != NO_PARENT {
                children[parents[j] as usize].push(j);
            }
        }
        let root = (0..n)
            .find(|&j| candidate[j])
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
        Ok(Self {
            model,
            pos,
            rot,
            children,
            candidate,
            root,
            size,
            min_y,
            max_y,
            extent,
        })
    }

    /// The children of `j` that may carry a body.
    fn cands(&self, j: usize) -> Vec<usize> {
        self.children[j]
            .iter()
            .copied()
            .filter(|&c| self.candidate[c])
            .collect()
    }

    /// The farthest of the joints a body carries and its lead's children from its lead.
    fn farthest_joint(&self, body: &BodyDef) -> Vec3 {
        let l = self.pos[body.lead as usize];
        body.joints
            .iter()
            .map(|&j| self.pos[j as usize])
            .chain(
                self.children[body.lead as usize]
                    .iter()
                    .map(|&c| self.pos[c]),
            )
            .max_by(|x, y| {
                (*x - l)
                    .length_squared()
                    .total_cmp(&(*y - l).length_squared())
            })
            .unwrap_or(l)
    }
}

/// What each stage of [`RagdollDef::build`] reads and fills in.
struct Builder<'a> {
    skeleton: &'a Skeleton,
    input: &'a RigInput,
    overrides: &'a Overrides,
    rig: Rig,
    /// The root body's joint.
    pelvis: usize,
    /// For each joint, the role and side of the body it leads (None: merged into its parent).
    lead: Vec<Option<(Role, Option<Side>)>>,
    /// Whether the humanoid profile recognised the rig.
    humanoid: bool,
    /// The thigh joints and their sides.
    thighs: Vec<(usize, Option<Side>)>,
    bodies: Vec<BodyDef>,
    body_of_joint: Vec<Option<u16>>,
    forward: Vec3,
    /// Per body, its bone's direction at the build pose (from the shape stage, for the joint
    /// frames).
    bones: Vec<Vec3>,
}

impl<'a> Builder<'a> {
    fn new(
        skeleton: &'a Skeleton,
        input: &'a RigInput,
        overrides: &'a Overrides,
        rig: Rig,
    ) -> Self {
        let n = skeleton.joint_count();
        Self {
            skeleton,
            input,
            overrides,
            pelvis: rig.root,
            rig,
            lead: vec![None; n],
            humanoid: false,
            thighs: Vec::new(),
            bodies: Vec::new(),
            body_of_joint: vec![None; n],
            forward: Vec3::Z,
            bones: Vec::new(),
        }
    }

    /// Merges and splits the joints the overrides name, and checks every name they use.
    fn apply_overrides(&mut self) -> Result<(), PhysicsError> {
        let skeleton = self.skeleton;
        let find = |name: &String| {
            skeleton
                .find(name)
                .ok_or_else(|| PhysicsError::UnknownJoint(name.clone()))
        };
        for name in &self.overrides.merge {
            let j = find(name)?;
            if j != self.pelvis {
                self.lead[j] = None;
            }
        }
        for name in &self.overrides.split {
            let j = find(name)?;
            if skeleton.is_in_subtree(j, self.pelvis) && self.lead[j].is_none() {
                self.lead[j] = Some((Role::Other, side_of(name)));
            }
        }
        let joints = self.overrides.joints.keys();
        for name in joints.chain(self.overrides.radius_m.keys()) {
            find(name)?;
        }
        Ok(())
    }

    /// Bodies in joint order (parents first) from the lead joints under the pelvis, and the
    /// joint → body map; a joint that leads no body joins its parent's. The root body is
    /// free.
    fn make_bodies(&mut self) {
        for (j, &parent) in self.skeleton.parents().iter().enumerate() {
            if !self.skeleton.is_in_subtree(j, self.pelvis) {
                continue;
            }
            let parent_body = if j == self.pelvis {
                None
            } else {
                self.body_of_joint[parent as usize]
            };
            if let Some((role, side)) = self.lead[j] {
                let b = self.bodies.len() as u16;
                let body = self.new_body(j, role, side, parent_body);
                self.bodies.push(body);
                self.body_of_joint[j] = Some(b);
            } else {
                self.body_of_joint[j] = parent_body;
                if let Some(p) = parent_body {
                    self.bodies[p as usize].joints.push(j as u16);
                }
            }
        }
        self.bodies[0].limits = JointLimits::Free;
    }

    /// A body led by joint `j`, limited by the overrides or its role's defaults; shapes,
    /// frames and mass come from later stages.
    fn new_body(&self, j: usize, role: Role, side: Option<Side>, parent: Option<u16>) -> BodyDef {
        let name = &self.skeleton.names()[j];
        BodyDef {
            name: name.clone(),
            role,
            side,
            lead: j as u16,
            parent,
            depth: parent.map_or(0, |p| self.bodies[p as usize].depth + 1),
            joints: vec![j as u16],
            radius: 0.0,
            half_height: 0.0,
            shape_offset: Vec3::ZERO,
            shape_rotation: Quat::IDENTITY,
            mass: 0.0,
            limits: self
                .overrides
                .joints
                .get(name)
                .copied()
                .unwrap_or(role.default_joint()),
            joint_frame: Quat::IDENTITY,
            frame_parent: Quat::IDENTITY,
            frame_child: Quat::IDENTITY,
            from_mesh: false,
        }
    }

    /// The character's forward: where the feet point (toes are forward on every rig), else
    /// left × up from the thighs' sides, else +z.
    fn find_forward(&mut self) {
        let pos = &self.rig.pos;
        let feet: Vec3 = self
            .bodies
            .iter()
            .filter(|b| b.role == Role::Foot)
            .map(|b| {
                let d = self.rig.farthest_joint(b) - pos[b.lead as usize];
                Vec3::new(d.x, 0.0, d.z).normalize_or_zero()
            })
            .sum();
        if feet.length() > 0.5 {
            self.forward = feet.normalize();
        } else if self.thighs.len() == 2 {
            let (a, b) = (self.thighs[0], self.thighs[1]);
            let (l, r) = match (a.1, b.1) {
                (Some(Side::Right), _) | (_, Some(Side::Left)) => (b.0, a.0),
                (Some(Side::Left), _) | (_, Some(Side::Right)) => (a.0, b.0),
                _ if pos[a.0].x >= pos[b.0].x => (a.0, b.0),
                _ => (b.0, a.0),
            };
            let f = (pos[l] - pos[r]).cross(Vec3::Y);
            if f.length() > 1e-6 {
                self.forward = f.normalize();
            }
        }
    }

    /// Joint frames at the build pose (x along the bone for twist, or the hinge; y toward
    /// forward), then the same frame in the parent's and the child's body frames.
    fn place_joint_frames(&mut self) {
        let forward = self.forward;
        for (body, &bone) in self.bodies.iter_mut().zip(&self.bones) {
            body.joint_frame = match body.limits {
                JointLimits::Revolute { .. } => {
                    let bend = if body.role == Role::Shin {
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
                        y = Vec3::Y - bone * Vec3::Y.dot(bone);
                    }
                    frame_from(bone, y.normalize_or(bone.any_orthonormal_vector()))
                }
            };
        }
        let rot = &self.rig.rot;
        for b in 1..self.bodies.len() {
            let (c, p) = self.joint_pair(b);
            let body = &mut self.bodies[b];
            body.frame_parent = (rot[p].inverse() * body.joint_frame).normalize();
            body.frame_child = (rot[c].inverse() * body.joint_frame).normalize();
        }
    }

    /// The lead joints of body `b` and of its parent body.
    fn joint_pair(&self, b: usize) -> (usize, usize) {
        let body = &self.bodies[b];
        (
            body.lead as usize,
            self.bodies[body.parent.unwrap_or(0) as usize].lead as usize,
        )
    }

    /// Masses: a body mass shared out by segment fractions for the humanoid parts (fitted
    /// volumes vary with how each rig is weighted: RiggedFigure's head capsule would weigh 35
    /// times its pelvis) and by volume for the others.
    fn share_mass(&mut self) -> Result<(), PhysicsError> {
        let vol: Vec<f32> = self
            .bodies
            .iter()
            .map(|b| {
                std::f32::consts::PI * b.radius * b.radius * (2.0 * b.half_height)
                    + 4.0 / 3.0 * std::f32::consts::PI * b.radius.powi(3)
            })
            .collect();
        let total_vol: f32 = vol.iter().sum::<f32>().max(1e-12);
        let mass = self.overrides.mass_kg.unwrap_or(DEFAULT_MASS_KG);
        if !(mass.is_finite() && mass > 0.0) {
            return Err(PhysicsError::BadValue {
                what: "ragdoll mass_kg",
                expect: "finite and > 0",
                value: mass,
            });
        }
        let has_spine = self.bodies.iter().any(|b| b.role == Role::Spine);
        let share: Vec<f32> = self
            .bodies
            .iter()
            .zip(&vol)
            .map(|(b, v)| match (self.humanoid, b.role) {
                (true, Role::Chest) if !has_spine => {
                    Role::Chest.mass_fraction() + Role::Spine.mass_fraction()
                }
                (true, Role::Other) | (false, _) => v / total_vol * 0.3,
                (true, r) => r.mass_fraction(),
            })
            .collect();
        let total_share: f32 = share.iter().sum::<f32>().max(1e-12);
        for (b, s) in self.bodies.iter_mut().zip(&share) {
            b.mass = (mass * s / total_share).max(1e-3);
        }
        Ok(())
    }

    /// The finished description.
    fn finish(self) -> RagdollDef {
        RagdollDef {
            bodies: self.bodies,
            body_of_joint: self.body_of_joint,
            size: self.rig.extent,
            forward: self.forward,
            humanoid: self.humanoid,
            soft_limits: self.overrides.soft_limits,
            build_pose: self.rig.model,
        }
    }
}

/// A joint's orientation from its model transform (scale removed).
fn rotation_of(m: &Affine3A) -> Quat {
    m.to_scale_rotation_translation().1.normalize()
}

/// A rotation whose x axis is `x` and whose y axis is `y` (made orthogonal to x).
fn frame_from(x: Vec3, y: Vec3) -> Quat {
    let y = (y - x * x.dot(y)).normalize_or(x.any_orthonormal_vector());
    let z = x.cross(y);
    Quat::from_mat3(&rigstream_anim::glam::Mat3::from_cols(x, y, z)).normalize()
}
