//! The simulation's one error type.

use thiserror::Error;

/// What a world or controller refuses.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum SimError {
    /// A character id that is not in the world.
    #[error("no character {0}; list the world's characters for valid ids")]
    UnknownCharacter(u32),
    /// A clip index past the asset's clips.
    #[error("clip {clip} does not exist: the asset has {count} clips")]
    UnknownClip {
        /// The index asked for.
        clip: usize,
        /// The asset's clip count.
        count: usize,
    },
    /// A layer index past the controller's layers.
    #[error("layer {layer} does not exist: the controller has {count} layers")]
    UnknownLayer {
        /// The index asked for.
        layer: usize,
        /// The layer count.
        count: usize,
    },
    /// A morph weight index past the skeleton's weights.
    #[error("morph weight {index} does not exist: the asset has {count}")]
    UnknownMorph {
        /// The index asked for.
        index: usize,
        /// The asset's morph weight count.
        count: usize,
    },
    /// A value that must be finite (and maybe non-negative) was not.
    #[error("{what} must be a finite number{}, got {value}", if *.non_negative { " ≥ 0" } else { "" })]
    BadValue {
        /// Which parameter.
        what: &'static str,
        /// The value given.
        value: f32,
        /// Whether it must also be ≥ 0.
        non_negative: bool,
    },
    /// A command scheduled before the world's current tick.
    #[error("command for tick {at} is in the past: the world is at tick {now}")]
    InThePast {
        /// The tick asked for.
        at: u64,
        /// The world's tick.
        now: u64,
    },
    /// The animation core refused something (a programming error in the caller's data).
    #[error("animation core: {0}")]
    Anim(#[from] rigstream_anim::AnimError),
    /// The ragdoll refused something (no ragdoll on the asset, an animated bone pushed…).
    #[error("{0}")]
    Physics(#[from] rigstream_physics::PhysicsError),
    /// A ragdoll command for an asset without a ragdoll.
    #[error(
        "asset `{0}` has no ragdoll; give the asset a `ragdoll` table (or build one with RagdollDef::build)"
    )]
    NoRagdoll(String),
    /// An IK or blend-space definition that does not fit the skeleton.
    #[error("{0}")]
    Definition(String),
}

pub(crate) fn finite(what: &'static str, value: f32) -> Result<f32, SimError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(SimError::BadValue {
            what,
            value,
            non_negative: false,
        })
    }
}

pub(crate) fn non_negative(what: &'static str, value: f32) -> Result<f32, SimError> {
    if value.is_finite() && value >= 0.0 {
        Ok(value)
    } else {
        Err(SimError::BadValue {
            what,
            value,
            non_negative: true,
        })
    }
}
