//! The headless renderer: assets uploaded once, then frames of many characters drawn into
//! an offscreen target (4× MSAA) and read back as RGBA8. Characters that share an asset are
//! drawn instanced: one draw per primitive, instance i reading palette i.
//!
//! The stages live in files named after them: `renderer/pipelines.rs` (bind group layouts
//! and pipelines, built once), `renderer/draw_groups.rs` (per frame: palettes, active morph
//! targets and the draw uniform of each asset primitive) and `renderer/draw.rs` (per frame:
//! camera and materials, targets, the pass, readback).

mod draw;
mod draw_groups;
mod pipelines;

use std::sync::Arc;

use rigstream_anim::glam::{Affine3A, Vec3};
use rigstream_assets::Asset;

use crate::gpu_asset::{GpuAsset, Shared};
use crate::{Camera, Gpu, Image, RenderError};

use pipelines::Pipelines;

/// The largest image side a render may ask for.
pub const MAX_IMAGE_SIDE: u32 = 4096;
/// The most character instances in one frame.
pub const MAX_INSTANCES: usize = 4096;
/// Sample counts: [`Frame::msaa`] picks 4, else 1.
const SAMPLE_COUNTS: [u32; 2] = [1, 4];
const COLOR: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8UnormSrgb;
const DEPTH: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;

/// How surfaces are shaded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Shading {
    /// glTF base colour (factor × texture), Lambert + ambient.
    #[default]
    Lit,
    /// Team Fortress 2-style illustrative shading: half-Lambert through a warp ramp, rim
    /// light, and outlines when [`Frame::outline`] is set.
    Toon,
    /// One flat unlit colour ([`Frame::flat_color`]): silhouettes.
    Flat,
}

impl Shading {
    /// Parses `lit`, `toon` or `flat`.
    pub fn from_name(s: &str) -> Option<Self> {
        match s {
            "lit" => Some(Self::Lit),
            "toon" => Some(Self::Toon),
            "flat" => Some(Self::Flat),
            _ => None,
        }
    }
}

/// How the vertex stage skins.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Skinning {
    /// Linear blend skinning.
    #[default]
    Linear,
    /// Dual quaternion skinning.
    DualQuaternion,
}

/// A handle to an uploaded asset.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct AssetHandle(pub usize);

/// One character to draw: its asset, every skeleton joint's scene-space matrix, and its
/// flat morph weights (the skeleton's morph slots; may be empty).
#[derive(Debug, Clone)]
pub struct Instance {
    /// The asset.
    pub asset: AssetHandle,
    /// Scene-space joint matrices, one per skeleton joint.
    pub joints: Vec<Affine3A>,
    /// Flat morph weights.
    pub morph_weights: Vec<f32>,
}

/// What to draw and how.
#[derive(Debug, Clone)]
pub struct Frame<'a> {
    /// Width in pixels (1..=[`MAX_IMAGE_SIDE`]).
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// The camera.
    pub camera: Camera,
    /// Shading.
    pub shading: Shading,
    /// Skinning method.
    pub skinning: Skinning,
    /// Toon outlines (toon shading only).
    pub outline: bool,
    /// 4× multisampling (smoother edges; about half the frame rate on lavapipe).
    pub msaa: bool,
    /// Clear colour (linear RGBA).
    pub background: [f32; 4],
    /// The colour of flat shading (linear RGBA).
    pub flat_color: [f32; 4],
    /// The characters.
    pub instances: &'a [Instance],
}

impl<'a> Frame<'a> {
    /// A lit, LBS-skinned frame with a grey background.
    pub fn new(width: u32, height: u32, camera: Camera, instances: &'a [Instance]) -> Self {
        Self {
            width,
            height,
            camera,
            shading: Shading::Lit,
            skinning: Skinning::Linear,
            outline: true,
            msaa: true,
            background: [0.18, 0.2, 0.24, 1.0],
            flat_color: [1.0; 4],
            instances,
        }
    }
}

/// The headless renderer.
#[derive(Debug)]
pub struct Renderer {
    gpu: Arc<Gpu>,
    camera_layout: wgpu::BindGroupLayout,
    draw_layout: wgpu::BindGroupLayout,
    material_layout: wgpu::BindGroupLayout,
    /// Per sample count of [`SAMPLE_COUNTS`].
    pipelines: [Pipelines; 2],
    white: wgpu::TextureView,
    warp: wgpu::TextureView,
    sampler: wgpu::Sampler,
    assets: Vec<GpuAsset>,
}

fn bytes_of(values: &[f32]) -> Vec<u8> {
    values.iter().flat_map(|f| f.to_le_bytes()).collect()
}

impl Renderer {
    /// Builds the pipelines on `gpu` (validating every stage with naga first).
    ///
    /// # Errors
    /// A shader's [`RenderError`], or [`RenderError::Gpu`] when the device refuses a pipeline.
    pub fn new(gpu: Arc<Gpu>) -> Result<Self, RenderError> {
        let g = gpu.clone();
        g.scoped(|| Self::build(gpu))
    }

