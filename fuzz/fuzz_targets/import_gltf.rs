//! Fuzzes glTF/GLB import: any bytes must give an asset or a typed error, never a panic.
//!
//!     cargo +nightly fuzz run import_gltf fuzz/seeds/gltf
#![no_main]

use libfuzzer_sys::fuzz_target;
use rigstream_assets::{BufferSource, Limits, import_gltf};

fuzz_target!(|data: &[u8]| {
    let limits = Limits { max_file_bytes: 1 << 20, max_decoded_bytes: 64 << 20, ..Limits::default() };
    let _ = import_gltf("fuzz.glb", data, BufferSource::EmbeddedOnly, &limits);
});
