//! rigstream's rendering: the WGSL stages of `shaders/` ([`shaders`], each validated with
//! naga), a headless wgpu renderer ([`Renderer`]: assets uploaded once, frames of many
//! characters drawn offscreen and read back as PNG or JPEG), and compute skinning and
//! morphing ([`ComputeSkinner`]) checked against the CPU reference.
//!
//! Data flows in one way: the caller evaluates poses (the simulation or
//! `rigstream_assets::evaluate`) and passes scene-space joint matrices and morph weights per
//! character in a [`Frame`]; palettes are made here and skinning runs on the GPU.
//!
//! # Layout
//! - `shaders.rs`: the WGSL stages of `shaders/` with `shaders/lib/skinning.wgsl` prepended,
//!   each validated with naga.
//! - `gpu.rs`: adapter and device with no window: Vulkan (a real GPU or lavapipe), then GL;
//!   `RIGSTREAM_GPU_BACKEND` picks one ([`Gpu`]).
//! - `gpu_asset.rs`: meshes, morph deltas, materials and base-colour textures uploaded once
//!   per asset.
//! - `renderer.rs`: the [`Renderer`]: [`Frame`]s of many characters, instanced per
//!   primitive, LBS or DQS in the vertex stage, lit, toon or flat shading, outlines, 4× MSAA,
//!   readback.
//! - `renderer/pipelines.rs`: what is built once: bind group layouts, the shaded and outline
//!   pipelines of each sample count, the white and warp-ramp textures, the sampler.
//! - `renderer/draw_groups.rs`: per frame, one instanced draw per asset primitive: palettes
//!   (LBS matrices or DQS), active morph targets, the draw uniform and its bind group.
//! - `renderer/draw.rs`: one frame's stages: camera and materials, targets, the pass (shaded,
//!   then outlines), readback.
//! - `compute.rs`: compute skinning and morphing with readback ([`ComputeSkinner`]), checked
//!   against the CPU reference.
//! - `camera.rs`: the pinhole [`Camera`].
//! - `ground.rs`: the [`Ground`], a checkerboard floor built as an asset.
//! - `pose.rs`: an asset or a simulation pose as an [`Instance`].
//! - `image_out.rs`: the read-back [`Image`], PNG and JPEG encoding, image diffs.
//! - `error.rs`: [`RenderError`], the crate's one error type.

mod camera;
mod compute;
mod error;
mod gpu;
mod gpu_asset;
mod ground;
mod image_out;
mod pose;
mod renderer;
pub mod shaders;

pub use camera::Camera;
pub use compute::{ComputeSkinner, SkinJob, SkinOutput};
pub use error::RenderError;
pub use gpu::{Backend, Gpu};
pub use ground::Ground;
pub use image_out::{Encoding, Image, ImageDiff, diff};
pub use pose::{instance_from_pose, pose_instance};
pub use renderer::{
    AssetHandle, Frame, Instance, MAX_IMAGE_SIDE, MAX_INSTANCES, Renderer, Shading, Skinning,
};
pub use shaders::{STAGES, Stage, source, validate};
