//! The `json_body` fuzz target: [`rigstream_fuzz::json_body`] on every input.
//!
//!     cargo +nightly fuzz run --features libfuzzer json_body fuzz/corpus/json_body
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| rigstream_fuzz::json_body(data));
