//! One scene's physics: a rapier world holding scene colliders and the ragdolls of its
//! characters, each body either kinematic (following the animated pose, so other bodies can
//! hit it) or simulated, with optional joint motors that pull it toward the animation.

use std::sync::Mutex;

use rapier3d::prelude::*;
use rigstream_anim::glam::{Affine3A, Quat, Vec3};
use rigstream_anim::{NO_PARENT, Skeleton, Transform};

use crate::PhysicsError;
use crate::error::{finite, non_negative};
use crate::profile::JointLimits;
use crate::ragdoll_def::{BodyDef, RagdollDef};

/// World-wide physics settings.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PhysicsConfig {
    /// Gravity, m/s².
    pub gravity: Vec3,
    /// Whether ragdolls of different characters collide with each other.
    pub ragdoll_vs_ragdoll: bool,
    /// Contact force (N) over which a ragdoll body reports an [`Impact`].
    pub impact_threshold: f32,
    /// Friction of ragdoll and scene colliders.
    pub friction: f32,
}

impl Default for PhysicsConfig {
    fn default() -> Self {
        Self {
            gravity: Vec3::new(0.0, -9.81, 0.0),
            ragdoll_vs_ragdoll: true,
            impact_threshold: 2_000.0,
            friction: 0.8,
        }
    }
}

/// A fixed scene collider.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum SceneCollider {
    /// An infinite ground plane at height `y` (normal +y).
    Ground {
        /// Height of the plane.
        y: f32,
    },
    /// A box.
    Box {
        /// Centre.
        center: Vec3,
        /// Half extents.
        half_extents: Vec3,
        /// Rotation about +y, degrees.
        yaw_deg: f32,
    },
    /// A sphere.
    Sphere {
        /// Centre.
        center: Vec3,
        /// Radius.
        radius: f32,
    },
}

/// A ragdoll body pushed hard by a contact (over [`PhysicsConfig::impact_threshold`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Impact {
    /// The character.
    pub character: u32,
    /// The body's index in the ragdoll.
    pub body: u16,
    /// Total contact force, N.
    pub force: f32,
}

/// One character's ragdoll in a [`RagdollWorld`]: handles and per-body state.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Ragdoll {
    /// The character it belongs to.
    pub character: u32,
    anchor: RigidBodyHandle,
    bodies: Vec<RigidBodyHandle>,
    limit_joints: Vec<Option<ImpulseJointHandle>>,
    motor_joints: Vec<Option<ImpulseJointHandle>>,
    simulated: Vec<bool>,
    powered: Option<[f32; 2]>,
    scale: f32,
}

impl Ragdoll {
    /// Which bodies are simulated (the others follow the animation).
    pub fn simulated(&self) -> &[bool] {
        &self.simulated
    }

    /// Motor (stiffness, damping), when powered.
    pub fn powered(&self) -> Option<[f32; 2]> {
        self.powered
    }

    /// Whether any body is simulated.
    pub fn any_simulated(&self) -> bool {
        self.simulated.iter().any(|s| *s)
    }
}

/// Speed (m/s of a body's farthest point) under which a ragdoll body may sleep.
pub const SLEEP_SPEED: f32 = 0.12;

/// Joint friction (acceleration-based damping of every free joint angle, 1/s).
pub const JOINT_FRICTION: f32 = 3.0;

const RAGDOLL_FLAG: u128 = 1 << 127;

fn pack(character: u32, body: u16, parent: u16, grand: u16) -> u128 {
    RAGDOLL_FLAG
        | ((character as u128) << 48)
        | ((body as u128) << 32)
        | ((parent as u128) << 16)
        | grand as u128
}

fn unpack(data: u128) -> Option<(u32, u16, u16, u16)> {
    (data & RAGDOLL_FLAG != 0).then_some((
        (data >> 48) as u32,
        (data >> 32) as u16,
        (data >> 16) as u16,
        data as u16,
    ))
}

struct Filter {
    ragdoll_vs_ragdoll: bool,
}

