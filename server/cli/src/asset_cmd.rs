//! `rigstream asset inspect|pose`: the asset debugger. Output formats are documented in
//! `docs/cli-json.md` (`rigstream.inspect/1`, `rigstream.pose/1`).

use std::path::PathBuf;

use clap::{Args, Subcommand, ValueEnum};
use rigstream_anim::glam::Affine3A;
use rigstream_anim::{Clip, ClipMemory, MeshPrimitive, NO_PARENT, SkinningMethod};
use rigstream_assets::{Asset, AssetFormat, Limits, evaluate, import_file};
use serde_json::{Value, json};

/// Asset subcommands.
#[derive(Debug, Subcommand)]
pub enum AssetCommand {
    /// Skins, joints, meshes, morph targets and clips of a file.
    Inspect(InspectArgs),
    /// Joint matrices and deformed vertices at one time of one clip.
    Pose(PoseArgs),
}

/// Arguments of `asset inspect`.
#[derive(Debug, Args)]
pub struct InspectArgs {
    /// A .glb, .gltf or .bvh file.
    file: PathBuf,
    /// Metres per file unit (BVH only).
    #[arg(long, default_value_t = 1.0)]
    unit_scale: f32,
    /// Print JSON (`rigstream.inspect/1`).
    #[arg(long)]
    json: bool,
}

/// Skinning method names on the command line.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum Skinning {
    /// Linear blend skinning.
    Lbs,
    /// Dual quaternion skinning.
    Dqs,
    /// One joint per vertex.
    Rigid,
}

/// Arguments of `asset pose`.
#[derive(Debug, Args)]
pub struct PoseArgs {
    /// A .glb, .gltf or .bvh file.
    file: PathBuf,
    /// Clip name or index (default: the first clip; rest pose if there is none).
    #[arg(long)]
    clip: Option<String>,
    /// Time in seconds, clamped to the clip.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    time: f32,
    /// Skinning method.
    #[arg(long, value_enum, default_value_t = Skinning::Lbs)]
    skinning: Skinning,
    /// Metres per file unit (BVH only).
    #[arg(long, default_value_t = 1.0)]
    unit_scale: f32,
    /// Print JSON (`rigstream.pose/1`).
    #[arg(long)]
    json: bool,
}

/// Runs an asset subcommand.
pub fn run(cmd: AssetCommand) -> Result<(), Box<dyn std::error::Error>> {
    match cmd {
        AssetCommand::Inspect(a) => {
            let asset = import_file(&a.file, a.unit_scale, &Limits::default())?;
            let v = inspect_json(&asset);
            if a.json {
                emit(&serde_json::to_string(&v)?);
            } else {
                print_summary(&asset);
            }
        }
        AssetCommand::Pose(a) => {
            let asset = import_file(&a.file, a.unit_scale, &Limits::default())?;
            let clip = match &a.clip {
                Some(key) => Some(asset.find_clip(key).ok_or_else(|| {
                    let names: Vec<&str> = asset.clips.iter().map(|c| c.name.as_str()).collect();
                    format!(
                        "{}: no clip `{key}`; clips are {names:?} (or an index)",
                        asset.name
                    )
                })?),
                None => (!asset.clips.is_empty()).then_some(0),
            };
            let method = match a.skinning {
                Skinning::Lbs => SkinningMethod::Linear,
                Skinning::Dqs => SkinningMethod::DualQuaternion,
                Skinning::Rigid => SkinningMethod::Rigid,
            };
            let pose = evaluate(&asset, clip, a.time, method)
                .map_err(|e| format!("{}: {e}", asset.name))?;
            let v = pose_json(&asset, clip, &pose, a.skinning);
            if a.json {
                emit(&serde_json::to_string(&v)?);
            } else {
                emit(&format!(
                    "{}: clip {:?} at {} s: {} joints, {} mesh instances (use --json for data)",
                    asset.name,
                    clip.map(|c| &asset.clips[c].name),
                    pose.time,
                    v["joints"].as_array().map_or(0, Vec::len),
                    pose.meshes.len()
                ));
            }
        }
    }
    Ok(())
}

