//! The world: many characters advanced on a fixed tick, written as an ordered list of stages.
//! Characters are evaluated in parallel (rayon); the output is the same whatever the thread
//! count, because each character's work depends only on its own state and results are merged
//! in character order.

use std::collections::BTreeMap;
use std::sync::Arc;

use rayon::prelude::*;
use rigstream_anim::Transform;
use rigstream_anim::glam::Vec3;

use crate::SimError;
use crate::batch_evaluate::BatchEvaluate;
use crate::character_asset::CharacterAsset;
use crate::controller::{Controller, LayerOp};
use crate::easing::Easing;
use crate::error::finite;
use crate::event::Event;
use crate::ik::{IkChain, IkGoal, IkScratch};
use crate::ramp::Ramp;

/// What drives a character's pose.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub enum PhysicsMode {
    /// Animation only (a ragdoll, if attached, follows it kinematically).
    #[default]
    Animated,
    /// Full ragdoll: every body simulated.
    Ragdoll,
    /// The subtree of the body carrying `joint` is simulated, the rest animated.
    Partial {
        /// A joint of the limp subtree's root body.
        joint: u16,
    },
    /// Every body simulated, joint motors pulling toward the animation.
    Powered {
        /// Motor stiffness (acceleration-based, 1/s² per radian).
        stiffness: f32,
        /// Motor damping (1/s).
        damping: f32,
    },
    /// Blending from the physical pose into the animation.
    BlendBack {
        /// Seconds since the blend started.
        elapsed: f32,
        /// Blend length in seconds.
        duration: f32,
    },
}

impl PhysicsMode {
    /// Whether root motion is held (the body lies where it fell).
    pub fn holds_root(self) -> bool {
        matches!(self, PhysicsMode::Ragdoll | PhysicsMode::BlendBack { .. })
    }
}

/// One character's live state.
#[derive(Debug, Clone)]
pub struct Character {
    /// Stable id within the world.
    pub id: u32,
    /// Shared asset data.
    pub asset: Arc<CharacterAsset>,
    /// World transform (moved by root motion).
    pub world: Transform,
    /// The controller.
    pub controller: Controller,
    /// The last evaluated local pose.
    pub pose: Vec<Transform>,
    /// The last evaluated morph weights.
    pub morph: Vec<f32>,
    /// Physics mode slot.
    pub physics: PhysicsMode,
    /// Ragdoll/physics blend weight (0 = animated).
    pub physics_weight: f32,
    /// IK goals, one per chain of the asset, with weight ramps.
    pub ik: Vec<(IkGoal, Ramp)>,
    /// The character's ragdoll in the world's physics, once it has one.
    pub ragdoll: Option<rigstream_physics::Ragdoll>,
    /// The physical pose a blend back starts from.
    pub blend_from: Vec<Transform>,
    /// The tick whose pose `pose` and `morph` hold (a character the Evaluate stage skipped
    /// keeps an older one: `crate::demand`).
    pub pose_tick: u64,
    /// The live take driving the pose instead of the controller, if any (`crate::live`).
    pub live: Option<Box<crate::live::LiveSource>>,
}

impl Character {
    /// Bytes of live state beyond the shared asset (pose, morphs, controller, goals).
    pub fn live_bytes(&self) -> usize {
        use std::mem::size_of;
        size_of::<Self>()
            + self.pose.capacity() * size_of::<Transform>()
            + self.morph.capacity() * 4
            + self.controller.layers.capacity() * size_of::<crate::controller::Layer>()
            + self.controller.live_bytes()
            + self.controller.morph_override.capacity() * size_of::<Option<Ramp>>()
            + self.ik.capacity() * size_of::<(IkGoal, Ramp)>()
            + self.live.as_ref().map_or(0, |l| {
                size_of::<crate::live::LiveSource>() + l.pose.len() * 40
            })
    }
}

