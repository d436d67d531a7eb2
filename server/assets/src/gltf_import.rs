//! glTF 2.0 import (`.glb`, and `.gltf` with `data:` URIs or buffers beside the file).
//!
//! The `gltf` crate parses and validates the JSON; this module resolves buffers itself (GLB
//! chunk, `data:` URI, or a file strictly inside the asset folder), checks every accessor's
//! byte range and type before reading it, caps every count, and runs the whole import under
//! `catch_unwind` so a parser bug on hostile input becomes [`AssetError::ParserPanic`].
//!
//! Every node becomes a skeleton joint (parents first), so FK handles animated non-joint
//! nodes and the ancestors of skin joints uniformly; skins index into that skeleton.
//!
//! `Importer::run` lists the stages; each lives in the file named after it: `parse.rs`
//! (container and JSON), `buffers.rs`, `accessor.rs` (ranges and types), `skeleton.rs`
//! (node forest, skeleton, morph slots, skins), `primitive.rs` (meshes), `clip.rs`
//! (animations) and `material.rs`.

mod accessor;
mod buffers;
mod clip;
mod material;
mod parse;
mod primitive;
mod skeleton;

use std::path::Path;

use crate::{Asset, AssetError, AssetFormat, Limits};

/// Where external buffers may be read from.
#[derive(Debug, Clone, Copy)]
pub enum BufferSource<'a> {
    /// Only the GLB chunk and `data:` URIs.
    EmbeddedOnly,
    /// Also files under this folder (relative URIs without `..`).
    Folder(&'a Path),
}

/// Imports a glTF or GLB from bytes. `name` is used in errors.
///
/// # Errors
/// Any [`AssetError`]; never panics (a panic inside the parser is caught and reported).
pub fn import_gltf(
    name: &str,
    bytes: &[u8],
    buffers: BufferSource<'_>,
    limits: &Limits,
) -> Result<Asset, AssetError> {
    let result = quiet_panics(name, || Importer::new(name, limits).run(bytes, buffers));
    match result {
        Ok(r) => r,
        Err(p) => Err(AssetError::ParserPanic {
            file: name.into(),
            detail: p
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| p.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown".into()),
        }),
    }
}

std::thread_local! {
    /// The file this thread is importing under [`quiet_panics`], if any.
    static CAUGHT_IMPORT: std::cell::RefCell<Option<String>> = const { std::cell::RefCell::new(None) };
}

/// Runs `f` under `catch_unwind`, with a panic inside it reported by the process's panic
/// hook as one line naming the file (it becomes [`AssetError::ParserPanic`], so a
/// backtrace per hostile request would only flood the log). The hook is installed once and
/// hands every other panic to the hook that was there before.
fn quiet_panics<T>(name: &str, f: impl FnOnce() -> T) -> std::thread::Result<T> {
    static HOOK: std::sync::Once = std::sync::Once::new();
    HOOK.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            let caught = CAUGHT_IMPORT.with(|c| c.borrow().clone());
            match caught {
                Some(file) => {
                    let at = info
                        .location()
                        .map(|l| format!(" at {}:{}", l.file(), l.line()))
                        .unwrap_or_default();
                    eprintln!(
                        "rigstream-assets: the glTF parser panicked on {file}{at} (caught; the \
                         import fails with a parser-panic error)"
                    );
                }
                None => previous(info),
            }
        }));
    });
    CAUGHT_IMPORT.with(|c| *c.borrow_mut() = Some(name.to_owned()));
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f));
    CAUGHT_IMPORT.with(|c| *c.borrow_mut() = None);
    r
}

/// One import: the file's name for errors, the caps, and the bytes decoded so far (counted
/// against [`Limits::max_decoded_bytes`] across every stage).
struct Importer<'l> {
    file: String,
    limits: &'l Limits,
    decoded: u64,
}

/// What the stages after the buffers share: the document, its buffers and its nodes as
/// skeleton joints.
struct Scene<'d> {
    doc: &'d gltf::Document,
    /// Every buffer's bytes, by buffer index.
    buffers: Vec<Vec<u8>>,
    /// The document's nodes, by node index.
    nodes: Vec<gltf::Node<'d>>,
    /// Node indices parents first: joint `j` is node `order[j]`.
    order: Vec<usize>,
    /// Each node's parent node.
    parent_of: Vec<Option<usize>>,
    /// Each node's joint (the inverse of `order`).
    joint_of_node: Vec<u16>,
    /// Each node's morph slot, where its mesh has morph targets (filled by the skeleton
    /// stage).
    slot_of_node: Vec<Option<usize>>,
}

impl<'l> Importer<'l> {
    fn new(name: &str, limits: &'l Limits) -> Self {
        Self {
            file: name.to_string(),
            limits,
            decoded: 0,
        }
    }

    fn too_large(&self, what: &'static str, limit: u64, got: u64) -> AssetError {
        AssetError::TooLarge {
            file: self.file.clone(),
            what,
            limit,
            got,
        }
    }

    fn gltf_err(&self, detail: impl Into<String>) -> AssetError {
        let detail = detail.into();
        AssetError::Gltf {
            file: self.file.clone(),
            detail: if detail.starts_with("invalid glTF") {
                detail
            } else {
                format!("invalid glTF: {detail}")
            },
        }
    }

    fn anim(&self, source: rigstream_anim::AnimError) -> AssetError {
        AssetError::Anim {
            file: self.file.clone(),
            source,
        }
    }

    /// Counts `bytes` more decoded data against [`Limits::max_decoded_bytes`].
    fn count_decoded(&mut self, bytes: u64) -> Result<(), AssetError> {
        self.decoded += bytes;
        if self.decoded > self.limits.max_decoded_bytes {
            return Err(self.too_large(
                "decoded data bytes",
                self.limits.max_decoded_bytes,
                self.decoded,
            ));
        }
        Ok(())
    }

    /// The import as its stages, in order; each refuses what it cannot read before the next
    /// one starts.
    fn run(mut self, bytes: &[u8], source: BufferSource<'_>) -> Result<Asset, AssetError> {
        // Stage 1: container and JSON, checked where the gltf crate would panic.
        let gltf = self.parse(bytes)?;
        // Stage 2: buffers.
        let buffers = self.load_buffers(&gltf.document, gltf.blob.as_deref(), source)?;
        // Stage 3: every accessor's range and the forest of nodes.
        let mut scene = self.scene(&gltf.document, buffers)?;
        // Stage 4: skeleton with morph slots.
        let (skeleton, morph_target_names) = self.read_skeleton(&mut scene)?;
        // Stage 5: skins.
        let skins = self.read_skins(&scene, &skeleton)?;
        // Stage 6: meshes placed on nodes.
        let meshes = self.read_meshes(&scene, &skins)?;
        // Stage 7: animations.
        let clips = self.read_clips(&scene, &skeleton)?;
        // Stage 8: materials' base colour and the images they sample.
        let (materials, images) = self.read_materials(scene.doc, &scene.buffers, source)?;
        Ok(Asset {
            name: self.file.clone(),
            format: AssetFormat::Gltf,
            source_index: scene.order,
            end_site: vec![false; skeleton.joint_count()],
            skeleton,
            skins,
            meshes,
            clips,
            unit_scale: 1.0,
            morph_target_names,
            materials,
            images,
        })
    }
}
