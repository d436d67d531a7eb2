//! What rigstream's server checks and converts in the requests outsiders send, in a crate
//! that does not pull in the server (its transports, GPU and SQLite), so the fuzz targets
//! and other tools run the very checks the server runs: wire commands and transforms
//! resolved into the simulation's against a character's asset, live pushes, the value ranges a new call
//! must keep, subscribers' views, WebSocket client messages decoded within their size
//! limit, and proto3 JSON bodies parsed. Every refusal is an [`ApiError`] that names the field and how to fix it.
//!
//! # Layout
//! - `error.rs`: [`ApiError`], the crate's one error type.
//! - `ranges.rs`: finite numbers, durations, and the ranges a new call's positions,
//!   scales, rotations and morph weights must keep.
//! - `transform.rs`: transforms and vectors between the wire and the simulation.
//! - `command.rs`: one wire command resolved against a character's asset: layer ops,
//!   easing and loop modes, clips, markers, morph targets, IK stages, blend spaces.
//! - `ragdoll.rs`: a wire ragdoll command resolved against the asset's ragdoll.
//! - `describe.rs`: what the server tells clients about an asset and its events: the
//!   skeleton description and event kinds.
//! - `decode.rs`: WebSocket client messages and proto3 JSON bodies from bytes.
//! - `live.rs`: a live push's start (filter, rate, root joint) and samples, checked
//!   against the character's skeleton.
//! - `view.rs`: a subscriber's view (camera and byte budget) from the wire, checked, and
//!   its refusal as `ViewRejected`.

mod command;
mod decode;
mod describe;
mod error;
mod live;
mod ragdoll;
mod ranges;
mod transform;
mod view;

pub use command::{clip, command, easing, loop_mode};
pub use decode::{decode_client_message, parse_json_body};
pub use describe::{event_kind, skeleton_description};
pub use error::ApiError;
pub use live::{MAX_SAMPLES_PER_MESSAGE, live_sample, live_sample_as_sent, live_start};
pub use ranges::{
    MAX_MORPH_WEIGHT, MAX_POSITION_M, SCALE_RANGE, check_command_ranges, check_transform_ranges,
};
pub use transform::{from_transform, transform, vec3};
pub use view::{check_view, view, view_error_field, view_rejected};

/// A shorter name inside the crate.
pub type Result<T, E = ApiError> = std::result::Result<T, E>;