/// A command for one character.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Command {
    /// A controller layer operation.
    Layer {
        /// Layer index.
        layer: u8,
        /// The operation.
        op: LayerOp,
    },
    /// Set (ramp) a morph weight; `None` releases it back to the clips.
    Morph {
        /// Morph weight index.
        index: u16,
        /// (weight, ramp seconds, curve).
        target: Option<(f32, f32, Easing)>,
    },
    /// Set an IK chain's target and ramp its weight.
    Ik {
        /// Chain index.
        chain: u16,
        /// World-space target.
        target: Vec3,
        /// World-space pole, if any.
        pole: Option<Vec3>,
        /// Target weight.
        weight: f32,
        /// Ramp seconds.
        duration: f32,
    },
    /// Place the character.
    Place(Transform),
    /// A ragdoll command.
    Ragdoll(crate::ragdoll::RagdollCommand),
}

impl Command {
    /// Start `clip` looping on the base layer, without a fade (how scenarios and crowds start
    /// a character).
    pub fn play_looping(clip: u16) -> Self {
        Command::Layer {
            layer: 0,
            op: LayerOp::Play {
                clip,
                fade: 0.0,
                easing: Easing::Linear,
                mode: rigstream_anim::LoopMode::Loop,
            },
        }
    }
}

/// A character's saved state (without its shared asset, named by `asset`).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct CharacterState {
    /// Id.
    pub id: u32,
    /// The asset's key (what `save_state`'s caller named it).
    pub asset: String,
    /// World transform.
    pub world: Transform,
    /// Controller.
    pub controller: Controller,
    /// Physics mode.
    pub physics: PhysicsMode,
    /// Physics weight.
    pub physics_weight: f32,
    /// IK goals and their weight ramps.
    pub ik: Vec<(IkGoal, Ramp)>,
    /// Ragdoll handles, when the character has a ragdoll.
    #[serde(default)]
    pub ragdoll: Option<rigstream_physics::Ragdoll>,
    /// The pose a blend back starts from.
    #[serde(default)]
    pub blend_from: Vec<Transform>,
    /// The live take, filter state included.
    #[serde(default)]
    pub live: Option<Box<crate::live::LiveSource>>,
}

/// A world's saved state: what later ticks depend on ([`World::save_state`]).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct WorldState {
    /// The last computed tick.
    pub tick: u64,
    /// Tick rate.
    pub tick_hz: u32,
    /// The next character id.
    pub next_id: u32,
    /// Characters, in id order.
    pub characters: Vec<CharacterState>,
    /// Scheduled commands by tick.
    pub scheduled: Vec<(u64, Vec<(u32, Command)>)>,
    /// The physics world (rapier's whole state, JSON), when the world has one.
    #[serde(default)]
    pub physics: Option<String>,
    /// Scheduled live-take commands by tick.
    #[serde(default)]
    pub live_scheduled: Vec<(u64, Vec<(u32, crate::live::LiveCommand)>)>,
}

/// The stages of a tick, in order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// Apply the commands scheduled for this tick (serial, in scheduling order).
    ApplyCommands,
    /// Advance controllers: playheads, fades, ramps, queues, events, root motion (parallel).
    Advance,
    /// Evaluate poses: sample, blend, layer, morph (parallel).
    Evaluate,
    /// IK post-process (parallel).
    Ik,
    /// Ragdolls: drive bodies from the pose, step the physics, write simulated bodies back
    /// (serial, deterministic; nothing happens in a world without ragdolls).
    Physics,
}

/// The default stage list.
pub const STAGES: [Stage; 5] = [
    Stage::ApplyCommands,
    Stage::Advance,
    Stage::Evaluate,
    Stage::Ik,
    Stage::Physics,
];

