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
//! The fast paths (poses as planes, batches of characters, the AVX2 and AVX-512 copies) give
//! the same bits as the per-joint jobs (tested), so digests do not depend on the CPU.
//!
//! # Layout
//! - `transform.rs`: the local TRS [`Transform`].
//! - `skeleton.rs`: the joint tree, rest pose, skins and morph slots ([`Skeleton`]).
//! - `clip.rs`: keyframed tracks and immutable clips ([`Track`], [`Clip`]).
//! - `dense_keys.rs`: the frame-major copy of the keys of clips whose joint tracks share one
//!   linear key grid, 8 joints per lane chunk, only the chunks a clip animates; the
//!   joint-major rotation copy of the batched jobs, built on their first use.
//! - `sampling.rs`: clip sampling with key cursors; loop modes and playheads.
//! - `blending.rs`: weighted blending with subtree masks.
//! - `additive.rs`: additive layers.
//! - `local_to_model.rs`: forward kinematics, one pass over the parents-first joints.
//! - `palette.rs`: skinning matrices and dual quaternions.
//! - `pose_soa.rs`: poses as planes ([`PoseSoa`]) and sampling and blending a vector of
//!   joints at a time (same bits as the per-joint jobs).
//! - `sample_blend.rs`: several clips sampled and blended in one pass over 8-joint chunks
//!   ([`sample_blend_soa`]; the rest pose exactly where no clip animates a chunk).
//! - `model_soa.rs`: FK from planes and skinning palettes as `Mat4`s
//!   ([`local_to_model_soa`], [`skinning_palette_mat4`]).
//! - `columns.rs`: affine products four lanes wide (`wide`), for FK and palettes.
//! - `isa.rs`: the plane loops compiled twice, the AVX2 copy run where the CPU has it;
//!   [`set_max_isa`] caps the level for every copy.
//! - `pose_batch.rs`: sampling, blending, FK and palettes for 16 characters of one skeleton
//!   and clip set, one character per vector lane (AVX-512, AVX2 and portable copies; every
//!   lane equals the one-character path bit for bit).
//! - `pose_batch/sampling.rs`: one clip sampled for 16 characters with no blending
//!   ([`sample_clip_batch`], lane for lane [`sample_clip`]); the simulation's Evaluate stage
//!   runs its single-clip characters through it.
//! - `mesh.rs`: mesh primitives, influences, morph targets.
//! - `morph.rs`: applying morph targets.
//! - `skinning.rs`: the CPU skinning reference (rigid, linear blend, dual quaternion).
//! - `error.rs`: [`AnimError`], the crate's one error type.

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
pub use clip::{Clip, ClipMemory, Interpolation, NLERP_MAX_ERROR_RAD, Track};
pub use error::AnimError;
pub use glam;
pub use isa::{Isa, max_isa, set_max_isa};
pub use local_to_model::local_to_model;
pub use mesh::{Influences, MAX_INFLUENCES, MeshPrimitive, MorphTarget};
pub use model_soa::{local_to_model_soa, skinning_palette_mat4};
pub use morph::apply_morph_targets;
pub use palette::{DualQuat, dual_quat_palette, rows_3x4, skinning_palette};
pub use pose_batch::{
    BATCH, BatchLayer, BatchScratch, MAX_BATCH_LAYERS, MatrixBatch, PoseBatch, batch_is_vectorised,
    local_to_model_batch, sample_blend_batch, sample_clip_batch, skinning_palette_batch,
};
pub use pose_soa::{PoseSoa, blend_soa, lerp_soa, sample_clip_soa};
pub use sample_blend::{ClipLayer, SampleBlendScratch, sample_blend_soa};
pub use sampling::{
    LoopMode, Playhead, PlayheadStep, SamplingCursor, sample_clip, sample_clip_masked,
};
pub use skeleton::{MAX_JOINTS, MorphSlot, NO_PARENT, Skeleton, Skin};
pub use skinning::{SkinningMethod, skin_dual_quat, skin_linear, skin_rigid};
pub use transform::{Transform, lerp_quat, normalize_quat};