impl PhysicsHooks for Filter {
    fn filter_contact_pair(&self, cx: &PairFilterContext) -> Option<SolverFlags> {
        let a = unpack(cx.colliders[cx.collider1].user_data);
        let b = unpack(cx.colliders[cx.collider2].user_data);
        if let (Some(a), Some(b)) = (a, b) {
            if a.0 == b.0 {
                // Bodies of one ragdoll up to two joints apart (parent, grandparent,
                // siblings) overlap by construction: no contacts between them.
                let near = a.1 == b.2
                    || a.1 == b.3
                    || b.1 == a.2
                    || b.1 == a.3
                    || (a.2 == b.2 && a.2 != u16::MAX);
                if near {
                    return None;
                }
            } else if !self.ragdoll_vs_ragdoll {
                return None;
            }
        }
        Some(SolverFlags::COMPUTE_RIGID_IMPULSES)
    }
}

#[derive(Default)]
struct Collector {
    impacts: Mutex<Vec<(ColliderHandle, ColliderHandle, f32)>>,
}

impl EventHandler for Collector {
    fn handle_collision_event(
        &self,
        _: &RigidBodySet,
        _: &ColliderSet,
        _: CollisionEvent,
        _: Option<&ContactPair>,
    ) {
    }

    fn handle_contact_force_event(
        &self,
        dt: Real,
        _: &RigidBodySet,
        _: &ColliderSet,
        pair: &ContactPair,
        total: Real,
    ) {
        let started = ContactForceEvent::from_contact_pair(dt, pair, total).started;
        if started && let Ok(mut v) = self.impacts.lock() {
            v.push((pair.collider1, pair.collider2, total));
        }
    }

    fn handle_soft_body_tear_event(&self, _: &SoftBodySet, _: &SoftBodyTearEvent) {}
}

/// A joint the projection pass keeps within its limits (see [`RagdollWorld::step`]).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
struct Projected {
    joint: ImpulseJointHandle,
    parent: RigidBodyHandle,
    child: RigidBodyHandle,
    frame_parent: Quat,
    frame_child: Quat,
    limits: JointLimits,
}

/// How far past a limit the solver may leave a joint before the projection pass puts it
/// back on the limit, degrees.
pub const PROJECTION_TOLERANCE_DEG: f32 = 2.5;

/// How far past a limit a slow joint may rest before the projection pass moves it, degrees.
pub const PROJECTION_RESTING_DEG: f32 = 6.0;

/// One scene's physics world.
#[derive(serde::Serialize, serde::Deserialize)]
pub struct RagdollWorld {
    world: PhysicsWorld,
    config: PhysicsConfig,
    scene: Vec<SceneCollider>,
    projected: Vec<Projected>,
}

impl std::fmt::Debug for RagdollWorld {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RagdollWorld")
            .field("bodies", &self.world.bodies.len())
            .field("config", &self.config)
            .finish()
    }
}

/// A body's world pose from a joint's world transform (scale removed).
fn pose_of(m: &Affine3A) -> Pose {
    let (_, r, t) = m.to_scale_rotation_translation();
    Pose::from_parts(t, r.normalize())
}

impl RagdollWorld {
    /// An empty world stepping at `tick_hz`.
    pub fn new(config: PhysicsConfig, tick_hz: u32) -> Self {
        let mut world = PhysicsWorld::new();
        world.gravity = config.gravity;
        world.integration_parameters.dt = 1.0 / tick_hz.max(1) as f32;
        // Joint chains under gravity sag without warm starting (each step would start the
        // joint impulses from zero with 4 iterations for a 16-body chain).
        world.integration_parameters.warmstart_joints = true;
        Self {
            world,
            config,
            scene: Vec::new(),
            projected: Vec::new(),
        }
    }

    /// The settings.
    pub fn config(&self) -> PhysicsConfig {
        self.config
    }

    /// Scene colliders added so far.
    pub fn scene(&self) -> &[SceneCollider] {
        &self.scene
    }

    /// Number of rigid bodies (ragdoll bodies and anchors).
    pub fn body_count(&self) -> usize {
        self.world.bodies.len()
    }

    /// Simulated bodies that are awake.
    pub fn awake_dynamic_bodies(&self) -> usize {
        self.world
            .bodies
            .iter()
            .filter(|(_, b)| b.is_dynamic() && !b.is_sleeping())
            .count()
    }

    /// Changes the step length.
    pub fn set_tick_hz(&mut self, tick_hz: u32) {
        self.world.integration_parameters.dt = 1.0 / tick_hz.max(1) as f32;
    }

