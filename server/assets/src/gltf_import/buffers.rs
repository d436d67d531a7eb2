//! Stage 2: buffers, resolved here rather than by the `gltf` crate: the GLB BIN chunk, a
//! `data:` URI (base64, capped before decoding), or a relative file strictly inside the
//! asset folder (no scheme, no absolute path, no `..`).

use std::path::{Component, Path};

use base64::Engine;

use crate::AssetError;

use super::{BufferSource, Importer};

impl Importer<'_> {
    /// Every buffer's bytes, each at least as long as it declares.
    pub(super) fn load_buffers(
        &mut self,
        doc: &gltf::Document,
        blob: Option<&[u8]>,
        source: BufferSource<'_>,
    ) -> Result<Vec<Vec<u8>>, AssetError> {
        let mut out = Vec::new();
        for buffer in doc.buffers() {
            let data = match buffer.source() {
                gltf::buffer::Source::Bin => blob
                    .ok_or_else(|| {
                        self.gltf_err("buffer refers to the GLB BIN chunk, which is missing")
                    })?
                    .to_vec(),
                gltf::buffer::Source::Uri(uri) => self.read_uri(uri, source)?,
            };
            if (data.len() as u64) < buffer.length() as u64 {
                return Err(self.gltf_err(format!(
                    "buffer {} declares {} bytes but has {}",
                    buffer.index(),
                    buffer.length(),
                    data.len()
                )));
            }
            self.decoded += data.len() as u64;
            out.push(data);
        }
        Ok(out)
    }

    /// The bytes a buffer or image URI names, under the rules in this module's docs.
    pub(super) fn read_uri(
        &self,
        uri: &str,
        source: BufferSource<'_>,
    ) -> Result<Vec<u8>, AssetError> {
        let refuse = |reason| AssetError::BadUri {
            file: self.file.clone(),
            uri: uri.chars().take(80).collect(),
            reason,
        };
        if let Some(rest) = uri.strip_prefix("data:") {
            let (meta, payload) = rest
                .split_once(',')
                .ok_or_else(|| refuse("malformed data URI"))?;
            if !meta.ends_with(";base64") {
                return Err(refuse("data URI is not base64"));
            }
            if payload.len() as u64 / 4 * 3 > self.limits.max_file_bytes {
                return Err(refuse("data URI larger than the file size limit"));
            }
            return base64::engine::general_purpose::STANDARD
                .decode(payload)
                .map_err(|_| refuse("data URI is not valid base64"));
        }
        if uri.contains(':') {
            return Err(refuse(
                "only data: URIs and relative paths are allowed (no file:// or other schemes)",
            ));
        }
        let decoded = percent_encoding::percent_decode_str(uri)
            .decode_utf8()
            .map_err(|_| refuse("percent-encoding does not decode to UTF-8"))?;
        let rel = Path::new(decoded.as_ref());
        if rel.is_absolute() || decoded.starts_with('/') || decoded.starts_with('\\') {
            return Err(refuse("absolute paths are refused"));
        }
        if rel
            .components()
            .any(|c| !matches!(c, Component::Normal(_) | Component::CurDir))
            || decoded.contains('\\')
        {
            return Err(refuse("paths must stay inside the asset folder (no `..`)"));
        }
        let BufferSource::Folder(root) = source else {
            return Err(refuse(
                "external buffers are not allowed here; embed the buffer",
            ));
        };
        let path = root.join(rel);
        let meta = std::fs::metadata(&path).map_err(|e| AssetError::Io {
            file: format!("{} (buffer {})", self.file, path.display()),
            source: e,
        })?;
        if meta.len() > self.limits.max_file_bytes {
            return Err(self.too_large(
                "external buffer size",
                self.limits.max_file_bytes,
                meta.len(),
            ));
        }
        std::fs::read(&path).map_err(|e| AssetError::Io {
            file: format!("{} (buffer {})", self.file, path.display()),
            source: e,
        })
    }
}
