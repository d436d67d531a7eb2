//! The `import_gltf` fuzz target: [`rigstream_fuzz::import_gltf`] on every input.
//!
//!     cargo +nightly fuzz run --features libfuzzer import_gltf fuzz/corpus/import_gltf
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| rigstream_fuzz::import_gltf(data));
