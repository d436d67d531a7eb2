//! The render crate's error type.

/// What went wrong preparing a shader, finding a GPU or rendering; each variant says how to
/// fix it.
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
    /// No GPU adapter on any backend tried.
    #[error(
        "no GPU adapter ({tried}); install a Vulkan driver (Debian: mesa-vulkan-drivers for \
         lavapipe) or EGL (libegl-mesa0), or set RIGSTREAM_GPU_BACKEND"
    )]
    NoAdapter {
        /// The backends tried and what each said.
        tried: String,
    },
    /// The adapter refused a device with what the renderer needs.
    #[error("the GPU adapter `{adapter}` refused a device: {message}")]
    Device {
        /// The adapter's name.
        adapter: String,
        /// wgpu's message.
        message: String,
    },
    /// An unknown value of RIGSTREAM_GPU_BACKEND.
    #[error("RIGSTREAM_GPU_BACKEND=`{0}`: use auto, vulkan or gl")]
    BadBackend(String),
    /// A frame request the renderer cannot draw (size, camera, counts).
    #[error("bad render request: {0}")]
    BadRequest(String),
    /// An asset handle this renderer did not hand out.
    #[error("asset {0} was not uploaded to this renderer; upload it first")]
    UnknownAsset(usize),
    /// An asset's texture that does not decode.
    #[error("asset `{asset}`: image {image} does not decode: {message}")]
    Texture {
        /// The asset's name.
        asset: String,
        /// The image index.
        image: usize,
        /// The decoder's message.
        message: String,
    },
    /// The GPU reported an error running the work (validation, out of memory, lost device).
    #[error("the GPU failed: {0}")]
    Gpu(String),
    /// Encoding the image failed.
    #[error("encoding the image failed: {0}")]
    Encode(String),
}
