//! Fuzzes BVH import: any bytes must give an asset or a typed error, never a panic.
//!
//!     cargo +nightly fuzz run import_bvh fuzz/seeds/bvh
#![no_main]

use libfuzzer_sys::fuzz_target;
use rigstream_assets::{Limits, import_bvh};

fuzz_target!(|data: &[u8]| {
    let limits = Limits { max_file_bytes: 1 << 20, max_decoded_bytes: 64 << 20, ..Limits::default() };
    let _ = import_bvh("fuzz.bvh", data, 0.01, &limits);
});