    /// Adds a fixed collider.
    ///
    /// # Errors
    /// [`PhysicsError::BadValue`] for a non-finite or non-positive size.
    pub fn add_collider(&mut self, c: SceneCollider) -> Result<(), PhysicsError> {
        let builder = match c {
            SceneCollider::Ground { y } => {
                finite("ground height", y)?;
                // A thick slab rather than a half-space: the same contacts, and boxes are
                // what every broad phase handles best.
                ColliderBuilder::cuboid(1.0e3, 1.0, 1.0e3).translation(Vec3::new(0.0, y - 1.0, 0.0))
            }
            SceneCollider::Box {
                center,
                half_extents,
                yaw_deg,
            } => {
                for v in center.to_array().into_iter().chain([yaw_deg]) {
                    finite("box centre and yaw", v)?;
                }
                for v in half_extents.to_array() {
                    positive("box half extent", v)?;
                }
                ColliderBuilder::cuboid(half_extents.x, half_extents.y, half_extents.z).position(
                    Pose::from_parts(center, Quat::from_rotation_y(yaw_deg.to_radians())),
                )
            }
            SceneCollider::Sphere { center, radius } => {
                for v in center.to_array() {
                    finite("sphere centre", v)?;
                }
                positive("sphere radius", radius)?;
                ColliderBuilder::ball(radius).translation(center)
            }
        };
        self.world
            .colliders
            .insert(builder.friction(self.config.friction).build());
        self.scene.push(c);
        Ok(())
    }

    /// Adds a ragdoll for `character` with every body kinematic at the pose `joints` (world
    /// transforms of every skeleton joint). `scale` is the character's world scale.
    pub fn add_ragdoll(
        &mut self,
        character: u32,
        def: &RagdollDef,
        joints: &[Affine3A],
        scale: f32,
    ) -> Ragdoll {
        let s = if scale.is_finite() && scale > 0.0 {
            scale
        } else {
            1.0
        };
        // The anchor a powered root is pulled toward, at the root body's pose.
        let root_pose = pose_of(&joints[def.bodies[0].lead as usize]);
        let anchor = self.world.bodies.insert(
            RigidBodyBuilder::kinematic_position_based()
                .pose(root_pose)
                .user_data(character as u128)
                .build(),
        );
        // One kinematic body with its capsule per ragdoll body.
        let bodies: Vec<RigidBodyHandle> = (0..def.bodies.len())
            .map(|i| self.insert_body(character, def, i, joints, s))
            .collect();
        // The limited joint of every body to its parent.
        let limit_joints = (0..def.bodies.len())
            .map(|i| self.insert_limit_joint(def, i, &bodies, joints))
            .collect();
        Ragdoll {
            character,
            anchor,
            motor_joints: vec![None; bodies.len()],
            simulated: vec![false; bodies.len()],
            bodies,
            limit_joints,
            powered: None,
            scale: s,
        }
    }

    /// Body `i` of `def`, kinematic at its lead joint's pose, with its capsule collider (at
    /// scale `s`, density giving the body's mass; the user data names its character, parent
    /// and grandparent so the contact filter can skip jointed neighbours).
    fn insert_body(
        &mut self,
        character: u32,
        def: &RagdollDef,
        i: usize,
        joints: &[Affine3A],
        s: f32,
    ) -> RigidBodyHandle {
        let b = &def.bodies[i];
        let pose = pose_of(&joints[b.lead as usize]);
        let handle = self.world.bodies.insert(
            RigidBodyBuilder::kinematic_position_based()
                .pose(pose)
                .linear_damping(0.05)
                .angular_damping(0.5)
                .user_data(character as u128)
                .build(),
        );
        let parent = b.parent.unwrap_or(u16::MAX);
        let grand = b
            .parent
            .and_then(|p| def.bodies[p as usize].parent)
            .unwrap_or(u16::MAX);
        let r = b.radius * s;
        let h = b.half_height * s;
        let volume =
            std::f32::consts::PI * r * r * 2.0 * h + 4.0 / 3.0 * std::f32::consts::PI * r.powi(3);
        let collider = ColliderBuilder::capsule_y(h, r)
            .position(Pose::from_parts(b.shape_offset * s, b.shape_rotation))
            .density(b.mass / volume.max(1e-12))
            .friction(self.config.friction)
            .user_data(pack(character, i as u16, parent, grand))
            .active_hooks(ActiveHooks::FILTER_CONTACT_PAIRS)
            .active_events(ActiveEvents::CONTACT_FORCE_EVENTS)
            .contact_force_event_threshold(self.config.impact_threshold)
            .build();
        self.world
            .colliders
            .insert_with_parent(collider, handle, &mut self.world.bodies);
        // A settling ragdoll rocks on its contacts at a few cm/s for a long time; let it fall
        // asleep from there (rapier's default is 5 cm/s).
        if let Some(body) = self.world.bodies.get_mut(handle) {
            body.activation_mut().normalized_linear_threshold = SLEEP_SPEED;
        }
        handle
    }

