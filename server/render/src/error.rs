//! The render crate's error type.

/// What went wrong preparing a shader; each variant says how to fix it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RenderError {
    /// A stage name that `shaders/` does not have.
    #[error("no shader stage `{0}`; stages are listed in shaders/README.md")]
    UnknownStage(String),
    /// WGSL that naga cannot parse (the message has line and column).
    #[error("shader `{stage}` does not parse: {message}")]
    Parse {
        /// The stage file.
        stage: &'static str,
        /// naga's message.
        message: String,
    },
    /// WGSL that parses but is not valid (types, bindings, uniformity…).
    #[error("shader `{stage}` is not valid WGSL: {message}")]
    Invalid {
        /// The stage file.
        stage: &'static str,
        /// naga's message.
        message: String,
    },
}
