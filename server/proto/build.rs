//! Generates the Rust types of proto/rigstream/v1 with protox (a pure-Rust protoc) and
//! tonic-prost-build, their canonical proto3 JSON mapping with pbjson-build, and writes the file descriptor set for gRPC reflection.

use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let root = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR")?).join("../../proto");
    let files = ["types", "skeleton", "stream", "control", "render", "live"]
        .map(|f| root.join(format!("rigstream/v1/{f}.proto")));
    for f in &files {
        println!("cargo:rerun-if-changed={}", f.display());
    }
    let fds = protox::compile(&files, [&root])?;
    let out = PathBuf::from(std::env::var("OUT_DIR")?);
    let descriptor = prost::Message::encode_to_vec(&fds);
    std::fs::write(out.join("rigstream_descriptor.bin"), &descriptor)?;
    // serde impls in the canonical proto3 JSON mapping (the JSON control API), except that
    // fields at their default value are written too (`"characterId": 0`, `"paused": false`):
    // clients need not know proto3's defaults to read a response.
    pbjson_build::Builder::new()
        .register_descriptors(&descriptor)?
        .emit_fields()
        .build(&[".rigstream"])?;
    tonic_prost_build::configure()
        // Frame payloads are shared by every subscriber of a chain: `Bytes`, not copies.
        .bytes(".rigstream.v1.CharacterFrame.payload")
        .build_client(true)
        .build_server(true)
        .build_transport(false)
        .compile_fds(fds)?;
    Ok(())
}