    /// The limited joint between body `i` and its parent (none for the root or a free
    /// joint), anchored where the lead joint sits in the parent's frame at `joints`; hard
    /// limits are also put on the projection pass's list.
    fn insert_limit_joint(
        &mut self,
        def: &RagdollDef,
        i: usize,
        bodies: &[RigidBodyHandle],
        joints: &[Affine3A],
    ) -> Option<ImpulseJointHandle> {
        let b = &def.bodies[i];
        let p = b.parent?;
        let (mut f1, f2) = joint_frames(def, i);
        let parent = pose_of(&joints[def.bodies[p as usize].lead as usize]);
        f1.translation =
            parent.inverse_transform_point(pose_of(&joints[b.lead as usize]).translation);
        let builder = limit_joint_builder(b, def.soft_limits)?
            .local_frame1(f1)
            .local_frame2(f2);
        let h =
            self.world
                .impulse_joints
                .insert(bodies[p as usize], bodies[i], builder.build(), true);
        // Soft limits are meant to give: no projection for them.
        if def.soft_limits.is_none() {
            self.projected.push(Projected {
                joint: h,
                parent: bodies[p as usize],
                child: bodies[i],
                frame_parent: b.frame_parent,
                frame_child: b.frame_child,
                limits: b.limits,
            });
        }
        Some(h)
    }

    /// Removes a ragdoll's bodies, colliders and joints.
    pub fn remove_ragdoll(&mut self, r: &Ragdoll) {
        for h in r.bodies.iter().chain([&r.anchor]) {
            self.world.remove_body(*h);
        }
        self.projected.retain(|t| !r.bodies.contains(&t.child));
    }

    /// Makes the bodies flagged in `which` simulated and the others kinematic.
    pub fn set_simulated(&mut self, r: &mut Ragdoll, which: &[bool]) {
        for (i, h) in r.bodies.iter().enumerate() {
            let on = which.get(i).copied().unwrap_or(false);
            if on != r.simulated[i]
                && let Some(b) = self.world.bodies.get_mut(*h)
            {
                b.set_body_type(
                    if on {
                        RigidBodyType::Dynamic
                    } else {
                        RigidBodyType::KinematicPositionBased
                    },
                    true,
                );
            }
            r.simulated[i] = on;
        }
    }

    /// Turns joint motors on (stiffness, damping: acceleration-based, per radian and per
    /// metre) or off. Powered bodies are simulated; the root is pulled toward the animated
    /// root through an anchor that follows it.
    ///
    /// # Errors
    /// [`PhysicsError::BadValue`] for a negative or non-finite gain.
    pub fn set_powered(
        &mut self,
        r: &mut Ragdoll,
        def: &RagdollDef,
        gains: Option<[f32; 2]>,
    ) -> Result<(), PhysicsError> {
        if let Some([k, d]) = gains {
            non_negative("motor stiffness", k)?;
            non_negative("motor damping", d)?;
        }
        for h in r.motor_joints.iter_mut() {
            if let Some(h) = h.take() {
                self.world.impulse_joints.remove(h, true);
            }
        }
        r.powered = gains;
        let Some([k, d]) = gains else { return Ok(()) };
        for (i, b) in def.bodies.iter().enumerate() {
            let (p, axes) = match b.parent {
                None => (
                    r.anchor,
                    [
                        JointAxis::LinX,
                        JointAxis::LinY,
                        JointAxis::LinZ,
                        JointAxis::AngX,
                        JointAxis::AngY,
                        JointAxis::AngZ,
                    ]
                    .as_slice(),
                ),
                Some(p) => (
                    r.bodies[p as usize],
                    [JointAxis::AngX, JointAxis::AngY, JointAxis::AngZ].as_slice(),
                ),
            };
            let mut builder =
                GenericJointBuilder::new(JointAxesMask::empty()).contacts_enabled(false);
            for a in axes {
                builder = builder.motor_position(*a, 0.0, k, d);
            }
            r.motor_joints[i] = Some(self.world.impulse_joints.insert(
                p,
                r.bodies[i],
                builder.build(),
                true,
            ));
        }
        Ok(())
    }

