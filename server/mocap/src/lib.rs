//! Mocap cleanup for rigstream: a take (a clip sampled at a fixed rate) and a
//! non-destructive stack of filters over it, offline (zero-phase) or live (causal), each
//! reporting before/after figures. No I/O: takes come from and go back to the animation
//! core's clips.
//!
//! # Layout
//! - `take.rs`: [`Take`], a clip as one local pose per frame, and back.
//! - `stack.rs`: [`FilterStack`] and [`FilterSpec`], the filters as data, checked against
//!   the take and applied in order ([`Mode`]), with a [`FilterReport`] each.
//! - `apply.rs`: each filter applied: the joints it selects through it, and its figures.
//! - `bone_map.rs`: [`BoneMap`], the joints playing each humanoid bone, from names,
//!   structure and an override map.
//! - `retarget.rs`: [`retarget`], a take onto another humanoid skeleton (rest alignment,
//!   the hips' path scaled by leg length), with its direction error.
//! - `rotation_space.rs`: rotations as unwrapped rotation vectors about each joint's mean,
//!   where filters may treat them as vectors.
//! - `butterworth.rs`: causal and zero-phase Butterworth low-passes.
//! - `one_euro.rs`: the one-euro filter (causal, speed-adaptive).
//! - `spikes.rs`: spike and pop removal (a Hampel test, offline centred or live causal).
//! - `live.rs`: [`LiveFilter`], a live take's causal filter sample by sample, with its
//!   state.
//! - `foot_lock.rs`: foot contacts (slow and low ankles) and the lock that holds them
//!   with two-bone IK, blended in and out.
//! - `figures.rs`: the before/after figures ([`Figure`]).
//! - `error.rs`: [`MocapError`], the crate's one error type.

mod apply;
pub mod bone_map;
pub mod butterworth;
mod error;
pub mod figures;
pub mod foot_lock;
pub mod live;
pub mod one_euro;
pub mod retarget;
pub mod rotation_space;
pub mod spikes;
pub mod stack;
pub mod take;

pub use bone_map::BoneMap;
pub use error::MocapError;
pub use figures::Figure;
pub use live::{LiveFilter, LiveFilterSpec};
pub use retarget::{RetargetFigures, retarget};
pub use stack::{FilterReport, FilterSpec, FilterStack, Mode};
pub use take::Take;