/// A fixed-timestep world.
pub struct World {
    tick_hz: u32,
    pub(crate) tick: u64,
    pub(crate) characters: Vec<Character>,
    next_id: u32,
    scheduled: BTreeMap<u64, Vec<(u32, Command)>>,
    /// Live-take commands by tick (`crate::live`), applied after the tick's commands.
    pub(crate) live_scheduled: BTreeMap<u64, Vec<(u32, crate::live::LiveCommand)>>,
    stages: Vec<Stage>,
    pub(crate) pool: rayon::ThreadPool,
    /// Events of the last tick, in character order.
    pub(crate) events: Vec<Event>,
    /// Commands refused at the last tick (a scheduled command can turn invalid, e.g. its
    /// character despawned): (character, error).
    pub(crate) rejected: Vec<(u32, SimError)>,
    /// The ragdoll physics, created with the first collider or ragdoll.
    pub(crate) physics: Option<rigstream_physics::RagdollWorld>,
    /// Settings the physics world is created with.
    pub(crate) physics_config: rigstream_physics::PhysicsConfig,
    /// The batched Evaluate stage's groups and buffers.
    pub(crate) batch: BatchEvaluate,
    /// Which characters the Evaluate stage computes (`crate::demand`).
    pub(crate) demand: crate::demand::PoseDemand,
    /// Characters whose pose was computed at the last tick.
    pub(crate) evaluated: usize,
}

impl std::fmt::Debug for World {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("World")
            .field("tick_hz", &self.tick_hz)
            .field("tick", &self.tick)
            .field("characters", &self.characters.len())
            .finish()
    }
}

