//! rigstream's rendering. For now: the WGSL stages of `shaders/` ([`shaders`]), each parsed
//! and validated with naga. The headless wgpu renderer that binds them (offscreen targets,
//! many characters per frame, readback to PNG) is issue 6's next step.

mod error;
pub mod shaders;

pub use error::RenderError;
pub use shaders::{STAGES, Stage, source, validate};
