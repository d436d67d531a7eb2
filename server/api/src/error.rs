//! The crate's one error type.

use thiserror::Error;

/// Why an outsider's request is refused. The server maps each variant to its own error
/// (`InvalidArgument`, or `TooLarge` for an oversized message) keeping the message text.
#[derive(Debug, Error, Clone, PartialEq, Eq)]
pub enum ApiError {
    /// A field's value is missing, not finite, outside its range, or names something the
    /// character's asset does not have. To fix: change the field the message names, within
    /// the range it gives or to one of the names it lists.
    #[error("{0}")]
    InvalidField(String),
    /// A client message is longer than the limit the server applies. To fix: send
    /// messages of at most `limit` bytes.
    #[error("message over the size limit: {len} bytes, at most {limit}")]
    TooLarge {
        /// The message's length in bytes.
        len: usize,
        /// The largest message accepted, in bytes.
        limit: usize,
    },
    /// The bytes are not a protobuf `ClientMessage`. To fix: send binary protobuf
    /// `ClientMessage` frames (`proto/rigstream/v1`).
    #[error("not a ClientMessage: {0}")]
    NotAClientMessage(String),
    /// A request body is not its type in the proto3 JSON mapping (bad syntax, an unknown
    /// field, a value of the wrong type). To fix: send the type's proto3 JSON, with the
    /// field names and value forms `docs/service.md` gives.
    #[error("the body is not a valid {ty} (proto3 JSON): {detail}")]
    JsonBody {
        /// The body's message type, e.g. `CreateSceneRequest`.
        ty: &'static str,
        /// The JSON parser's message, with its line and column.
        detail: String,
    },
}

/// An [`ApiError::InvalidField`].
pub(crate) fn bad(msg: impl Into<String>) -> ApiError {
    ApiError::InvalidField(msg.into())
}
