//! rigstream's simulation: a fixed-tick [`World`] of characters, each driven by a layered
//! [`Controller`] (clips and blend spaces with fades, queues, markers, easing), with morph
//! weights, IK post-processing ([`ik`]), root motion ([`root_motion`]) and ragdolls
//! ([`ragdoll`], on `rigstream-physics`). Events carry the
//! exact tick and sub-tick time. No I/O and no networking: scenario files load in
//! `rigstream-scenario`, the service puts the world behind gRPC/WebSocket.
//!
//! # Layout
//! - `world.rs`: the [`World`]: a fixed tick as an ordered list of stages, rayon-parallel
//!   with output independent of the thread count, `save_state` / `restore_state`.
//! - `digest.rs`: the tick digest (each character's state words, XXH3-64, chained through
//!   SHA-256) and the checkpoint pose digest: what each covers.
//! - `demand.rs`: only what someone needs is evaluated ([`PoseDemand`]; poses of skipped
//!   characters evaluated on demand).
//! - `controller.rs`: the layered [`Controller`]: its state and the layer operations
//!   (play, crossfade, queue, stop, speed, seek, weight and morph ramps).
//! - `controller/advance.rs`: [`Controller::advance`], one step of playheads, blend-space
//!   phases and ramps with the events they cross and the base layer's root motion.
//! - `controller/evaluate.rs`: [`Controller::evaluate`], the pose: entries sampled, blended
//!   by their fades, layers combined by weight and mask or added.
//! - `controller/shape.rs`: [`Controller::single_clip`], the shape of pose the Evaluate stage
//!   batches.
//! - `controller/state_words.rs`: the controller's state as the words of the tick digest.
//! - `batch_evaluate.rs`: the Evaluate stage: characters of one asset playing one clip
//!   sampled 16 to a batch (`rigstream_anim::sample_clip_batch`), the rest one at a time,
//!   regrouped every tick; [`World::batched_lanes`] counts the lanes.
//! - `character_asset.rs`: what characters of one kind share ([`CharacterAsset`]).
//! - `blend_space.rs`: 1D and 2D blend spaces with synchronised phase.
//! - `easing.rs`: Penner's easing equations, linear and smoothstep ([`Easing`]).
//! - `ramp.rs`: a value moving along an easing curve over a duration ([`Ramp`]).
//! - `event.rs`: controller events with their tick and sub-tick time ([`Event`]).
//! - `ik.rs`: two-bone IK by the law of cosines with a pole and bend limits, and look-at
//!   with a largest angle.
//! - `root_motion.rs`: a clip's root trajectory on the ground plane, extracted once.
//! - `live.rs`: live takes: pushed poses through a causal filter instead of the controller
//!   ([`World::schedule_live`], [`live::LiveSource`]).
//! - `ragdoll.rs`: ragdoll commands and the Physics stage on `rigstream-physics`.
//! - `crowd.rs`: the benchmark crowd of `rigstream bench crowd` and the criterion bench.
//! - `error.rs`: [`SimError`], the crate's one error type.

mod batch_evaluate;
pub mod blend_space;
pub mod character_asset;
pub mod controller;
pub mod crowd;
pub mod demand;
pub mod digest;
pub mod easing;
mod error;
pub mod event;
pub mod ik;
pub mod live;
pub mod ragdoll;
pub mod ramp;
pub mod root_motion;
pub mod world;

pub use blend_space::BlendSpace;
pub use character_asset::{CharacterAsset, LayerDef, LayerKind};
pub use controller::{Controller, EvalScratch, LayerOp, Queued};
pub use demand::PoseDemand;
pub use easing::Easing;
pub use error::SimError;
pub use event::{Event, EventKind, NO_CLIP};
pub use ik::{IkChain, IkGoal};
pub use ragdoll::RagdollCommand;
pub use ramp::Ramp;
pub use rigstream_physics;
pub use world::{
    Character, CharacterState, Command, PhysicsMode, STAGES, Stage, World, WorldState,
};
