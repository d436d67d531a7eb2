//! The file formats an upload or a stream reader takes: glTF/GLB and BVH import, and the
//! `.rgst` stream decoder.

use rigstream_assets::{BufferSource, Limits};
use rigstream_codec::StreamFile;

/// The caps of a fuzzed import: the library's, with the file and its decoded data kept
/// small so that one input stays fast.
fn limits() -> Limits {
    Limits {
        max_file_bytes: 1 << 20,
        max_decoded_bytes: 64 << 20,
        ..Limits::default()
    }
}

/// glTF or GLB import of `data` (embedded buffers only, as an upload): an asset or an
/// `AssetError`.
pub fn import_gltf(data: &[u8]) {
    let _ = rigstream_assets::import_gltf("fuzz.glb", data, BufferSource::EmbeddedOnly, &limits());
}

/// BVH import of `data` at 0.01 m per unit: an asset or an `AssetError`.
pub fn import_bvh(data: &[u8]) {
    let _ = rigstream_assets::import_bvh("fuzz.bvh", data, 0.01, &limits());
}

/// A `.rgst` stream read and every frame decoded: poses or a `CodecError`.
pub fn decode_stream(data: &[u8]) {
    if let Ok(stream) = StreamFile::read(data) {
        let _ = stream.decode_all();
    }
}
