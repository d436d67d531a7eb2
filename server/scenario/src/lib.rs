//! rigstream scenario files: a documented TOML format (`docs/scenarios.md`) with assets,
//! characters, seeded crowds, a timeline of commands, `on` handlers for events, camera paths
//! and a seed. [`Scenario::load`] resolves every name (errors carry line and column) and
//! builds the world; [`Runner`] replays it deterministically and digests every tick.
//!
//! # Layout
//! - `format.rs`: the TOML schema as parsed, names kept with their spans.
//! - `scenario.rs`: loading ([`Scenario`]): reading the file, then its stages in order.
//! - `resolve.rs`: the loading context (spans to line and column), clip, joint, easing and
//!   loop-mode lookups, one action resolved into a simulation command.
//! - `asset_build.rs`: an `[[asset]]` built into a character asset: clips, offsets, layers,
//!   root motion, ragdoll, markers, blend spaces, IK chains.
//! - `world_build.rs`: the world at tick 0: physics, colliders, characters, seeded crowds.
//! - `schedule.rs`: timeline entries by tick, handlers checked, camera keys in order.
//! - `runner.rs`: the [`Runner`]: the timeline, handlers, the chained tick digest, recording.
//! - `rng.rs`: SplitMix64, so a seed gives the same crowd on every platform.
//! - `error.rs`: [`ScenarioError`], the crate's one error type.

mod asset_build;
mod error;
pub mod format;
mod resolve;
pub mod rng;
pub mod runner;
pub mod scenario;
mod schedule;
mod world_build;

pub use error::ScenarioError;
pub use runner::{Runner, RunnerState};
pub use scenario::{DEFAULT_MOTOR_STIFFNESS, MAX_CHARACTERS, MAX_RAGDOLL_FILE_BYTES, Scenario};
