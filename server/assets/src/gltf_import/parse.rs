//! Stage 1: the container and the JSON. The GLB header, attribute accessor indices, animation
//! indices and enum fields are checked where the `gltf` crate would index or unwrap them
//! unchecked.

use crate::AssetError;

use super::Importer;

impl Importer<'_> {
    /// Parses `bytes` (GLB or glTF JSON) into a validated document and its GLB BIN chunk.
    pub(super) fn parse(&self, bytes: &[u8]) -> Result<gltf::Gltf, AssetError> {
        if bytes.len() as u64 > self.limits.max_file_bytes {
            return Err(self.too_large(
                "file size",
                self.limits.max_file_bytes,
                bytes.len() as u64,
            ));
        }
        check_glb_header(bytes).map_err(|d| self.gltf_err(d))?;
        // Parse, check what the gltf crate's own validator dereferences unchecked, then
        // validate (its validator indexes attribute accessors without a bounds check: found by
        // the import_gltf fuzzer).
        let raw = gltf::Gltf::from_slice_without_validation(bytes)
            .map_err(|e| self.gltf_err(e.to_string()))?;
        check_attribute_indices(raw.document.as_json()).map_err(|d| self.gltf_err(d))?;
        check_animation_indices(raw.document.as_json()).map_err(|d| self.gltf_err(d))?;
        let blob = raw.blob;
        let document = gltf::Document::from_json(raw.document.into_json())
            .map_err(|e| self.gltf_err(e.to_string()))?;
        check_enums(&document).map_err(|d| self.gltf_err(d))?;
        Ok(gltf::Gltf { document, blob })
    }
}

/// Every mesh attribute and morph target must name an existing accessor.
fn check_attribute_indices(root: &gltf::json::Root) -> Result<(), String> {
    let n = root.accessors.len();
    for (m, mesh) in root.meshes.iter().enumerate() {
        for (p, prim) in mesh.primitives.iter().enumerate() {
            let targets = prim.targets.iter().flatten();
            let target_indices =
                targets.flat_map(|t| [t.positions, t.normals, t.tangents].into_iter().flatten());
            let indices = prim
                .attributes
                .values()
                .copied()
                .chain(prim.indices)
                .chain(target_indices);
            for i in indices {
                if i.value() >= n {
                    return Err(format!(
                        "mesh {m} primitive {p} uses accessor {}, but the file has {n}",
                        i.value()
                    ));
                }
            }
        }
    }
    Ok(())
}

/// Every animation channel must name an existing node and sampler of its animation, and
/// every sampler existing accessors: the `gltf` crate's `Channel::target` and
/// `Channel::sampler` index them unchecked (found by the `import_gltf` fuzzer).
fn check_animation_indices(root: &gltf::json::Root) -> Result<(), String> {
    let (nodes, accessors) = (root.nodes.len(), root.accessors.len());
    for (a, anim) in root.animations.iter().enumerate() {
        for (c, ch) in anim.channels.iter().enumerate() {
            let node = ch.target.node.value();
            if node >= nodes {
                return Err(format!(
                    "animation {a} channel {c} targets node {node}, but the file has {nodes}"
                ));
            }
            let sampler = ch.sampler.value();
            if sampler >= anim.samplers.len() {
                return Err(format!(
                    "animation {a} channel {c} uses sampler {sampler}, but the animation has {}",
                    anim.samplers.len()
                ));
            }
        }
        for (i, sm) in anim.samplers.iter().enumerate() {
            for (what, acc) in [("input", sm.input.value()), ("output", sm.output.value())] {
                if acc >= accessors {
                    return Err(format!(
                        "animation {a} sampler {i}'s {what} is accessor {acc}, but the file has {accessors}"
                    ));
                }
            }
        }
    }
    Ok(())
}

/// Refuses enum fields the `gltf` crate left as `Invalid` (an unknown animation path,
/// interpolation, accessor type or primitive mode): its accessors `unwrap` them and would
/// panic (found by the `import_gltf` fuzzer).
fn check_enums(doc: &gltf::Document) -> Result<(), String> {
    use gltf::json::validation::Checked;
    let root = doc.as_json();
    for (a, anim) in root.animations.iter().enumerate() {
        for (c, ch) in anim.channels.iter().enumerate() {
            if matches!(ch.target.path, Checked::Invalid) {
                return Err(format!(
                    "animation {a} channel {c}: unknown target path; use translation, rotation, scale or weights"
                ));
            }
        }
        for (i, sm) in anim.samplers.iter().enumerate() {
            if matches!(sm.interpolation, Checked::Invalid) {
                return Err(format!(
                    "animation {a} sampler {i}: unknown interpolation; use STEP, LINEAR or CUBICSPLINE"
                ));
            }
        }
    }
    for (i, acc) in root.accessors.iter().enumerate() {
        if matches!(acc.component_type, Checked::Invalid) || matches!(acc.type_, Checked::Invalid) {
            return Err(format!(
                "accessor {i}: unknown component type or element type"
            ));
        }
        if let Some(sp) = &acc.sparse
            && matches!(sp.indices.component_type, Checked::Invalid)
        {
            return Err(format!("accessor {i}: unknown sparse index component type"));
        }
    }
    for (m, mesh) in root.meshes.iter().enumerate() {
        for (p, prim) in mesh.primitives.iter().enumerate() {
            if matches!(prim.mode, Checked::Invalid) {
                return Err(format!("mesh {m} primitive {p}: unknown primitive mode"));
            }
        }
    }
    Ok(())
}

/// Checks a GLB header and chunk table before the `gltf` crate sees it (it overflows on a
/// declared length under 12).
fn check_glb_header(bytes: &[u8]) -> Result<(), String> {
    if !bytes.starts_with(b"glTF") {
        return Ok(());
    }
    if bytes.len() < 20 {
        return Err(format!(
            "GLB is {} bytes, shorter than its 12-byte header and first chunk header",
            bytes.len()
        ));
    }
    let word = |at: usize| {
        u32::from_le_bytes([bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]]) as u64
    };
    let version = word(4);
    if version != 2 {
        return Err(format!("GLB version {version}, only 2 is supported"));
    }
    let length = word(8);
    if length < 20 || length > bytes.len() as u64 {
        return Err(format!(
            "GLB header declares {length} bytes but the file has {}",
            bytes.len()
        ));
    }
    let mut at = 12u64;
    while at < length {
        if at + 8 > length {
            return Err("GLB chunk header is truncated".into());
        }
        let chunk_len = word(at as usize);
        if at + 8 + chunk_len > length {
            return Err(format!(
                "GLB chunk at byte {at} declares {chunk_len} bytes, past the end of the file"
            ));
        }
        at += 8 + chunk_len;
    }
    Ok(())
}
