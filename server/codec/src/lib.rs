//! rigstream's pose stream codec.
//!
//! What goes over the wire per character per tick is its *local* pose (joint rotations,
//! and translations/scales where animated), its world transform, morph weights and a
//! physics blend weight; the client rebuilds the bone palette (model × inverse bind) with
//! one multiply per joint. Local rotations are smooth and small-ranged, so they quantise and
//! predict far better than 3×4 matrices (12 floats with redundant, correlated entries).
//!
//! - [`Layout`]: which channels are coded and how precisely, chosen per joint from the
//!   skeleton's geometry so the profile's error bound holds in world space.
//! - [`Encoder`] / [`Decoder`]: one delta chain — a keyframe, then deltas (second-order
//!   prediction, range-coded residuals with static probabilities scaled per channel by an
//!   adaptive Rice state; [`range`]). Any tick's state can be re-sent as a keyframe.
//! - [`EncoderBatch`]: sixteen chains of one layout (a crowd of one rig) quantised together
//!   on AVX-512 lanes (the crowd profile: on lanes of plain arrays, AVX2 or SSE2); each
//!   lane is an [`Encoder`] and writes an ordinary chain.
//! - [`Profile::Crowd`]: the 1 mm bound with nearest rounding and Rice-coded deltas, cheap
//!   to encode for many characters per tick.
//! - [`StreamFile`]: a chain on disk (`.rgst`), for tools and the test vectors.
//! - [`ErrorStats`]: the virtual-vertex error metric.
//!
//! The format, operation by operation, is in `docs/wire-format.md`; the Python
//! (`clients/python`) and TypeScript (`clients/web`) decoders follow it to the bit.
//! No I/O.
//!
//! # Layout
//! - `bytes.rs`: little-endian byte reading with typed truncation errors, LEB128 varints.
//! - `bits.rs`: bit I/O, zigzag, the adaptive Rice states that scale every channel, and
//!   version 1's Rice codes.
//! - `range.rs`: the binary range coder and the static probability tables of the
//!   range-coded (version 2 and 3) deltas.
//! - `quant.rs`: quantisation and the bit-exact dequantisation formulas of one value.
//! - `layout.rs`: the channels and per-joint precision chosen from the error bound
//!   ([`Layout`]).
//! - `state.rs`: the chain state and the coding of keyframes and deltas, frame format
//!   versions 1, 2 and 3 (written: [`FRAME_VERSION`]).
//! - `encoder.rs`: the [`Encoder`] of one chain: error compensation, error diffusion down the
//!   chain, DPCM on the 24-bit fine grid, a per-frame bound check and refinement.
//! - `decoder.rs`: the [`Decoder`] of one chain.
//! - `encoder_batch.rs`: 16 chains of one layout quantised together on AVX-512 lanes
//!   ([`EncoderBatch`], [`encode_batch`]); lanes it cannot take go to their own encoder.
//! - `chains.rs`: shared chains per profile, rate and joint subset, and shared keyframes for
//!   joiners ([`CharacterChains`], [`encode_chains`]).
//! - `crowd.rs`: the crowd profile's Rice-coded deltas (frame kinds 5 and 6).
//! - `crowd_batch.rs`: the crowd profile's quantisation on sixteen lanes of plain arrays
//!   (auto-vectorised; AVX2 where the CPU has it), the bound checked per joint.
//! - `clip_stream.rs`: a clip sampled at a fixed rate through an encoder.
//! - `stream_file.rs`: the `.rgst` stream file ([`StreamFile`]).
//! - `metric.rs`: the virtual-vertex error metric ([`ErrorStats`]).
//! - `baseline.rs`: 12-bit smallest-three packing, the comparison point of the figures.
//! - `error.rs`: [`CodecError`], the crate's one error type.

pub mod baseline;
pub mod bits;
pub mod bytes;
pub mod chains;
pub mod clip_stream;
mod crowd;
pub mod crowd_batch;
pub mod decoder;
pub mod encoder;
pub mod encoder_batch;
mod error;
pub mod layout;
pub mod metric;
pub mod quant;
pub mod range;
mod state;
pub mod stream_file;

pub use chains::{Chain, ChainKey, ChainSource, CharacterChains, SharedFrame, encode_chains};
pub use clip_stream::{SampledPoses, channels_from_clip, encode_poses, sample_at_rate};
pub use decoder::{DecodedPose, Decoder};
pub use encoder::{Encoder, PoseRef};
pub use encoder_batch::{BatchScratch, EncoderBatch, encode_batch};
pub use error::CodecError;
pub use layout::{Channels, Layout, LayoutSpec, NodeLayout, Profile};
pub use metric::{ErrorStats, ErrorSummary};
pub use state::{FRAME_VERSION, FrameKind, MAX_FRAME_BYTES, frame_kind};
pub use stream_file::StreamFile;
