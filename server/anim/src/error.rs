//! The one error type of the animation core.

/// Everything that can go wrong when building animation data or running a pose job.
///
/// Each variant names the input that was wrong; none of them is ever a panic.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AnimError {
    /// A skeleton has more joints than the core supports.
    ///
    /// To fix: split the rig or merge helper joints; the limit is [`crate::MAX_JOINTS`].
    #[error("skeleton has {count} joints, more than the limit of {max}")]
    TooManyJoints {
        /// Joints in the input.
        count: usize,
        /// The limit.
        max: usize,
    },
    /// A joint's parent does not come before it, so one forward pass cannot compute model space.
    ///
    /// To fix: order joints parents-first (a depth-first walk of the hierarchy does).
    #[error("joint {joint} has parent {parent}, which does not come before it")]
    ParentOrder {
        /// Index of the offending joint.
        joint: usize,
        /// Its parent index.
        parent: usize,
    },
    /// Two per-joint arrays that must have the same length do not.
    ///
    /// To fix: size the buffer from the skeleton (`Skeleton::joint_count`) or the skin.
    #[error("{what}: expected {expected} entries, got {got}")]
    LengthMismatch {
        /// Which buffer was wrong.
        what: &'static str,
        /// The length it needed.
        expected: usize,
        /// The length it had.
        got: usize,
    },
    /// An index points past the end of what it indexes.
    ///
    /// To fix: check the joint, skin or morph-slot numbering of the source data.
    #[error("{what} index {index} out of range (len {len})")]
    IndexOutOfRange {
        /// What was being indexed.
        what: &'static str,
        /// The bad index.
        index: usize,
        /// The length of the indexed array.
        len: usize,
    },
    /// A track's key times are not finite or not strictly increasing.
    ///
    /// To fix: re-export the clip; key times must be finite and strictly increasing.
    #[error(
        "track for {target} has key times that are not finite and strictly increasing (key {key})"
    )]
    BadKeyTimes {
        /// Which track (e.g. "rotation of joint 3").
        target: String,
        /// The first bad key.
        key: usize,
    },
    /// A value read from the source is NaN or infinite.
    ///
    /// To fix: re-export the asset; every key value, rest transform and matrix must be finite.
    #[error("{what} contains a non-finite value")]
    NonFinite {
        /// Where the value was found.
        what: String,
    },
    /// A track has no keys, or a value count that does not match its key count.
    ///
    /// To fix: re-export the clip; a track needs at least one key and one value per key
    /// (three per key for cubic splines).
    #[error("track for {target} has {values} values for {keys} keys")]
    BadTrackShape {
        /// Which track.
        target: String,
        /// Number of keys.
        keys: usize,
        /// Number of values.
        values: usize,
    },
    /// A batched job got more layers than it takes.
    ///
    /// To fix: blend at most `max` clips per batch, or sample the characters one at a time
    /// with `sample_blend_soa` (no limit).
    #[error("{count} layers, more than the batched sampler's limit of {max}")]
    TooManyLayers {
        /// Layers given.
        count: usize,
        /// The limit.
        max: usize,
    },
}

/// [`AnimError::LengthMismatch`] unless `got == expected`.
pub(crate) fn check(what: &'static str, expected: usize, got: usize) -> Result<(), AnimError> {
    if expected == got {
        Ok(())
    } else {
        Err(AnimError::LengthMismatch {
            what,
            expected,
            got,
        })
    }
}
