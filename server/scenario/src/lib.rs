//! rigstream scenario files: a documented TOML format (`docs/scenarios.md`) with assets,
//! characters, seeded crowds, a timeline of commands, `on` handlers for events, camera paths
//! and a seed. [`Scenario::load`] resolves every name (errors carry line and column) and
//! builds the world; [`Runner`] replays it deterministically and digests every tick.
//!
//! # Layout
//! - `format.rs`: the TOML schema as parsed, names kept with their spans.
//! - `scenario.rs`: loading ([`Scenario`]): name resolution with line and column errors,
//!   asset import, crowds, the world.
//! - `runner.rs`: the [`Runner`]: the timeline, handlers, the chained tick digest, recording.
//! - `rng.rs`: SplitMix64, so a seed gives the same crowd on every platform.
//! - `error.rs`: [`ScenarioError`], the crate's one error type.

mod error;
pub mod format;
pub mod rng;
pub mod runner;
pub mod scenario;

pub use error::ScenarioError;
pub use runner::{Runner, RunnerState};
pub use scenario::{DEFAULT_MOTOR_STIFFNESS, MAX_CHARACTERS, Scenario};