    /// Sets this tick's targets from the animated pose (`joints`: world transforms of every
    /// skeleton joint): kinematic bodies move there, motors aim there.
    pub fn drive(&mut self, r: &Ragdoll, def: &RagdollDef, joints: &[Affine3A]) {
        let root = pose_of(&joints[def.bodies[0].lead as usize]);
        if let Some(a) = self.world.bodies.get_mut(r.anchor) {
            a.set_next_kinematic_position(root);
        }
        for (i, b) in def.bodies.iter().enumerate() {
            let target = pose_of(&joints[b.lead as usize]);
            // Joint anchors follow the animated bone offsets (merged joints such as
            // clavicles move them); a fully simulated pair keeps the last animated offset.
            if let (Some(p), Some(h)) = (b.parent, r.limit_joints[i])
                && !(r.simulated[i] && r.simulated[p as usize] && r.powered.is_none())
            {
                let parent = pose_of(&joints[def.bodies[p as usize].lead as usize]);
                let offset = parent.inverse_transform_point(target.translation);
                if let Some(j) = self.world.impulse_joints.get_mut(h, false) {
                    let mut f1 = j.data.local_frame1;
                    if (f1.translation - offset).length_squared() > 1e-12 {
                        f1.translation = offset;
                        j.data.set_local_frame1(f1);
                    }
                }
            }
            if !r.simulated[i]
                && let Some(body) = self.world.bodies.get_mut(r.bodies[i])
            {
                body.set_next_kinematic_position(target);
            }
            if let Some(h) = r.motor_joints[i] {
                // Motor frames: the child's frame is the body itself, the parent's frame is
                // where the child's body would be in the animated pose, so "zero error"
                // means "as animated".
                let rel = match b.parent {
                    None => Pose::IDENTITY,
                    Some(p) => {
                        pose_of(&joints[def.bodies[p as usize].lead as usize]).inverse() * target
                    }
                };
                if let Some(j) = self.world.impulse_joints.get_mut(h, true) {
                    j.data.set_local_frame1(rel);
                    j.data.set_local_frame2(Pose::IDENTITY);
                }
            }
        }
    }

    /// Teleports every body to the pose (and zeroes velocities): used when a ragdoll is
    /// (re)created mid-scene.
    pub fn place(&mut self, r: &Ragdoll, def: &RagdollDef, joints: &[Affine3A]) {
        for (i, b) in def.bodies.iter().enumerate() {
            if let Some(body) = self.world.bodies.get_mut(r.bodies[i]) {
                body.set_position(pose_of(&joints[b.lead as usize]), true);
                body.set_linvel(Vec3::ZERO, true);
                body.set_angvel(Vec3::ZERO, true);
            }
        }
    }

    /// Applies an impulse (N·s, world space) at the centre of body `body`.
    ///
    /// # Errors
    /// [`PhysicsError::NotSimulated`] when the body follows the animation,
    /// [`PhysicsError::BadValue`] for a non-finite impulse.
    pub fn impulse(
        &mut self,
        r: &Ragdoll,
        def: &RagdollDef,
        body: usize,
        impulse: Vec3,
    ) -> Result<(), PhysicsError> {
        for v in impulse.to_array() {
            finite("impulse", v)?;
        }
        if !r.simulated.get(body).copied().unwrap_or(false) {
            return Err(PhysicsError::NotSimulated(def.bodies[body].name.clone()));
        }
        if let Some(b) = self.world.bodies.get_mut(r.bodies[body]) {
            b.apply_impulse(impulse, true);
        }
        Ok(())
    }

    /// Advances the world one step; returns the impacts that crossed the threshold.
    pub fn step(&mut self) -> Vec<Impact> {
        let hooks = Filter {
            ragdoll_vs_ragdoll: self.config.ragdoll_vs_ragdoll,
        };
        let events = Collector::default();
        self.world.step_with_events(&hooks, &events);
        self.project();
        let mut out = Vec::new();
        for (c1, c2, force) in events.impacts.into_inner().unwrap_or_default() {
            for c in [c1, c2] {
                if let Some((character, body, _, _)) = self
                    .world
                    .colliders
                    .get(c)
                    .and_then(|c| unpack(c.user_data))
                {
                    out.push(Impact {
                        character,
                        body,
                        force,
                    });
                }
            }
        }
        out.sort_by_key(|a| (a.character, a.body));
        out.dedup_by(|a, b| a.character == b.character && a.body == b.body);
        out
    }

