//! The codec's one error type.

use thiserror::Error;

/// Everything that can go wrong encoding or decoding a stream. Each variant has a stable
/// [`code`](CodecError::code) shared with the Python and TypeScript decoders.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum CodecError {
    /// The input ended before the structure it announced.
    #[error("truncated input: {what} needs more bytes than are left; the stream was cut short")]
    Truncated {
        /// What was being read.
        what: &'static str,
    },
    /// The first bytes are not a rigstream stream file.
    #[error("not a rigstream stream: the file must start with the magic bytes \"RGST\"")]
    BadMagic,
    /// A version this decoder does not know (newer than it, or never issued).
    #[error(
        "unsupported {what} version {got}: this decoder reads versions 1..={supported}; upgrade the decoder"
    )]
    UnsupportedVersion {
        /// Which version field.
        what: &'static str,
        /// The version found.
        got: u8,
        /// The newest version this decoder reads.
        supported: u8,
    },
    /// A count or size beyond the decoder's limits (guards against hostile input).
    #[error("{what} is {got}, over the limit of {max}")]
    LimitExceeded {
        /// What was counted.
        what: &'static str,
        /// The value found.
        got: u64,
        /// The limit.
        max: u64,
    },
    /// The bytes do not follow the format.
    #[error("malformed stream: {0}")]
    Malformed(String),
    /// A delta frame that does not follow the frame the decoder holds.
    #[error(
        "delta for tick {tick} is based on tick {base}, but the decoder holds tick {held:?}; resync with a keyframe"
    )]
    OutOfSequence {
        /// The frame's tick.
        tick: u64,
        /// The tick the delta was coded against.
        base: u64,
        /// The tick the decoder holds (none before its first keyframe).
        held: Option<u64>,
    },
    /// The encoder was given a pose that does not match its layout.
    #[error("pose does not fit the layout: {0}")]
    PoseMismatch(String),
    /// A value the profile cannot represent (non-finite, or beyond the quantisation range).
    #[error("cannot encode {what}: {why}")]
    Unrepresentable {
        /// The channel.
        what: String,
        /// Why.
        why: String,
    },
}

impl CodecError {
    /// A short, stable identifier of the error kind, the same in every decoder
    /// (`truncated`, `bad_magic`, `unsupported_version`, `limit_exceeded`, `malformed`,
    /// `out_of_sequence`, `pose_mismatch`, `unrepresentable`).
    pub fn code(&self) -> &'static str {
        match self {
            CodecError::Truncated { .. } => "truncated",
            CodecError::BadMagic => "bad_magic",
            CodecError::UnsupportedVersion { .. } => "unsupported_version",
            CodecError::LimitExceeded { .. } => "limit_exceeded",
            CodecError::Malformed(_) => "malformed",
            CodecError::OutOfSequence { .. } => "out_of_sequence",
            CodecError::PoseMismatch(_) => "pose_mismatch",
            CodecError::Unrepresentable { .. } => "unrepresentable",
        }
    }
}
