//! Ragdolls in the world: commands that switch a character between animation,
//! full, partial and powered ragdoll and back, and the Physics stage that drives the bodies
//! from the pose, steps the scene's rapier world and writes simulated bodies back into the
//! pose. Serial and in character order, so a scene's digest is the same with any thread
//! count.

use rigstream_anim::glam::{Affine3A, Vec3};
use rigstream_anim::{LoopMode, Transform, local_to_model};
use rigstream_physics::{PhysicsConfig, RagdollDef, RagdollWorld, SceneCollider};

use crate::SimError;
use crate::controller::LayerOp;
use crate::easing::Easing;
use crate::event::{Event, EventKind, NO_CLIP};
use crate::world::{Character, PhysicsMode, World};

/// The most characters with a ragdoll in one world (about 5 ms of physics per 50 here, see
/// `docs/benchmarks.md`).
pub const MAX_RAGDOLLS: usize = 256;

/// A ragdoll command for one character.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum RagdollCommand {
    /// Follow the animation; the ragdoll's bodies stay in the world kinematically, so other
    /// bodies can hit the character (attaches a ragdoll if it has none).
    Animate,
    /// Go limp: every body simulated.
    Ragdoll,
    /// Let the subtree of the body carrying `joint` go limp; the rest keeps animating.
    Partial {
        /// A joint of the subtree's root body.
        joint: u16,
    },
    /// Simulate every body with joint motors pulling it toward the animation (hits look
    /// physical, the motion goes on).
    Power {
        /// Motor stiffness (acceleration-based, 1/s² per radian).
        stiffness: f32,
        /// Motor damping (1/s).
        damping: f32,
    },
    /// Turn the motors off (a powered ragdoll goes limp).
    Unpower,
    /// An impulse (N·s, world space) at the body carrying `joint` (a hit reaction).
    Impulse {
        /// The joint hit.
        joint: u16,
        /// The impulse.
        impulse: Vec3,
    },
    /// Blend from the physical pose into a clip over `duration` seconds: `face_up_clip` when
    /// the pelvis lies face up, else `face_down_clip` (get-up).
    BlendBack {
        /// Blend length in seconds.
        duration: f32,
        /// Clip when lying face up.
        face_up_clip: u16,
        /// Clip when lying face down.
        face_down_clip: u16,
    },
}

/// World transforms of every joint of a pose.
fn world_joints(c: &Character, pose: &[Transform]) -> Vec<Affine3A> {
    let mut out = vec![Affine3A::IDENTITY; pose.len()];
    let _ = local_to_model(&c.asset.skeleton, pose, &c.world.to_affine(), &mut out);
    out
}

impl World {
    /// The physics world, once a collider or ragdoll made one.
    pub fn physics(&self) -> Option<&RagdollWorld> {
        self.physics.as_ref()
    }

    /// Settings for the physics world (gravity, impact threshold, ragdoll-vs-ragdoll); only
    /// before the first collider or ragdoll creates it.
    ///
    /// # Errors
    /// [`SimError::Definition`] once the physics world exists.
    pub fn set_physics_config(&mut self, config: PhysicsConfig) -> Result<(), SimError> {
        if self.physics.is_some() {
            return Err(SimError::Definition(
                "physics settings must come before the first collider or ragdoll".into(),
            ));
        }
        self.physics_config = config;
        Ok(())
    }

    fn physics_mut(&mut self) -> &mut RagdollWorld {
        let (config, hz) = (self.physics_config, self.tick_hz());
        self.physics
            .get_or_insert_with(|| RagdollWorld::new(config, hz))
    }

    /// Adds a fixed scene collider (ground, box, sphere).
    ///
    /// # Errors
    /// [`SimError::Physics`] for a bad size.
    pub fn add_collider(&mut self, collider: SceneCollider) -> Result<(), SimError> {
        Ok(self.physics_mut().add_collider(collider)?)
    }

    /// Applies a ragdoll command to character index `i`.
    pub(crate) fn apply_ragdoll(
        &mut self,
        i: usize,
        cmd: RagdollCommand,
        tick: u64,
        events: &mut Vec<Event>,
    ) -> Result<(), SimError> {
        let def = self.characters[i]
            .asset
            .ragdoll
            .clone()
            .ok_or_else(|| SimError::NoRagdoll(self.characters[i].asset.name.clone()))?;
        // Validate before touching anything.
        validate(&self.characters[i], &def, cmd)?;
        self.check_capacity(i)?;
        self.physics_mut();
        let physics = self.physics.as_mut().expect("created above");
        let c = &mut self.characters[i];
        if c.ragdoll.is_none() {
            let joints = world_joints(c, &c.pose);
            c.ragdoll = Some(physics.add_ragdoll(c.id, &def, &joints, c.world.scale.max_element()));
        }
        run_command(physics, c, &def, cmd, tick, events)
    }

