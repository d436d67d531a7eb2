//! glTF export of a take: the target's own GLB with the take appended as one more animation
//! (linear samplers, one key per frame, on the nodes whose transforms leave their rest
//! values), so the file keeps its meshes, skins and materials and any glTF tool plays the
//! cleaned take on the character. Only binary glTF (`.glb`) is rewritten: a `.gltf` keeps
//! its buffers in other files.

use rigstream_anim::Transform;
use serde_json::{Value, json};

use crate::{Asset, AssetError};

const MAGIC: u32 = 0x4654_6C67;
const JSON_CHUNK: u32 = 0x4E4F_534A;
const BIN_CHUNK: u32 = 0x004E_4942;

/// What [`export_glb_animation`] writes.
#[derive(Debug, Clone, Copy)]
pub struct GlbAnimationExport<'a> {
    /// The target's GLB file, as it was imported.
    pub glb: &'a [u8],
    /// That file imported (its skeleton's joints name their glTF nodes).
    pub asset: &'a Asset,
    /// Frame-major local poses on the asset's skeleton.
    pub frames: &'a [Vec<Transform>],
    /// Seconds between frames.
    pub frame_time: f64,
    /// The new animation's name.
    pub name: &'a str,
}

fn bad(reason: impl Into<String>) -> AssetError {
    AssetError::Export {
        format: "glTF",
        reason: reason.into(),
    }
}

/// The GLB's JSON and binary chunks.
fn chunks(glb: &[u8]) -> Result<(Value, Vec<u8>), AssetError> {
    let u32_at = |o: usize| {
        glb.get(o..o + 4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    };
    if u32_at(0) != Some(MAGIC) || u32_at(4) != Some(2) {
        return Err(bad(
            "the target is not a version 2 GLB (export needs a .glb, not a .gltf)",
        ));
    }
    let (mut json, mut bin) = (None, Vec::new());
    let mut at = 12;
    while let (Some(len), Some(kind)) = (u32_at(at), u32_at(at + 4)) {
        let body = glb
            .get(at + 8..at + 8 + len as usize)
            .ok_or_else(|| bad("a GLB chunk runs past the file"))?;
        match kind {
            JSON_CHUNK => {
                json = Some(
                    serde_json::from_slice::<Value>(body)
                        .map_err(|e| bad(format!("GLB JSON: {e}")))?,
                )
            }
            BIN_CHUNK => bin = body.to_vec(),
            _ => {}
        }
        at += 8 + len as usize;
    }
    Ok((json.ok_or_else(|| bad("the GLB has no JSON chunk"))?, bin))
}

/// A node channel glTF animates.
#[derive(Clone, Copy)]
enum Path {
    Translation,
    Rotation,
    Scale,
}

impl Path {
    const ALL: [Self; 3] = [Self::Translation, Self::Rotation, Self::Scale];

    fn name(self) -> &'static str {
        match self {
            Self::Translation => "translation",
            Self::Rotation => "rotation",
            Self::Scale => "scale",
        }
    }

    /// The channel's values of `t` (3 or 4 of them).
    fn of(self, t: &Transform) -> Vec<f32> {
        match self {
            Self::Translation => t.translation.to_array().to_vec(),
            Self::Rotation => t.rotation.normalize().to_array().to_vec(),
            Self::Scale => t.scale.to_array().to_vec(),
        }
    }
}

