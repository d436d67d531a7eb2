//! rigstream's fuzz targets: one plain function per parser or decoder that an outsider's
//! bytes reach. Each must return on any input (a value or a typed error), never panic, hang
//! or allocate without bound. `fuzz_targets/*.rs` wrap them for cargo-fuzz (nightly, the
//! `libfuzzer` feature); `tests/corpus.rs` replays every file of `corpus/<target>/` through
//! them on stable, so an input that once crashed stays a test.
//!
//! # Layout
//! - `files.rs`: the importers (glTF/GLB, BVH) and the stream decoder.
//! - `scenario.rs`: scenario TOML parsed and validated against the Fox.
//! - `requests.rs`: WebSocket client messages, gRPC request messages and JSON API bodies,
//!   decoded and then checked and converted as the server does.
//! - `fixture.rs`: the Fox (`assets/Fox.glb`) imported and built once, the asset requests
//!   are resolved against.
//! - `replay.rs`: the corpus replay: every input through its target, panics and hangs
//!   reported by file.

mod files;
mod fixture;
mod replay;
mod requests;
mod scenario;

pub use files::{decode_stream, import_bvh, import_gltf};
pub use replay::{Failure, INPUT_DEADLINE, replay_corpus};
pub use requests::{client_message, grpc_request, json_body};
pub use scenario::scenario;

/// A fuzz target: any bytes in, nothing out; it may only panic on a bug.
pub type Target = fn(&[u8]);

/// Every target by name; the name is its `fuzz_targets/<name>.rs` binary and its
/// `corpus/<name>/` folder.
pub const TARGETS: &[(&str, Target)] = &[
    ("import_gltf", import_gltf),
    ("import_bvh", import_bvh),
    ("decode_stream", decode_stream),
    ("scenario", scenario),
    ("client_message", client_message),
    ("grpc_request", grpc_request),
    ("json_body", json_body),
];