    /// [`SimError::Definition`] when character `i` has no ragdoll yet and the world already
    /// holds [`MAX_RAGDOLLS`].
    fn check_capacity(&self, i: usize) -> Result<(), SimError> {
        if self.characters[i].ragdoll.is_some() {
            return Ok(());
        }
        let attached = self
            .characters
            .iter()
            .filter(|c| c.ragdoll.is_some())
            .count();
        if attached >= MAX_RAGDOLLS {
            return Err(SimError::Definition(format!(
                "a world holds at most {MAX_RAGDOLLS} ragdolls (physics cost grows with each); despawn one first"
            )));
        }
        Ok(())
    }

    /// The Physics stage.
    pub(crate) fn stage_physics(&mut self) {
        let dt = self.dt();
        let Some(physics) = self.physics.as_mut() else {
            return;
        };
        let tick = self.tick;
        for c in &mut self.characters {
            if c.ragdoll.is_none() {
                continue;
            }
            let Some(def) = c.asset.ragdoll.clone() else {
                continue;
            };
            if let PhysicsMode::BlendBack { elapsed, duration } = &mut c.physics {
                *elapsed += dt;
                if *elapsed >= *duration {
                    c.physics = PhysicsMode::Animated;
                    c.physics_weight = 0.0;
                    c.blend_from.clear();
                    self.events.push(Event {
                        tick,
                        sub_tick: 1.0,
                        character: c.id,
                        layer: 0,
                        kind: EventKind::BlendedBack,
                        clip: NO_CLIP,
                        marker: 0,
                    });
                }
            }
            blend_back_pose(c);
            let joints = world_joints(c, &c.pose);
            if let Some(r) = &c.ragdoll {
                physics.drive(r, &def, &joints);
            }
        }
        let impacts = physics.step();
        for c in &mut self.characters {
            write_back(c, physics);
        }
        for hit in impacts {
            let Ok(i) = self
                .characters
                .binary_search_by_key(&hit.character, |c| c.id)
            else {
                continue;
            };
            let c = &self.characters[i];
            let Some(def) = &c.asset.ragdoll else {
                continue;
            };
            self.events.push(Event {
                tick,
                sub_tick: 1.0,
                character: c.id,
                layer: 0,
                kind: EventKind::Impact,
                clip: NO_CLIP,
                marker: def.bodies.get(hit.body as usize).map_or(0, |b| b.lead),
            });
        }
    }

    /// After a restore: the poses the saved tick ended with (blend-back blends and simulated
    /// bodies written back over the re-evaluated animation).
    pub(crate) fn rederive_physics_poses(&mut self) {
        let Some(physics) = self.physics.as_ref() else {
            return;
        };
        for c in &mut self.characters {
            blend_back_pose(c);
            write_back(c, physics);
        }
    }
}

/// The command's joints, clips and values fit the character and its ragdoll.
fn validate(c: &Character, def: &RagdollDef, cmd: RagdollCommand) -> Result<(), SimError> {
    match cmd {
        RagdollCommand::Partial { joint } => {
            def.body_for(&c.asset.skeleton, joint as usize)?;
        }
        RagdollCommand::Impulse { joint, impulse } => {
            def.body_for(&c.asset.skeleton, joint as usize)?;
            for v in impulse.to_array() {
                crate::error::finite("impulse", v)?;
            }
        }
        RagdollCommand::Power { stiffness, damping } => {
            crate::error::non_negative("motor stiffness", stiffness)?;
            crate::error::non_negative("motor damping", damping)?;
        }
        RagdollCommand::BlendBack {
            duration,
            face_up_clip,
            face_down_clip,
        } => {
            crate::error::non_negative("blend-back duration", duration)?;
            let count = c.asset.clips.len();
            for clip in [face_up_clip, face_down_clip] {
                if clip as usize >= count {
                    return Err(SimError::UnknownClip {
                        clip: clip as usize,
                        count,
                    });
                }
            }
        }
        RagdollCommand::Animate | RagdollCommand::Ragdoll | RagdollCommand::Unpower => {}
    }
    Ok(())
}

