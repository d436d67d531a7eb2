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
//!   on AVX-512 lanes; each lane is an [`Encoder`] and writes an ordinary chain.
//! - [`StreamFile`]: a chain on disk (`.rgst`), for tools and the test vectors.
//! - [`ErrorStats`]: the virtual-vertex error metric.
//!
//! The format, operation by operation, is in `docs/wire-format.md`; the Python
//! (`clients/python`) and TypeScript (`clients/web`) decoders follow it to the bit.

pub mod baseline;
pub mod bits;
pub mod bytes;
pub mod chains;
pub mod clip_stream;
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
