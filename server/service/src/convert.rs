//! Between the wire types (`rigstream_proto::v1`) and the simulation's, as `rigstream-api`
//! does them, with its refusals as [`ServiceError::InvalidArgument`] (the message text
//! unchanged).

use rigstream_anim::{LoopMode, Transform};
use rigstream_proto::v1 as pb;
use rigstream_sim::{CharacterAsset, Command, Easing};

pub use rigstream_api::{
    MAX_MORPH_WEIGHT, MAX_POSITION_M, SCALE_RANGE, event_kind, skeleton_description, transform,
    vec3,
};

use crate::error::Result;
#[cfg(doc)]
use crate::error::ServiceError;

/// A transform from the wire: unset parts are identity, the rotation is normalised.
///
/// # Errors
/// [`ServiceError::InvalidArgument`] for non-finite values or a zero rotation.
pub fn from_transform(t: &pb::Transform) -> Result<Transform> {
    Ok(rigstream_api::from_transform(t)?)
}

/// The ranges a new transform must keep (checked when a call is accepted, not when the
/// journal replays).
///
/// # Errors
/// [`ServiceError::InvalidArgument`] naming the field.
pub fn check_transform_ranges(t: &pb::Transform) -> Result<()> {
    Ok(rigstream_api::check_transform_ranges(t)?)
}

/// The ranges a new command's values must keep (see [`check_transform_ranges`]).
///
/// # Errors
/// [`ServiceError::InvalidArgument`] naming the field.
pub fn check_command_ranges(c: &pb::Command) -> Result<()> {
    Ok(rigstream_api::check_command_ranges(c)?)
}

/// The easing curve of a wire enum value (unset: linear).
///
/// # Errors
/// [`ServiceError::InvalidArgument`] for an unknown value.
pub fn easing(v: i32) -> Result<Easing> {
    Ok(rigstream_api::easing(v)?)
}

/// The loop mode of a wire enum value (unset: loop; clamp holds the end like once).
///
/// # Errors
/// [`ServiceError::InvalidArgument`] for an unknown value.
pub fn loop_mode(v: i32) -> Result<LoopMode> {
    Ok(rigstream_api::loop_mode(v)?)
}

/// A clip by name or index.
///
/// # Errors
/// [`ServiceError::InvalidArgument`] listing the clips.
pub fn clip(asset: &CharacterAsset, key: &str) -> Result<u16> {
    Ok(rigstream_api::clip(asset, key)?)
}

/// Resolves one wire command against the character's asset.
///
/// # Errors
/// [`ServiceError::InvalidArgument`] naming the field.
pub fn command(asset: &CharacterAsset, c: &pb::Command) -> Result<Command> {
    Ok(rigstream_api::command(asset, c)?)
}