    /// The GPU this renderer draws on.
    pub fn gpu(&self) -> &Arc<Gpu> {
        &self.gpu
    }

    fn shared(&self) -> Shared<'_> {
        Shared {
            device: &self.gpu.device,
            queue: &self.gpu.queue,
            material_layout: &self.material_layout,
            white: &self.white,
            warp: &self.warp,
            sampler: &self.sampler,
            max_texture: self.gpu.limits.max_texture_dimension_2d,
        }
    }

    /// Uploads an asset's meshes, materials and textures (once; frames refer to the handle).
    ///
    /// # Errors
    /// [`RenderError::Texture`] for an image that does not decode, [`RenderError::Gpu`].
    pub fn upload(&mut self, asset: &Asset) -> Result<AssetHandle, RenderError> {
        let gpu = self.gpu.clone();
        let uploaded = gpu.scoped(|| GpuAsset::upload(&self.shared(), asset))?;
        self.assets.push(uploaded);
        Ok(AssetHandle(self.assets.len() - 1))
    }

    /// The bind-pose radius of an uploaded asset's meshes (what framing cameras use).
    pub fn asset_radius(&self, asset: AssetHandle) -> Option<f32> {
        self.assets.get(asset.0).map(|a| a.radius)
    }

    /// Draws a frame and reads it back.
    ///
    /// # Errors
    /// [`RenderError::BadRequest`] for a size, camera or instance the renderer cannot draw,
    /// [`RenderError::UnknownAsset`], [`RenderError::Gpu`].
    pub fn render(&self, frame: &Frame<'_>) -> Result<Image, RenderError> {
        self.check(frame)?;
        self.gpu.scoped(|| self.draw(frame))
    }

    fn check(&self, frame: &Frame<'_>) -> Result<(), RenderError> {
        let max = MAX_IMAGE_SIDE.min(self.gpu.limits.max_texture_dimension_2d);
        if frame.width == 0 || frame.height == 0 || frame.width > max || frame.height > max {
            return Err(RenderError::BadRequest(format!(
                "image size {}×{} must be 1..={max} on each side",
                frame.width, frame.height
            )));
        }
        frame.camera.validate()?;
        if frame.instances.len() > MAX_INSTANCES {
            return Err(RenderError::BadRequest(format!(
                "{} characters in one frame; at most {MAX_INSTANCES}",
                frame.instances.len()
            )));
        }
        for (i, inst) in frame.instances.iter().enumerate() {
            let a = self
                .assets
                .get(inst.asset.0)
                .ok_or(RenderError::UnknownAsset(inst.asset.0))?;
            if inst.joints.len() != a.joint_count {
                return Err(RenderError::BadRequest(format!(
                    "instance {i}: {} joint matrices for `{}`, which has {} joints",
                    inst.joints.len(),
                    a.name,
                    a.joint_count
                )));
            }
            if !inst.joints.iter().all(|m| m.is_finite())
                || !inst.morph_weights.iter().all(|w| w.is_finite())
            {
                return Err(RenderError::BadRequest(format!(
                    "instance {i}: joint matrices and morph weights must be finite"
                )));
            }
        }
        Ok(())
    }

    /// A bounding sphere of some characters: their joints' positions, widened to hold each
    /// asset's bind-pose mesh radius around its root (what a framing camera needs).
    pub fn bounds(&self, instances: &[Instance]) -> Option<(Vec3, f32)> {
        let mut lo = Vec3::splat(f32::INFINITY);
        let mut hi = Vec3::splat(f32::NEG_INFINITY);
        for inst in instances {
            for m in &inst.joints {
                let p = Vec3::from(m.translation);
                lo = lo.min(p);
                hi = hi.max(p);
            }
            // Unskinned meshes: their bind-space radius around their node.
            let Some(a) = self.assets.get(inst.asset.0) else {
                continue;
            };
            for mesh in a.meshes.iter().filter(|m| m.skin.is_none()) {
                let Some(m) = inst.joints.get(mesh.joint as usize) else {
                    continue;
                };
                let scale = Vec3::from(m.matrix3.x_axis)
                    .length()
                    .max(Vec3::from(m.matrix3.y_axis).length())
                    .max(Vec3::from(m.matrix3.z_axis).length());
                let p = Vec3::from(m.translation);
                let r = Vec3::splat(mesh.radius * scale);
                lo = lo.min(p - r);
                hi = hi.max(p + r);
            }
        }
        if !lo.is_finite() || !hi.is_finite() {
            return None;
        }
        let center = (lo + hi) * 0.5;
        let r = ((hi - lo).length() * 0.5).max(1e-3);
        Some((center, r * 1.4))
    }
}
