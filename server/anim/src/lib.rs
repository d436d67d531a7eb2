//! The animation core of rigstream: pure pose maths with no I/O, no async and no allocation
//! per evaluation.
//!
//! Data flows one way: a [`Skeleton`] and [`Clip`]s (built once, immutable) are sampled into
//! local poses ([`sample_clip`]), blended ([`blend_poses`], [`apply_additive`]), combined
//! into model space ([`local_to_model`]), turned into skinning palettes
//! ([`skinning_palette`], [`dual_quat_palette`]) and, for reference and tests, applied to
//! meshes on the CPU ([`apply_morph_targets`], [`skin_linear`], [`skin_dual_quat`]). Every job
//! borrows its inputs, writes into slices the caller owns and returns [`AnimError`] instead of
//! panicking on bad input.
//!
//! # Layout
//! - [`transform`]: the local TRS transform.
//! - [`skeleton`]: joint tree, rest pose, skins, morph slots.
//! - [`clip`]: tracks and clips (dense mocap clips also keep a frame-major copy of their
//!   keys, `dense_keys`, that samples a vector of tracks per loop).
//! - [`sampling`]: clip sampling with key cursors; loop modes and playheads.
//! - [`blending`]: weighted blending with subtree masks.
//! - [`additive`]: additive layers.
//! - [`local_to_model`]: forward kinematics.
//! - [`palette`]: skinning matrices and dual quaternions.
//! - [`pose_soa`]: poses as planes, and sampling, blending and FK a vector of joints at a
//!   time (the fast path for many characters; same bits as the per-joint jobs).
//! - [`model_soa`]: FK from planes and skinning palettes as `Mat4`s (the fast path's last
//!   two stages).
//! - [`sample_blend`]: sampling and blending several clips in one pass over the planes
//!   (the fast path's first stage).
//! - [`pose_batch`]: the same three stages for a batch of characters that share a skeleton
//!   and clips, one character per vector lane (the crowd path; same bits per character).
//! - [`mesh`]: mesh primitives, influences, morph targets.
//! - [`morph`]: applying morph targets.
//! - [`skinning`]: CPU skinning reference.

pub mod additive;
pub mod blending;
pub mod clip;
mod columns;
pub(crate) mod dense_keys;
mod error;
mod isa;
pub mod local_to_model;
pub mod mesh;
pub mod model_soa;
pub mod morph;
pub mod palette;
pub mod pose_batch;
pub mod pose_soa;
pub mod sample_blend;
pub mod sampling;
pub mod skeleton;
pub mod skinning;
pub mod transform;

pub use additive::{apply_additive, make_additive};
pub use blending::{BLEND_THRESHOLD, BlendLayer, JointMask, MaskError, blend_poses};
pub use clip::{Clip, Interpolation, NLERP_MAX_ERROR_RAD, Track};
pub use error::AnimError;
pub use glam;
pub use local_to_model::local_to_model;
pub use mesh::{Influences, MAX_INFLUENCES, MeshPrimitive, MorphTarget};
pub use model_soa::{local_to_model_soa, skinning_palette_mat4};
pub use morph::apply_morph_targets;
pub use palette::{DualQuat, dual_quat_palette, rows_3x4, skinning_palette};
pub use pose_batch::{
    BATCH, BatchLayer, BatchScratch, MAX_BATCH_LAYERS, MatrixBatch, PoseBatch,
    local_to_model_batch, sample_blend_batch, skinning_palette_batch,
};
pub use pose_soa::{PoseSoa, blend_soa, lerp_soa, sample_clip_soa};
pub use sample_blend::{ClipLayer, SampleBlendScratch, sample_blend_soa};
pub use sampling::{
    LoopMode, Playhead, PlayheadStep, SamplingCursor, sample_clip, sample_clip_masked,
};
pub use skeleton::{MAX_JOINTS, MorphSlot, NO_PARENT, Skeleton, Skin};
pub use skinning::{SkinningMethod, skin_dual_quat, skin_linear, skin_rigid};
pub use transform::{Transform, lerp_quat, normalize_quat};
