//! One scene: a simulated world on its own thread, advancing on a real-time fixed tick,
//! applying control operations between ticks, journaling them, and fanning encoded frames
//! out to its subscribers (encoded once per chain per tick, sent through bounded queues).
//!
//! Everything a scene does to its world goes through `Sim::execute`, both live and when a
//! restart replays the journal, so a replay computes the same ticks bit for bit.
//!
//! Data flows one way through the files: the [`SceneHandle`] (`handle.rs`) sends the actor
//! (`actor.rs`) an [`Op`] (`ops.rs`); the actor executes it on its `Sim` (`sim.rs`,
//! `execute.rs`, assets in `assets.rs`), ticks, and publishes each tick (`fan_out.rs`) to
//! its subscribers (`subscriber.rs`), whose members hold codec chains (`membership.rs`);
//! subscribers that sent a view get their members from their tiers (`viewers.rs`).
//! The state snapshot refuses non-finite floats before it is written (`finite.rs`).

mod actor;
mod assets;
mod execute;
mod fan_out;
mod finite;
mod handle;
pub mod lease;
mod live;
mod membership;
mod ops;
mod sim;
mod subscriber;
#[cfg(test)]
mod tests;
#[cfg(test)]
mod view_tests;
mod viewers;

pub use actor::{SceneSpec, start};
pub(crate) use assets::bundled_ragdoll_file;
pub(crate) use handle::unix_ms;
pub use handle::{
    Accepted, Batch, Msg, SceneHandle, SceneInfo, SubControl, Subscription, close_code,
};
pub use ops::Op;
