//! The `import_bvh` fuzz target: [`rigstream_fuzz::import_bvh`] on every input.
//!
//!     cargo +nightly fuzz run --features libfuzzer import_bvh fuzz/corpus/import_bvh
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| rigstream_fuzz::import_bvh(data));