fn kind(asset: &Asset) -> &'static str {
    match asset.format {
        AssetFormat::Gltf => "gltf",
        AssetFormat::Bvh => "bvh",
    }
}

fn parent_source(asset: &Asset, joint: usize) -> i64 {
    match asset.skeleton.parents()[joint] {
        NO_PARENT => -1,
        p => asset.source_index[p as usize] as i64,
    }
}

/// The `rigstream.inspect/1` document: joints, skins, meshes and clips.
fn inspect_json(asset: &Asset) -> Value {
    json!({
        "format": "rigstream.inspect/1",
        "file": asset.name,
        "kind": kind(asset),
        "unit_scale": asset.unit_scale,
        "joints": joints_json(asset),
        "skins": skins_json(asset),
        "meshes": meshes_json(asset),
        "clips": clips_json(asset),
        "clip_memory": clip_memory_json(asset),
    })
}

/// The asset's clip memory, summed over its clips (see `clips_json`'s `memory`): what a
/// server holds for the asset before any batch plays a clip, and at most once batches do.
fn clip_memory_json(asset: &Asset) -> Value {
    let m: Vec<ClipMemory> = asset.clips.iter().map(Clip::memory).collect();
    let sum = |f: fn(&ClipMemory) -> usize| m.iter().map(f).sum::<usize>();
    json!({
        "tracks": sum(|c| c.tracks),
        "dense": sum(|c| c.dense),
        "joint_major": sum(|c| c.joint_major),
        "resident": sum(ClipMemory::resident),
        "with_every_clip_batched": sum(|c| c.tracks + c.dense + c.joint_major),
    })
}

/// Every joint: its source node, name, parent node and whether it is a BVH End Site.
fn joints_json(asset: &Asset) -> Vec<Value> {
    let sk = &asset.skeleton;
    (0..sk.joint_count())
        .map(|j| {
            json!({
                "node": asset.source_index[j],
                "name": sk.names()[j],
                "parent": parent_source(asset, j),
                "end_site": asset.end_site[j],
            })
        })
        .collect()
}

/// Every skin and the nodes of its joints.
fn skins_json(asset: &Asset) -> Vec<Value> {
    let sk = &asset.skeleton;
    asset
        .skins
        .iter()
        .map(|s| {
            json!({
                "name": s.name,
                "joints": s.joints.iter().map(|&j| json!({
                    "node": asset.source_index[j as usize],
                    "name": sk.names()[j as usize],
                })).collect::<Vec<_>>(),
            })
        })
        .collect()
}

/// Every mesh primitive: sizes, glTF attributes, influences, skin and morph targets.
fn meshes_json(asset: &Asset) -> Vec<Value> {
    asset
        .meshes
        .iter()
        .map(|m| {
            let p = &m.primitive;
            let names = m
                .morph_slot
                .and_then(|s| asset.morph_target_names.get(s).cloned())
                .unwrap_or_default();
            json!({
                "node": asset.source_index[m.joint as usize],
                "mesh": m.mesh_index,
                "name": m.mesh_name,
                "primitive": m.primitive_index,
                "vertices": p.vertex_count(),
                "triangles": p.indices.as_ref().map_or(p.vertex_count() / 3, |i| i.len() / 3),
                "attributes": attributes(p),
                "influences_per_vertex": p.influences.as_ref().map(|i| i.per_vertex()),
                "skin": m.skin,
                "morph_targets": names,
            })
        })
        .collect()
}

/// The glTF attributes a primitive carries.
fn attributes(p: &MeshPrimitive) -> Vec<&'static str> {
    let mut attrs = vec!["POSITION"];
    if p.normals.is_some() {
        attrs.push("NORMAL");
    }
    if p.tangents.is_some() {
        attrs.push("TANGENT");
    }
    if p.uvs.is_some() {
        attrs.push("TEXCOORD_0");
    }
    if let Some(inf) = &p.influences {
        attrs.extend(["JOINTS_0", "WEIGHTS_0"]);
        if inf.per_vertex() == 8 {
            attrs.extend(["JOINTS_1", "WEIGHTS_1"]);
        }
    }
    attrs
}

