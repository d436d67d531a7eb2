//! The `client_message` fuzz target: [`rigstream_fuzz::client_message`] on every input.
//!
//!     cargo +nightly fuzz run --features libfuzzer client_message fuzz/corpus/client_message
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| rigstream_fuzz::client_message(data));
