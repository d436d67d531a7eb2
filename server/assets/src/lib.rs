//! Asset import for rigstream: glTF 2.0 (`.glb`, `.gltf`) and BVH mocap into the animation
//! core's types, with a cap on every size read from a file and a typed error naming the file
//! and the problem for anything malformed.
//!
//! # Layout
//! - `asset.rs`: the imported [`Asset`] and the caps on what a file may hold ([`Limits`]).
//! - `gltf_import.rs`: glTF import: buffers resolved here, every accessor range-checked,
//!   the whole import under a `catch_unwind` guard; `Importer::run` lists its stages.
//! - `gltf_import/parse.rs`: stage 1, the GLB container and the JSON, checked where the
//!   `gltf` crate would index or unwrap unchecked.
//! - `gltf_import/buffers.rs`: stage 2, buffers from the GLB chunk, `data:` URIs or files
//!   strictly inside the asset folder.
//! - `gltf_import/accessor.rs`: every accessor's count, byte range and sparse indices, and
//!   the element types each reader expects.
//! - `gltf_import/skeleton.rs`: stages 3 to 5, the node forest, the skeleton with its morph
//!   slots, and the skins.
//! - `gltf_import/primitive.rs`: stage 6, mesh primitives placed on nodes (attributes,
//!   indices, morph targets, 4 or 8 influences).
//! - `gltf_import/clip.rs`: stage 7, animations as clips, one track per channel, markers
//!   from `extras`.
//! - `gltf_import/material.rs`: stage 8, base colours and the images base-colour textures
//!   sample.
//! - `bvh.rs`: BVH import (any rotation order; End Sites as `<parent>_EndSite` leaf joints).
//! - `bvh_export.rs`: [`export_bvh`], a skeleton and its poses as BVH text the importer
//!   reads back to the same poses.
//! - `gltf_export.rs`: [`export_glb_animation`], a target's GLB with a take appended as
//!   one more animation.
//! - `import_transform.rs`: [`ImportTransform`], a uniform scale and an up-axis change
//!   applied to a whole asset (skeleton, skins, meshes and clips together).
//! - `bone_mesh.rs`: [`bone_mesh`], a skeleton as a skinned mesh of bones and joint
//!   diamonds (what a renderer draws for an asset without a mesh, such as a BVH take).
//! - `evaluate.rs`: a whole asset posed, morphed and skinned at one time (the reference
//!   `rigstream asset pose` prints).
//! - `error.rs`: [`AssetError`], the crate's one error type.

pub mod asset;
pub mod bone_mesh;
pub mod bvh;
pub mod bvh_export;
mod error;
pub mod evaluate;
pub mod gltf_export;
pub mod gltf_import;
pub mod import_transform;

use std::path::Path;

pub use asset::{Asset, AssetFormat, ImageData, Limits, Material, MeshInstance};
pub use bone_mesh::bone_mesh;
pub use bvh::import_bvh;
pub use bvh_export::{BvhExport, export_bvh};
pub use error::AssetError;
pub use evaluate::{DeformedMesh, EvaluatedPose, evaluate};
pub use gltf_export::{GlbAnimationExport, export_glb_animation};
pub use gltf_import::{BufferSource, import_gltf};
pub use import_transform::{ImportTransform, UpAxis};

/// Imports a file by extension (`.glb`, `.gltf`, `.bvh`). External glTF buffers are read
/// only from the file's own folder. `unit_scale` (metres per file unit) applies to BVH.
///
/// # Errors
/// Any [`AssetError`].
pub fn import_file(path: &Path, unit_scale: f32, limits: &Limits) -> Result<Asset, AssetError> {
    let name = path
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or("asset")
        .to_string();
    let display = path.display().to_string();
    let meta = std::fs::metadata(path).map_err(|e| AssetError::Io {
        file: display.clone(),
        source: e,
    })?;
    if meta.len() > limits.max_file_bytes {
        return Err(AssetError::TooLarge {
            file: display,
            what: "file size",
            limit: limits.max_file_bytes,
            got: meta.len(),
        });
    }
    let bytes = std::fs::read(path).map_err(|e| AssetError::Io {
        file: display.clone(),
        source: e,
    })?;
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .unwrap_or_default();
    match ext.as_str() {
        "glb" | "gltf" => {
            let folder = path.parent().unwrap_or(Path::new("."));
            import_gltf(&name, &bytes, BufferSource::Folder(folder), limits)
        }
        "bvh" => import_bvh(&name, &bytes, unit_scale, limits),
        _ => Err(AssetError::Unsupported {
            file: display,
            detail: format!("unknown extension `.{ext}`; expected .glb, .gltf or .bvh"),
        }),
    }
}

/// Imports bytes whose format is sniffed (GLB magic, `{` for glTF JSON, `HIERARCHY` for BVH),
/// with embedded glTF buffers only. The entry point for fuzzing and uploads.
///
/// # Errors
/// Any [`AssetError`].
pub fn import_bytes(
    name: &str,
    bytes: &[u8],
    unit_scale: f32,
    limits: &Limits,
) -> Result<Asset, AssetError> {
    let head = bytes
        .iter()
        .position(|b| !b.is_ascii_whitespace())
        .map(|i| &bytes[i..])
        .unwrap_or(&[]);
    if bytes.starts_with(b"glTF") || head.starts_with(b"{") {
        import_gltf(name, bytes, BufferSource::EmbeddedOnly, limits)
    } else if head.len() >= 9 && head[..9].eq_ignore_ascii_case(b"HIERARCHY") {
        import_bvh(name, bytes, unit_scale, limits)
    } else {
        Err(AssetError::Unsupported {
            file: name.into(),
            detail: "neither GLB, glTF JSON nor BVH".into(),
        })
    }
}
