//! Viewer budgets: each subscriber states a camera and a byte budget, and the server spends
//! detail where that viewer can see it (`docs/viewer-budgets.md`).
//!
//! Per tick the service rebuilds one [`Grid`] of character spheres; each [`Viewer`], on its
//! own tick of the refresh period, queries the grid with its camera's [`Frustum`], turns each
//! character's size on screen into a shared [`Tier`] ([`TierTable`], with hysteresis in a
//! [`TierTracker`]) and fits those tiers into its budget ([`Allocator`], corrected by what a
//! [`ByteAccountant`] saw sent). A tier names a rate divisor and a joint set per asset
//! ([`JointLod`]) held to an error of at most one pixel, so viewers that see a character in
//! the same tier share its chain. No I/O.
//!
//! # Layout
//! - `camera.rs`: the subscriber's [`View`] (a [`Camera`] and a budget), its validation, and
//!   the view-rate limit ([`ViewRate`], [`ViewUpdates`]).
//! - `frustum.rs`: the camera [`Frustum`], sphere tests with a margin, sizes on screen
//!   ([`projected_radius_px`]) and metres per pixel.
//! - `grid.rs`: the uniform ground [`Grid`] of character spheres and its frustum query.
//! - `tier.rs`: the shared [`TierTable`], significance to [`Tier`], the refresh schedule and
//!   per-viewer hysteresis ([`TierTracker`]).
//! - `joint_lod.rs`: per asset, each subtree's rest-fill error over the clips and each tier's
//!   joint set and rate divisor ([`JointLodBuilder`], [`JointLod`]).
//! - `budget.rs`: the [`Allocator`] that fits tiers into a viewer's budget, and the per-viewer
//!   [`ByteAccountant`] of 1 s windows.
//! - `demotion.rs`: the allocator's demotion steps, their order and key levels.
//! - `viewer.rs`: one subscriber's state and the refresh that runs the stages in order
//!   ([`Viewer`]).
//! - `error.rs`: [`ViewError`], the crate's one error type.

pub mod budget;
pub mod camera;
mod demotion;
mod error;
pub mod frustum;
pub mod grid;
pub mod joint_lod;
pub mod tier;
pub mod viewer;

pub use budget::{
    Allocator, AssetCosts, ByteAccountant, MAX_DEMOTED_PX, PASS_WEIGHT, PROTECTED_NEAREST, Plan,
    Room, WINDOW_SLACK, WindowReport,
};
pub use camera::{
    Camera, DEFAULT_ASPECT, MAX_BUDGET_BYTES_PER_S, MAX_POSITION_M, MAX_VIEWPORT_PX,
    MIN_BUDGET_BYTES_PER_S, VIEW_UPDATE_BURST, VIEW_UPDATES_PER_S, View, ViewRate, ViewUpdates,
};
pub use error::ViewError;
pub use frustum::{Frustum, NEAR_M, Visibility, projected_radius_px};
pub use grid::{Body, Grid, MAX_CELLS_PER_AXIS, Seen};
pub use joint_lod::{
    FILL_SHARE, JointLod, JointLodBuilder, LodSet, VIRTUAL_VERTEX_M, vertex_error,
};
pub use tier::{RATE_DIVISORS, TIER_COUNT, Tier, TierSpec, TierTable, TierTracker, Tracked};
pub use viewer::Viewer;
