//! The `decode_stream` fuzz target: [`rigstream_fuzz::decode_stream`] on every input.
//!
//!     cargo +nightly fuzz run --features libfuzzer decode_stream fuzz/corpus/decode_stream
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| rigstream_fuzz::decode_stream(data));
