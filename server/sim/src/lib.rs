//! rigstream's simulation: a fixed-tick [`World`] of characters, each driven by a layered
//! [`Controller`] (clips and blend spaces with fades, queues, markers, easing), with morph
//! weights, IK post-processing ([`ik`]), root motion ([`root_motion`]) and ragdolls
//! ([`ragdoll`], on `rigstream-physics`). Events carry the
//! exact tick and sub-tick time. No I/O and no networking: scenario files load in
//! `rigstream-scenario`, the service puts the world behind gRPC/WebSocket.

pub mod blend_space;
pub mod character_asset;
pub mod controller;
pub mod crowd;
pub mod easing;
mod error;
pub mod event;
pub mod ik;
pub mod ragdoll;
pub mod ramp;
pub mod root_motion;
pub mod world;

pub use blend_space::BlendSpace;
pub use character_asset::{CharacterAsset, LayerDef, LayerKind};
pub use controller::{Controller, EvalScratch, LayerOp, Queued};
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