    /// Joint projection (as PhysX does for ragdolls): an impulse solver lets a light limb
    /// pass its limits when a heavy body lands on it. After each step, every simulated body
    /// whose joint is more than [`PROJECTION_TOLERANCE_DEG`] past a limit (or off its hinge)
    /// is turned back onto the limit about its anchor, and its angular velocity relative to
    /// its parent is dropped. Parents first, so corrections carry down the chain.
    fn project(&mut self) {
        let tol = PROJECTION_TOLERANCE_DEG.to_radians();
        for t in &self.projected {
            let (Some(b1), Some(b2)) = (
                self.world.bodies.get(t.parent),
                self.world.bodies.get(t.child),
            ) else {
                continue;
            };
            if !b2.is_dynamic() || b2.is_sleeping() {
                continue;
            }
            let (r1, p1, w1) = (*b1.rotation(), *b1.position(), b1.angvel());
            let Some(j) = self.world.impulse_joints.get(t.joint) else {
                continue;
            };
            let anchor = p1 * j.data.local_frame1.translation;
            let f1 = r1 * t.frame_parent;
            let mut q = f1.inverse() * (*b2.rotation() * t.frame_child);
            if q.w < 0.0 {
                q = -q;
            }
            let Some(fixed) = clamp_to_limits(q, t.limits, tol) else {
                continue;
            };
            // A limb resting a few degrees past its limit under load is the solver's steady
            // state: putting it back every step would fight the contacts and keep the
            // island awake. Slow joints are projected only when far out.
            let slow = (b2.angvel() - w1).length() < 0.5 && b2.linvel().length() < SLEEP_SPEED;
            if slow && q.angle_between(fixed) < PROJECTION_RESTING_DEG.to_radians() {
                continue;
            }

            let r2 = (f1 * fixed * t.frame_child.inverse()).normalize();
            if let Some(b2) = self.world.bodies.get_mut(t.child) {
                // No wake-up: a projection must not keep a resting island awake.
                b2.set_position(Pose::from_parts(anchor, r2), false);
                b2.set_angvel(w1, false);
            }
        }
    }

    /// A body's world pose.
    pub fn body_pose(&self, r: &Ragdoll, body: usize) -> Option<(Vec3, Quat)> {
        self.world
            .bodies
            .get(*r.bodies.get(body)?)
            .map(|b| (b.translation(), *b.rotation()))
    }

    /// A body's linear and angular velocity.
    pub fn body_velocity(&self, r: &Ragdoll, body: usize) -> Option<(Vec3, Vec3)> {
        self.world
            .bodies
            .get(*r.bodies.get(body)?)
            .map(|b| (b.linvel(), b.angvel()))
    }

    /// A body's mass, kg.
    pub fn body_mass(&self, r: &Ragdoll, body: usize) -> Option<f32> {
        self.world
            .bodies
            .get(*r.bodies.get(body)?)
            .map(|b| b.mass())
    }

    /// Whether bodies `a` and `b` of the ragdoll have an active contact this step.
    pub fn touching(&self, r: &Ragdoll, a: usize, b: usize) -> bool {
        let c = |i: usize| {
            r.bodies
                .get(i)
                .and_then(|h| self.world.bodies.get(*h))
                .and_then(|b| b.colliders().first().copied())
        };
        let (Some(ca), Some(cb)) = (c(a), c(b)) else {
            return false;
        };
        self.world
            .narrow_phase
            .contact_pair(ca, cb)
            .is_some_and(|p| p.has_any_active_contact())
    }

    /// Whether every simulated body of the ragdoll sleeps.
    pub fn is_resting(&self, r: &Ragdoll) -> bool {
        r.bodies
            .iter()
            .zip(&r.simulated)
            .filter(|(_, s)| **s)
            .all(|(h, _)| self.world.bodies.get(*h).is_none_or(|b| b.is_sleeping()))
    }