/// The new binary data and the buffer views and accessors that describe it.
struct Builder {
    bin: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

impl Builder {
    /// `values` appended (4-byte aligned) as one buffer view and accessor of `width`-float
    /// elements (with min and max for a scalar one: animation inputs need them); the
    /// accessor's index among the new ones.
    fn floats(&mut self, values: &[f32], width: usize) -> usize {
        while !self.bin.len().is_multiple_of(4) {
            self.bin.push(0);
        }
        let offset = self.bin.len();
        self.bin.extend(values.iter().flat_map(|v| v.to_le_bytes()));
        self.views
            .push(json!({"buffer": 0, "byteOffset": offset, "byteLength": values.len() * 4}));
        let kind = ["SCALAR", "VEC2", "VEC3", "VEC4"][width - 1];
        let mut a = json!({"bufferView": self.views.len() - 1, "componentType": 5126, "count": values.len() / width, "type": kind});
        if width == 1 {
            let (lo, hi) = values
                .iter()
                .fold((f32::MAX, f32::MIN), |(l, h), v| (l.min(*v), h.max(*v)));
            a["min"] = json!([lo]);
            a["max"] = json!([hi]);
        }
        self.accessors.push(a);
        self.accessors.len() - 1
    }
}

/// The GLB of `e`: its file with the take as one more animation.
///
/// # Errors
/// [`AssetError::Export`] for a file that is not a GLB, poses that do not fit the skeleton,
/// or a take that moves a node the file places by a `matrix` (glTF animates TRS only).
pub fn export_glb_animation(e: &GlbAnimationExport<'_>) -> Result<Vec<u8>, AssetError> {
    let (mut doc, bin) = chunks(e.glb)?;
    let sk = &e.asset.skeleton;
    let n = sk.joint_count();
    if e.frames.is_empty() || e.frames.iter().any(|p| p.len() != n) {
        return Err(bad(format!("the take needs frames of {n} transforms")));
    }
    let mut b = Builder {
        bin,
        views: Vec::new(),
        accessors: Vec::new(),
    };
    let times: Vec<f32> = (0..e.frames.len())
        .map(|f| (f as f64 * e.frame_time) as f32)
        .collect();
    let input = b.floats(&times, 1);
    let nodes = doc["nodes"].as_array().cloned().unwrap_or_default();
    let (mut samplers, mut channels) = (Vec::new(), Vec::new());
    let rest = sk.rest_pose();
    for (j, node) in e.asset.source_index.iter().copied().enumerate().take(n) {
        for path in Path::ALL {
            if !e.frames.iter().any(|p| path.of(&p[j]) != path.of(&rest[j])) {
                continue;
            }
            if nodes.get(node).is_some_and(|v| v.get("matrix").is_some()) {
                return Err(bad(format!(
                    "node {node} ({}) is placed by a matrix and cannot be animated",
                    sk.names()[j]
                )));
            }
            let values: Vec<f32> = e.frames.iter().flat_map(|p| path.of(&p[j])).collect();
            let output = b.floats(&values, path.of(&rest[j]).len());
            samplers.push(json!({"input": input, "output": output, "interpolation": "LINEAR"}));
            channels.push(json!({"sampler": samplers.len() - 1, "target": {"node": node, "path": path.name()}}));
        }
    }
    // Renumber the new views and accessors after the file's own.
    let (view0, acc0) = (array_len(&doc, "bufferViews"), array_len(&doc, "accessors"));
    for a in &mut b.accessors {
        a["bufferView"] = json!(view0 + a["bufferView"].as_u64().unwrap_or(0) as usize);
    }
    for s in &mut samplers {
        for key in ["input", "output"] {
            s[key] = json!(acc0 + s[key].as_u64().unwrap_or(0) as usize);
        }
    }
    append(&mut doc, "bufferViews", b.views);
    append(&mut doc, "accessors", b.accessors);
    append(
        &mut doc,
        "animations",
        vec![json!({"name": e.name, "samplers": samplers, "channels": channels})],
    );
    let mut bin = b.bin;
    while !bin.len().is_multiple_of(4) {
        bin.push(0);
    }
    match doc["buffers"].as_array_mut().and_then(|b| b.first_mut()) {
        Some(b) => b["byteLength"] = json!(bin.len()),
        None => doc["buffers"] = json!([{"byteLength": bin.len()}]),
    }
    Ok(glb_bytes(&doc, &bin))
}

fn array_len(doc: &Value, key: &str) -> usize {
    doc.get(key).and_then(Value::as_array).map_or(0, Vec::len)
}

fn append(doc: &mut Value, key: &str, items: Vec<Value>) {
    match doc.get_mut(key).and_then(Value::as_array_mut) {
        Some(a) => a.extend(items),
        None => doc[key] = Value::Array(items),
    }
}

/// A GLB from its JSON and binary chunk (each padded to 4 bytes: JSON with spaces).
fn glb_bytes(doc: &Value, bin: &[u8]) -> Vec<u8> {
    let mut text = serde_json::to_vec(doc).unwrap_or_default();
    while !text.len().is_multiple_of(4) {
        text.push(b' ');
    }
    let total = 12 + 8 + text.len() + 8 + bin.len();
    let mut out = Vec::with_capacity(total);
    for v in [MAGIC, 2, total as u32, text.len() as u32, JSON_CHUNK] {
        out.extend(v.to_le_bytes());
    }
    out.extend(&text);
    for v in [bin.len() as u32, BIN_CHUNK] {
        out.extend(v.to_le_bytes());
    }
    out.extend(bin);
    out
}
