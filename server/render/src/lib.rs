//! rigstream's rendering: the WGSL stages of `shaders/` ([`shaders`], each validated with
//! naga), a headless wgpu renderer ([`Renderer`]: assets uploaded once, frames of many
//! characters drawn offscreen and read back as PNG or JPEG), and compute skinning and
//! morphing ([`ComputeSkinner`]) checked against the CPU reference.
//!
//! Data flows in one way: the caller evaluates poses (the simulation or
//! `rigstream_assets::evaluate`) and passes scene-space joint matrices and morph weights per
//! character in a [`Frame`]; palettes are made here and skinning runs on the GPU.

mod camera;
mod compute;
mod error;
mod gpu;
mod gpu_asset;
mod image_out;
mod pose;
mod renderer;
pub mod shaders;

pub use camera::Camera;
pub use compute::{ComputeSkinner, SkinJob, SkinOutput};
pub use error::RenderError;
pub use gpu::{Backend, Gpu};
pub use image_out::{Encoding, Image, ImageDiff, diff};
pub use pose::{instance_from_pose, pose_instance};
pub use renderer::{
    AssetHandle, Frame, Instance, MAX_IMAGE_SIDE, MAX_INSTANCES, Renderer, Shading, Skinning,
};
pub use shaders::{STAGES, Stage, source, validate};