    /// Joint angles of body `body` relative to its parent body, in degrees, measured as the
    /// solver measures its limits: [twist or hinge angle, swing (the angle between the two
    /// frames' x axes), and for hinges the largest off-hinge component].
    pub fn joint_angles(&self, r: &Ragdoll, def: &RagdollDef, body: usize) -> Option<[f32; 3]> {
        let parent = def.bodies.get(body)?.parent? as usize;
        let b1 = self.world.bodies.get(*r.bodies.get(parent)?)?;
        let b2 = self.world.bodies.get(*r.bodies.get(body)?)?;
        let f1 = *b1.rotation() * def.bodies[body].frame_parent;
        let f2 = *b2.rotation() * def.bodies[body].frame_child;
        let mut q = f1.inverse() * f2;
        if q.w < 0.0 {
            q = -q;
        }
        let a = |x: f32| (2.0 * x.atan2(q.w)).to_degrees();
        let swing = (f1 * Vec3::X).angle_between(f2 * Vec3::X).to_degrees();
        Some([a(q.x), swing, a(q.y).abs().max(a(q.z).abs())])
    }

    /// Distance between the two anchor points of body `body`'s joint (joint drift), metres.
    pub fn joint_gap(&self, r: &Ragdoll, body: usize) -> Option<f32> {
        let h = (*r.limit_joints.get(body)?)?;
        let j = self.world.impulse_joints.get(h)?;
        let p1 = *self.world.bodies.get(j.body1())?.position() * j.data.local_frame1.translation;
        let p2 = *self.world.bodies.get(j.body2())?.position() * j.data.local_frame2.translation;
        Some((p1 - p2).length())
    }

    /// Writes simulated bodies back into the local pose: the root body's position and
    /// orientation, every other simulated body's orientation (bone lengths stay as animated). Joints a body carries without leading it keep their animated values.
    pub fn write_back(
        &self,
        r: &Ragdoll,
        def: &RagdollDef,
        skeleton: &Skeleton,
        world: &Transform,
        pose: &mut [Transform],
    ) {
        let parents = skeleton.parents();
        let n = pose.len().min(parents.len());
        // World rotation and affine of every joint, recomputed as leads are overwritten.
        let mut rot = vec![Quat::IDENTITY; n];
        let mut aff = vec![Affine3A::IDENTITY; n];
        let root = world.to_affine();
        let mut lead_of = vec![u16::MAX; n];
        for (i, b) in def.bodies.iter().enumerate() {
            if (b.lead as usize) < n {
                lead_of[b.lead as usize] = i as u16;
            }
        }
        for j in 0..n {
            let (prot, paff) = if parents[j] == NO_PARENT {
                (world.rotation, root)
            } else {
                (rot[parents[j] as usize], aff[parents[j] as usize])
            };
            let b = lead_of[j];
            if b != u16::MAX
                && r.simulated[b as usize]
                && let Some(body) = self.world.bodies.get(r.bodies[b as usize])
            {
                let q = (prot.inverse() * *body.rotation()).normalize();
                pose[j].rotation = q;
                if b == 0 {
                    pose[j].translation = paff.inverse().transform_point3(body.translation());
                }
            }
            rot[j] = (prot * pose[j].rotation).normalize();
            aff[j] = paff * pose[j].to_affine();
        }
    }

    /// Whether the root body lies face up (its forward points up), for choosing a get-up clip.
    pub fn facing_up(&self, r: &Ragdoll, def: &RagdollDef) -> bool {
        let Some((_, q)) = self.body_pose(r, 0) else {
            return true;
        };
        let b = &def.bodies[0];
        let build_rot = def.build_pose[b.lead as usize]
            .to_scale_rotation_translation()
            .1
            .normalize();
        let local_forward = build_rot.inverse() * def.forward;
        (q * local_forward).y >= 0.0
    }

    /// The ragdoll's scale.
    pub fn scale_of(r: &Ragdoll) -> f32 {
        r.scale
    }
}

