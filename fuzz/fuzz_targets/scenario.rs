//! The `scenario` fuzz target: [`rigstream_fuzz::scenario`] on every input.
//!
//!     cargo +nightly fuzz run --features libfuzzer scenario fuzz/corpus/scenario
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| rigstream_fuzz::scenario(data));
