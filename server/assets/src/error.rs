//! The one error type of asset import.

use rigstream_anim::AnimError;

/// Why an asset could not be imported. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum AssetError {
    /// The file (or a buffer beside it) could not be read.
    ///
    /// To fix: check the path and permissions.
    #[error("{file}: cannot read: {source}")]
    Io {
        /// The file.
        file: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// Something in the file is larger than rigstream accepts.
    ///
    /// To fix: reduce the asset (split clips, decimate meshes) or raise the limit in
    /// [`crate::Limits`].
    #[error("{file}: {what} is {got}, over the limit of {limit}")]
    TooLarge {
        /// The file.
        file: String,
        /// What was counted.
        what: &'static str,
        /// The limit.
        limit: u64,
        /// What the file has.
        got: u64,
    },
    /// The file extension or container is not one rigstream imports.
    ///
    /// To fix: give a `.glb`, `.gltf` or `.bvh` file.
    #[error("{file}: unsupported: {detail}")]
    Unsupported {
        /// The file.
        file: String,
        /// What is not supported.
        detail: String,
    },
    /// The glTF JSON or GLB container is malformed or fails validation.
    ///
    /// To fix: run the file through the Khronos glTF validator and re-export it.
    #[error("{file}: {detail}")]
    Gltf {
        /// The file.
        file: String,
        /// The parser's or validator's message.
        detail: String,
    },
    /// A buffer URI is not allowed or cannot be resolved.
    ///
    /// To fix: embed the buffer (GLB or a `data:` URI) or place it beside the file, inside the
    /// asset folder; `..`, absolute paths and `file://` are refused.
    #[error("{file}: buffer URI `{uri}` refused: {reason}")]
    BadUri {
        /// The file.
        file: String,
        /// The URI (truncated to 80 characters).
        uri: String,
        /// Why it was refused.
        reason: &'static str,
    },
    /// An accessor reads outside its buffer or has the wrong type for its use.
    ///
    /// To fix: re-export the file; the accessor's buffer view, offset, count or type is wrong.
    #[error("{file}: accessor {accessor}: {detail}")]
    BadAccessor {
        /// The file.
        file: String,
        /// The accessor index.
        accessor: usize,
        /// What is wrong.
        detail: String,
    },
    /// The node hierarchy is not a forest (a node with two parents, or a cycle).
    ///
    /// To fix: re-export the file; every node may have at most one parent.
    #[error("{file}: node hierarchy: {detail}")]
    Hierarchy {
        /// The file.
        file: String,
        /// What is wrong.
        detail: String,
    },
    /// A BVH file is malformed.
    ///
    /// To fix: correct the file at the line given.
    #[error("{file}:{line}: {detail}")]
    Bvh {
        /// The file.
        file: String,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        detail: String,
    },
    /// The data parsed but does not make valid animation data.
    ///
    /// To fix: see the inner message.
    #[error("{file}: {source}")]
    Anim {
        /// The file.
        file: String,
        /// The core's error.
        source: AnimError,
    },
    /// The glTF parser panicked on this input (a bug guarded against, reported as data error).
    ///
    /// To fix: re-export the file; please report it to rigstream with the file attached.
    #[error("{file}: the glTF parser failed on this input: {detail}")]
    ParserPanic {
        /// The file.
        file: String,
        /// The panic message.
        detail: String,
    },
    /// A take cannot be written in the format asked for.
    ///
    /// To fix: see the reason (give frames, a positive frame time, joint names without
    /// spaces).
    #[error("cannot export {format}: {reason}")]
    Export {
        /// The format (`BVH`).
        format: &'static str,
        /// What is wrong.
        reason: String,
    },
}