/// The joint rotation `q` (in the joint frame) put back within `limits`, or None when it is
/// within them (plus `tol`, radians).
fn clamp_to_limits(q: Quat, limits: JointLimits, tol: f32) -> Option<Quat> {
    // Swing-twist about x: q = swing · twist.
    let twist_of = |q: Quat| Quat::from_xyzw(q.x, 0.0, 0.0, q.w).normalize();
    let twist = twist_of(q);
    let t = 2.0 * twist.x.atan2(twist.w);
    let swing = (q * twist.inverse()).normalize();
    match limits {
        JointLimits::Spherical {
            twist_deg,
            swing_deg,
        } => {
            let [lo, hi] = deg2(twist_deg);
            let cone = swing_deg.to_radians();
            let s = 2.0 * swing.w.clamp(-1.0, 1.0).acos();
            let s = if s > std::f32::consts::PI {
                2.0 * std::f32::consts::PI - s
            } else {
                s
            };
            if t >= lo - tol && t <= hi + tol && s <= cone + tol {
                return None;
            }
            let t2 = t.clamp(lo, hi);
            let swing2 = if s > cone {
                let axis = Vec3::new(swing.x, swing.y, swing.z).normalize_or(Vec3::Y);
                Quat::from_axis_angle(axis * if swing.w < 0.0 { -1.0 } else { 1.0 }, cone)
            } else {
                swing
            };
            Some((swing2 * Quat::from_rotation_x(t2)).normalize())
        }
        JointLimits::Revolute { limits_deg } => {
            let [lo, hi] = deg2(limits_deg);
            let off = 2.0 * swing.w.abs().clamp(0.0, 1.0).acos();
            if t >= lo - tol && t <= hi + tol && off <= tol {
                return None;
            }
            Some(Quat::from_rotation_x(t.clamp(lo, hi)))
        }
        JointLimits::Fixed => {
            let off = 2.0 * q.w.abs().clamp(0.0, 1.0).acos();
            (off > tol).then_some(Quat::IDENTITY)
        }
        JointLimits::Free => None,
    }
}

fn deg2(d: [f32; 2]) -> [f32; 2] {
    [d[0].to_radians(), d[1].to_radians()]
}

fn positive(what: &'static str, v: f32) -> Result<f32, PhysicsError> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(PhysicsError::BadValue {
            what,
            expect: "finite and > 0",
            value: v,
        })
    }
}

/// The joint between body `i` and its parent, in both bodies' frames (the anchor is set
/// from the current pose by the caller).
fn joint_frames(def: &RagdollDef, i: usize) -> (Pose, Pose) {
    let b = &def.bodies[i];
    (
        Pose::from_parts(Vec3::ZERO, b.frame_parent),
        Pose::from_parts(Vec3::ZERO, b.frame_child),
    )
}

/// The joint of body `b` to its parent without its frames: locked axes and limits by its
/// kind, joint friction on every free angle, softness for soft limits (None for a free
/// joint).
fn limit_joint_builder(b: &BodyDef, soft_limits: Option<[f32; 2]>) -> Option<GenericJointBuilder> {
    let mut builder = match b.limits {
        JointLimits::Free => return None,
        JointLimits::Fixed => GenericJointBuilder::new(JointAxesMask::LOCKED_FIXED_AXES),
        JointLimits::Revolute { limits_deg } => {
            GenericJointBuilder::new(JointAxesMask::LOCKED_REVOLUTE_AXES)
                .limits(JointAxis::AngX, deg2(limits_deg))
        }
        JointLimits::Spherical {
            twist_deg,
            swing_deg,
        } => GenericJointBuilder::new(JointAxesMask::LOCKED_SPHERICAL_AXES)
            // A swing cone (rapier's coupled limit on the angle between the two bone axes)
            // and a twist range. The twist row pushes about the parent's axis, which lets a
            // far-swung bone spin past its twist limit under load: the projection pass puts
            // it back.
            .coupled_axes(JointAxesMask::ANG_Y | JointAxesMask::ANG_Z)
            .limits(JointAxis::AngX, deg2(twist_deg))
            .limits(JointAxis::AngY, [0.0, swing_deg.to_radians()])
            .limits(JointAxis::AngZ, [0.0, swing_deg.to_radians()]),
    }
    .contacts_enabled(false);
    // Joint friction: a velocity motor toward rest on every free angle, so a limp body
    // settles instead of rocking on its contacts.
    for axis in [JointAxis::AngX, JointAxis::AngY, JointAxis::AngZ] {
        let free = match b.limits {
            JointLimits::Revolute { .. } => axis == JointAxis::AngX,
            JointLimits::Spherical { .. } => true,
            _ => false,
        };
        if free {
            builder = builder.motor_velocity(axis, 0.0, JOINT_FRICTION);
        }
    }
    if let Some([freq, ratio]) = soft_limits {
        builder = builder.softness(SpringCoefficients::new(freq, ratio));
    }
    Some(builder)
}