impl World {
    /// An empty world ticking at `tick_hz` with `threads` worker threads (0: one per core).
    ///
    /// # Errors
    /// [`SimError::Definition`] for a rate of 0 or over 1000 Hz, or when the thread pool
    /// cannot start.
    pub fn new(tick_hz: u32, threads: usize) -> Result<Self, SimError> {
        if tick_hz == 0 || tick_hz > 1000 {
            return Err(SimError::Definition(format!(
                "tick rate {tick_hz} Hz must be 1..=1000"
            )));
        }
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| SimError::Definition(format!("thread pool: {e}")))?;
        Ok(Self {
            tick_hz,
            tick: 0,
            characters: Vec::new(),
            next_id: 0,
            scheduled: BTreeMap::new(),
            live_scheduled: BTreeMap::new(),
            stages: STAGES.to_vec(),
            pool,
            events: Vec::new(),
            rejected: Vec::new(),
            physics: None,
            physics_config: Default::default(),
            batch: BatchEvaluate::default(),
            demand: crate::demand::PoseDemand::All,
            evaluated: 0,
        })
    }

    /// Changes the tick rate from the next tick on.
    ///
    /// # Errors
    /// [`SimError::Definition`] outside 1..=1000 Hz.
    pub fn set_tick_hz(&mut self, tick_hz: u32) -> Result<(), SimError> {
        if tick_hz == 0 || tick_hz > 1000 {
            return Err(SimError::Definition(format!(
                "tick rate {tick_hz} Hz must be 1..=1000"
            )));
        }
        self.tick_hz = tick_hz;
        if let Some(p) = &mut self.physics {
            p.set_tick_hz(tick_hz);
        }
        Ok(())
    }

    /// Ticks per second.
    pub fn tick_hz(&self) -> u32 {
        self.tick_hz
    }

    /// Seconds per tick.
    pub fn dt(&self) -> f32 {
        1.0 / self.tick_hz as f32
    }

    /// Ticks completed.
    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// The characters, in id order.
    pub fn characters(&self) -> &[Character] {
        &self.characters
    }

    /// Events of the last tick.
    pub fn events(&self) -> &[Event] {
        &self.events
    }

    /// Commands refused during the last tick.
    pub fn rejected(&self) -> &[(u32, SimError)] {
        &self.rejected
    }

    /// Adds a character; returns its id.
    pub fn spawn(&mut self, asset: Arc<CharacterAsset>, world: Transform) -> u32 {
        let id = self.next_id;
        self.next_id += 1;
        let n = asset.skeleton.joint_count();
        let goals = asset
            .ik
            .iter()
            .map(|_| {
                (
                    IkGoal {
                        target: Vec3::ZERO,
                        pole: None,
                        weight: 0.0,
                    },
                    Ramp::constant(0.0),
                )
            })
            .collect();
        self.characters.push(Character {
            id,
            controller: Controller::new(&asset),
            pose: asset.skeleton.rest_pose().to_vec(),
            morph: asset.skeleton.default_morph_weights(),
            physics: PhysicsMode::Animated,
            physics_weight: 0.0,
            ik: goals,
            ragdoll: None,
            blend_from: Vec::new(),
            // Its rest pose is what the tick so far holds for it.
            pose_tick: self.tick,
            live: None,
            world,
            asset,
        });
        debug_assert!(n > 0);
        id
    }

    /// The character with id `id`, if it exists.
    pub fn character(&self, id: u32) -> Option<&Character> {
        self.index(id).ok().map(|i| &self.characters[i])
    }

    /// Removes a character.
    ///
    /// # Errors
    /// [`SimError::UnknownCharacter`].
    pub fn despawn(&mut self, id: u32) -> Result<(), SimError> {
        let i = self.index(id)?;
        let c = self.characters.remove(i);
        if let (Some(r), Some(p)) = (&c.ragdoll, &mut self.physics) {
            p.remove_ragdoll(r);
        }
        Ok(())
    }

    pub(crate) fn index(&self, id: u32) -> Result<usize, SimError> {
        self.characters
            .binary_search_by_key(&id, |c| c.id)
            .map_err(|_| SimError::UnknownCharacter(id))
    }

    /// Schedules `command` for `character` at the start of tick `at` (the tick the world
    /// will compute next is `tick() + 1`).
    ///
    /// # Errors
    /// [`SimError::InThePast`] for a tick already computed, [`SimError::UnknownCharacter`].
    pub fn schedule(&mut self, at: u64, character: u32, command: Command) -> Result<(), SimError> {
        if at <= self.tick {
            return Err(SimError::InThePast { at, now: self.tick });
        }
        self.index(character)?;
        self.scheduled
            .entry(at)
            .or_default()
            .push((character, command));
        Ok(())
    }

    /// Applies a command now (before the next tick).
    ///
    /// # Errors
    /// Whatever the controller refuses.
    pub fn apply(&mut self, character: u32, command: Command) -> Result<(), SimError> {
        let i = self.index(character)?;
        // A command may read the pose (a morph ramp starts from the current weight).
        self.ensure_poses(&[character]);
        let tick = self.tick + 1;
        let mut events = Vec::new();
        if let Command::Ragdoll(rc) = command {
            self.apply_ragdoll(i, rc, tick, &mut events)?;
        } else {
            apply_command(&mut self.characters[i], command, tick, &mut events)?;
        }
        self.events.extend(events);
        Ok(())
    }

    /// Computes the next tick: runs every stage in order.
    pub fn step(&mut self) {
        self.tick += 1;
        let tick = self.tick;
        let dt = self.dt();
        self.events.clear();
        self.rejected.clear();
        for i in 0..self.stages.len() {
            match self.stages[i] {
                Stage::ApplyCommands => {
                    let due = self.scheduled.remove(&tick).unwrap_or_default();
                    let ids: Vec<u32> = due.iter().map(|(id, _)| *id).collect();
                    self.ensure_poses_before_commands(&ids);
                    for (id, cmd) in due {
                        let r = self.index(id).and_then(|i| match cmd {
                            Command::Ragdoll(rc) => {
                                let mut ev = Vec::new();
                                let r = self.apply_ragdoll(i, rc, tick, &mut ev);
                                self.events.extend(ev);
                                r
                            }
                            _ => {
                                apply_command(&mut self.characters[i], cmd, tick, &mut self.events)
                            }
                        });
                        if let Err(e) = r {
                            self.rejected.push((id, e));
                        }
                    }
                    self.apply_live(tick);
                }
                Stage::Advance => {
                    let per: Vec<Vec<Event>> = self.pool.install(|| {
                        self.characters
                            .par_iter_mut()
                            .map(|c| {
                                let mut ev = Vec::new();
                                let root = c.controller.advance(&c.asset, dt, tick, c.id, &mut ev);
                                c.controller.advance_morphs(dt, tick, c.id, &mut ev);
                                for (_, r) in &mut c.ik {
                                    r.advance(dt);
                                }
                                if c.asset.root_joint.is_some() && !c.physics.holds_root() {
                                    // Conjugate by the clip start root so the held root lands
                                    // where the clip would have put it.
                                    let start = c
                                        .controller
                                        .current_clip(&c.asset, 0)
                                        .map_or(Default::default(), |(clip, _)| {
                                            c.asset.root_tracks[clip as usize].start()
                                        });
                                    let start = crate::root_motion::Planar {
                                        yaw: start.yaw,
                                        ..start
                                    };
                                    start
                                        .then(root)
                                        .then(start.inverse())
                                        .apply_to(&mut c.world);
                                }
                                ev
                            })
                            .collect()
                    });
                    for ev in per {
                        self.events.extend(ev);
                    }
                }
                Stage::Evaluate => self.stage_evaluate(),
                Stage::Ik => self.stage_ik(),
                Stage::Physics => self.stage_physics(),
            }
        }
    }

    /// The Evaluate stage: every character's pose and morph weights from its controller,
    /// characters of one asset playing one clip in batches (`batch_evaluate.rs`), the rest
    /// one at a time.
    fn stage_evaluate(&mut self) {
        let skipped = self.skipped_by_demand();
        self.batch.skip.clone_from(&skipped);
        let (pool, characters, batch) = (&self.pool, &mut self.characters, &mut self.batch);
        pool.install(|| batch.evaluate(characters));
        self.stamp_evaluated(&skipped);
    }

    /// The IK stage: post-process poses toward their goals (characters the Evaluate stage
    /// skipped have no goal with weight: `crate::demand`).
    fn stage_ik(&mut self) {
        let tick = self.tick;
        self.pool.install(|| {
            self.characters
                .par_iter_mut()
                .filter(|c| c.pose_tick == tick)
                .for_each_init(IkScratch::default, |s, c| crate::demand::solve_ik(c, s));
        });
    }

    /// Everything later ticks depend on (poses are derived: [`World::restore_state`]
    /// re-evaluates them). `asset_key` names each character's asset for the restore.
    pub fn save_state(&self, asset_key: impl Fn(&Arc<CharacterAsset>) -> String) -> WorldState {
        WorldState {
            tick: self.tick,
            tick_hz: self.tick_hz,
            next_id: self.next_id,
            characters: self
                .characters
                .iter()
                .map(|c| CharacterState {
                    id: c.id,
                    asset: asset_key(&c.asset),
                    world: c.world,
                    controller: c.controller.clone(),
                    physics: c.physics,
                    physics_weight: c.physics_weight,
                    ik: c.ik.clone(),
                    ragdoll: c.ragdoll.clone(),
                    blend_from: c.blend_from.clone(),
                    live: c.live.clone(),
                })
                .collect(),
            scheduled: self
                .scheduled
                .iter()
                .map(|(t, v)| (*t, v.clone()))
                .collect(),
            physics: self
                .physics
                .as_ref()
                .and_then(|p| serde_json::to_string(p).ok()),
            live_scheduled: self
                .live_scheduled
                .iter()
                .map(|(t, v)| (*t, v.clone()))
                .collect(),
        }
    }

    /// Replaces the world's state with a saved one (assets found by `asset_of`), then
    /// re-derives every pose as the saved tick computed it (Evaluate and IK, no advance).
    ///
    /// # Errors
    /// [`SimError::Definition`] for an asset `asset_of` does not know or a state that does
    /// not fit its asset.
    pub fn restore_state(
        &mut self,
        state: WorldState,
        asset_of: impl Fn(&str) -> Option<Arc<CharacterAsset>>,
    ) -> Result<(), SimError> {
        let mut characters = Vec::with_capacity(state.characters.len());
        for c in state.characters {
            let asset = asset_of(&c.asset).ok_or_else(|| {
                SimError::Definition(format!(
                    "saved character {}: unknown asset `{}`",
                    c.id, c.asset
                ))
            })?;
            let live_fits = c
                .live
                .as_ref()
                .is_none_or(|l| l.pose.len() == asset.skeleton.joint_count());
            if c.controller.layers.len() != asset.layers.len()
                || c.ik.len() != asset.ik.len()
                || !live_fits
            {
                return Err(SimError::Definition(format!(
                    "saved character {} does not fit asset `{}`",
                    c.id, c.asset
                )));
            }
            characters.push(Character {
                id: c.id,
                pose: asset.skeleton.rest_pose().to_vec(),
                morph: asset.skeleton.default_morph_weights(),
                world: c.world,
                controller: c.controller,
                physics: c.physics,
                physics_weight: c.physics_weight,
                ik: c.ik,
                ragdoll: c.ragdoll,
                blend_from: c.blend_from,
                live: c.live,
                // Re-derived below, with the restored tick.
                pose_tick: u64::MAX,
                asset,
            });
        }
        let physics = match state.physics {
            None => None,
            Some(text) => Some(serde_json::from_str(&text).map_err(|e| {
                SimError::Definition(format!("saved physics state does not load: {e}"))
            })?),
        };
        characters.sort_by_key(|c| c.id);
        self.set_tick_hz(state.tick_hz)?;
        self.tick = state.tick;
        self.next_id = state.next_id;
        self.characters = characters;
        self.scheduled = state.scheduled.into_iter().collect();
        self.live_scheduled = state.live_scheduled.into_iter().collect();
        self.physics = physics;
        self.events.clear();
        self.rejected.clear();
        self.stage_evaluate();
        self.stage_ik();
        self.rederive_physics_poses();
        Ok(())
    }
}

