//! The `grpc_request` fuzz target: [`rigstream_fuzz::grpc_request`] on every input.
//!
//!     cargo +nightly fuzz run --features libfuzzer grpc_request fuzz/corpus/grpc_request
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| rigstream_fuzz::grpc_request(data));
