//! rigstream scenario files: a documented TOML format (`docs/scenarios.md`) with assets,
//! characters, seeded crowds, a timeline of commands, `on` handlers for events, camera paths
//! and a seed. [`Scenario::load`] resolves every name (errors carry line and column) and
//! builds the world; [`Runner`] replays it deterministically and digests every tick.

mod error;
pub mod format;
pub mod rng;
pub mod runner;
pub mod scenario;

pub use error::ScenarioError;
pub use runner::{Runner, RunnerState};
pub use scenario::{DEFAULT_MOTOR_STIFFNESS, MAX_CHARACTERS, Scenario};