fn apply_command(
    c: &mut Character,
    cmd: Command,
    tick: u64,
    events: &mut Vec<Event>,
) -> Result<(), SimError> {
    match cmd {
        Command::Layer { layer, op } => {
            c.controller
                .apply(&c.asset, layer as usize, op, tick, c.id, events)
        }
        Command::Morph { index, target } => {
            let current = c.morph.get(index as usize).copied().unwrap_or(0.0);
            c.controller.set_morph(index as usize, target, current)
        }
        Command::Ik {
            chain,
            target,
            pole,
            weight,
            duration,
        } => {
            let count = c.ik.len();
            let slot = c.ik.get_mut(chain as usize).ok_or_else(|| {
                SimError::Definition(format!("IK chain {chain} does not exist ({count} chains)"))
            })?;
            for v in target
                .to_array()
                .into_iter()
                .chain(pole.map_or([0.0; 3], |p| p.to_array()))
            {
                finite("IK target", v)?;
            }
            let weight = finite("IK weight", weight)?.clamp(0.0, 1.0);
            let duration = crate::error::non_negative("duration", duration)?;
            slot.0 = IkGoal {
                target,
                pole,
                weight: 1.0,
            };
            slot.1 = slot.1.retarget(weight, duration, Easing::Smoothstep);
            Ok(())
        }
        Command::Ragdoll(_) => Err(SimError::Definition(
            "ragdoll commands go through World::apply or World::schedule".into(),
        )),
        Command::Place(t) => {
            if !t.is_finite() {
                return Err(SimError::BadValue {
                    what: "world transform",
                    value: f32::NAN,
                    non_negative: false,
                });
            }
            c.world = t;
            Ok(())
        }
    }
}

/// Finds an IK chain by name.
pub fn find_chain(asset: &CharacterAsset, name: &str) -> Option<usize> {
    asset.ik.iter().position(|c: &IkChain| c.name() == name)
}