/// A validated command on a character whose ragdoll is attached: which bodies simulate,
/// the motors, an impulse, or the start of a blend back.
fn run_command(
    physics: &mut RagdollWorld,
    c: &mut Character,
    def: &RagdollDef,
    cmd: RagdollCommand,
    tick: u64,
    events: &mut Vec<Event>,
) -> Result<(), SimError> {
    let r = c.ragdoll.as_mut().expect("attached above");
    let n = def.bodies.len();
    match cmd {
        RagdollCommand::Animate => {
            physics.set_powered(r, def, None)?;
            physics.set_simulated(r, &vec![false; n]);
            c.physics = PhysicsMode::Animated;
            c.physics_weight = 0.0;
            c.blend_from.clear();
        }
        RagdollCommand::Ragdoll => {
            physics.set_powered(r, def, None)?;
            physics.set_simulated(r, &vec![true; n]);
            c.physics = PhysicsMode::Ragdoll;
        }
        RagdollCommand::Partial { joint } => {
            let b = def.body_for(&c.asset.skeleton, joint as usize)?;
            physics.set_powered(r, def, None)?;
            physics.set_simulated(r, &def.subtree(b));
            c.physics = PhysicsMode::Partial { joint };
        }
        RagdollCommand::Power { stiffness, damping } => {
            physics.set_simulated(r, &vec![true; n]);
            physics.set_powered(r, def, Some([stiffness, damping]))?;
            c.physics = PhysicsMode::Powered { stiffness, damping };
        }
        RagdollCommand::Unpower => {
            if r.powered().is_some() {
                physics.set_powered(r, def, None)?;
                c.physics = PhysicsMode::Ragdoll;
            }
        }
        RagdollCommand::Impulse { joint, impulse } => {
            let b = def.body_for(&c.asset.skeleton, joint as usize)?;
            physics.impulse(r, def, b, impulse)?;
        }
        RagdollCommand::BlendBack {
            duration,
            face_up_clip,
            face_down_clip,
        } => {
            let clips = [face_up_clip, face_down_clip];
            begin_blend_back(physics, c, def, duration, clips, tick, events)?;
        }
    }
    Ok(())
}

/// The start of a blend back (when any body simulates): the character moved under its
/// pelvis body, the physical pose kept to blend from, every body kinematic again, and the
/// get-up clip (`clips[0]` face up, `clips[1]` face down) started on the base layer.
fn begin_blend_back(
    physics: &mut RagdollWorld,
    c: &mut Character,
    def: &RagdollDef,
    duration: f32,
    [face_up_clip, face_down_clip]: [u16; 2],
    tick: u64,
    events: &mut Vec<Event>,
) -> Result<(), SimError> {
    let r = c.ragdoll.as_mut().expect("attached above");
    if !r.any_simulated() {
        return Ok(());
    }
    let clip = if physics.facing_up(r, def) {
        face_up_clip
    } else {
        face_down_clip
    };
    // Move the character to where the body lies (same yaw and height): the clip's pelvis
    // then starts above the ragdoll's.
    let pelvis = def.bodies[0].lead as usize;
    let mut start = vec![Affine3A::IDENTITY; c.pose.len()];
    let _ = local_to_model(
        &c.asset.skeleton,
        &c.asset.references[clip as usize],
        &Affine3A::IDENTITY,
        &mut start,
    );
    if let Some((p, _)) = physics.body_pose(r, 0) {
        let offset = c.world.rotation * (Vec3::from(start[pelvis].translation) * c.world.scale);
        c.world.translation.x = p.x - offset.x;
        c.world.translation.z = p.z - offset.z;
    }
    let mut from = c.pose.clone();
    physics.write_back(r, def, &c.asset.skeleton, &c.world, &mut from);
    c.blend_from = from;
    physics.set_powered(r, def, None)?;
    physics.set_simulated(r, &vec![false; def.bodies.len()]);
    c.controller.apply(
        &c.asset,
        0,
        LayerOp::Play {
            clip,
            fade: 0.0,
            easing: Easing::Linear,
            mode: LoopMode::Once,
        },
        tick,
        c.id,
        events,
    )?;
    c.physics = PhysicsMode::BlendBack {
        elapsed: 0.0,
        duration,
    };
    Ok(())
}

/// During a blend back: the pose between the physical one and the animation, and the physics
/// weight (1 − the eased blend).
fn blend_back_pose(c: &mut Character) {
    let PhysicsMode::BlendBack { elapsed, duration } = c.physics else {
        return;
    };
    let w = if duration > 0.0 {
        Easing::Smoothstep.apply((elapsed / duration).clamp(0.0, 1.0))
    } else {
        1.0
    };
    for (p, f) in c.pose.iter_mut().zip(&c.blend_from) {
        p.translation = f.translation.lerp(p.translation, w);
        p.rotation = f.rotation.slerp(p.rotation, w).normalize();
        p.scale = f.scale.lerp(p.scale, w);
    }
    c.physics_weight = 1.0 - w;
}

/// Simulated bodies into the pose.
fn write_back(c: &mut Character, physics: &RagdollWorld) {
    let (Some(r), Some(def)) = (&c.ragdoll, &c.asset.ragdoll) else {
        return;
    };
    if !r.any_simulated() {
        return;
    }
    physics.write_back(r, def, &c.asset.skeleton, &c.world, &mut c.pose);
    c.physics_weight = 1.0;
}