/// Every clip: duration and channel counts.
fn clips_json(asset: &Asset) -> Vec<Value> {
    asset
        .clips
        .iter()
        .map(|c| {
            json!({
                "name": c.name,
                "duration": c.duration(),
                "channels": {
                    "translation": c.translations().len(),
                    "rotation": c.rotations().len(),
                    "scale": c.scales().len(),
                    "weights": c.morph_weights().len(),
                },
                "memory": memory_json(&c.memory()),
            })
        })
        .collect()
}

/// One clip's key bytes: tracks, dense keys and the joint-major copy batches build.
fn memory_json(m: &ClipMemory) -> Value {
    json!({
        "tracks": m.tracks,
        "dense": m.dense,
        "joint_major": m.joint_major,
        "joint_major_built": m.joint_major_built,
        "resident": m.resident(),
    })
}

fn matrix(m: &Affine3A) -> Vec<f32> {
    rigstream_anim::glam::Mat4::from(*m)
        .to_cols_array()
        .to_vec()
}

fn pose_json(
    asset: &Asset,
    clip: Option<usize>,
    pose: &rigstream_assets::EvaluatedPose,
    skinning: Skinning,
) -> Value {
    let sk = &asset.skeleton;
    let joint_ids: Vec<usize> = match asset.format {
        AssetFormat::Gltf => asset.skin_joints(),
        AssetFormat::Bvh => (0..sk.joint_count()).collect(),
    };
    let joints: Vec<Value> = joint_ids
        .iter()
        .map(|&j| {
            json!({
                "node": asset.source_index[j],
                "name": sk.names()[j],
                "parent": parent_source(asset, j),
                "end_site": asset.end_site[j],
                "world": matrix(&pose.world[j]),
            })
        })
        .collect();
    let meshes: Vec<Value> = pose
        .meshes
        .iter()
        .map(|d| {
            let m = &asset.meshes[d.instance];
            json!({
                "node": asset.source_index[m.joint as usize],
                "mesh": m.mesh_index,
                "name": m.mesh_name,
                "primitive": m.primitive_index,
                "skinned": m.skin.is_some(),
                "positions": d.positions.iter().map(|p| p.to_array()).collect::<Vec<_>>(),
                "normals": d.normals.iter().map(|p| p.to_array()).collect::<Vec<_>>(),
            })
        })
        .collect();
    json!({
        "format": "rigstream.pose/1",
        "file": asset.name,
        "kind": kind(asset),
        "clip": clip.map(|c| asset.clips[c].name.clone()),
        "time": pose.time,
        "skinning": format!("{skinning:?}").to_lowercase(),
        "unit_scale": asset.unit_scale,
        "joints": joints,
        "meshes": meshes,
    })
}

fn print_summary(asset: &Asset) {
    use std::fmt::Write as _;
    let sk = &asset.skeleton;
    let mut o = String::new();
    let _ = writeln!(
        o,
        "{} ({}): {} joints, {} skins",
        asset.name,
        kind(asset),
        sk.joint_count(),
        asset.skins.len()
    );
    for (i, s) in asset.skins.iter().enumerate() {
        let _ = writeln!(o, "  skin {i} {:?}: {} joints", s.name, s.joints.len());
    }
    for m in &asset.meshes {
        let _ = writeln!(
            o,
            "  mesh {} {:?} primitive {}: {} vertices{}{}",
            m.mesh_index,
            m.mesh_name,
            m.primitive_index,
            m.primitive.vertex_count(),
            if m.skin.is_some() { ", skinned" } else { "" },
            if m.primitive.morph_targets.is_empty() {
                String::new()
            } else {
                format!(", {} morph targets", m.primitive.morph_targets.len())
            }
        );
    }
    for c in &asset.clips {
        let _ = writeln!(
            o,
            "  clip {:?}: {:.4} s, {} tracks",
            c.name,
            c.duration(),
            c.track_count()
        );
    }
    emit(o.trim_end());
}

/// Writes a line to stdout; a closed pipe (`| head`) is not an error worth a panic.
pub(crate) fn emit(line: &str) {
    use std::io::Write as _;
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{line}");
}
