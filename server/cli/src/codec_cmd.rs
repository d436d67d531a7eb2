//! `rigstream codec …`: encode a clip into a stream file, decode one to JSON, and measure
//! the codec on a clip.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use clap::{Args, Subcommand};
use rigstream_anim::Transform;
use rigstream_assets::{Asset, Limits, import_file};
use rigstream_codec::baseline::{pack_plain, pack_plain_into};
use rigstream_codec::encoder_batch::BATCH;
use rigstream_codec::{
    DecodedPose, Decoder, Encoder, EncoderBatch, ErrorStats, FrameKind, Layout, PoseRef, Profile,
    StreamFile, channels_from_clip, encode_poses, sample_at_rate,
};
use serde_json::{Value, json};

use crate::asset_cmd::emit;

/// Largest stream file `codec decode` reads.
const MAX_STREAM_FILE_BYTES: u64 = 256 << 20;

/// `rigstream codec` subcommands.
#[derive(Debug, Subcommand)]
pub enum CodecCommand {
    /// Sample a clip at a fixed rate and write a stream file (.rgst).
    Encode(EncodeArgs),
    /// Decode a stream file.
    Decode(DecodeArgs),
    /// Measure size, error and speed of a profile on a clip.
    Bench(BenchArgs),
}

/// The clip to sample.
#[derive(Debug, Args)]
pub struct Source {
    /// A .bvh, .glb or .gltf file.
    file: PathBuf,
    /// Clip name or index (default: the first).
    #[arg(long)]
    clip: Option<String>,
    /// Metres per file unit (BVH only).
    #[arg(long, default_value_t = 1.0)]
    unit_scale: f32,
    /// Sample rate in Hz.
    #[arg(long)]
    hz: f32,
    /// `exact` (≤ 0.1 mm), `preview` (≤ 1 mm) or `raw` (f32).
    #[arg(long, value_parser = parse_profile)]
    profile: Profile,
}

/// Arguments of `codec encode`.
#[derive(Debug, Args)]
pub struct EncodeArgs {
    #[command(flatten)]
    source: Source,
    /// Where to write the stream.
    #[arg(long)]
    out: PathBuf,
}

/// Arguments of `codec decode`.
#[derive(Debug, Args)]
pub struct DecodeArgs {
    /// A stream file written by `codec encode`.
    stream: PathBuf,
    /// Print the decoded stream as JSON (`rigstream.stream/1`).
    #[arg(long)]
    json: bool,
}

/// Arguments of `codec bench`.
#[derive(Debug, Args)]
pub struct BenchArgs {
    #[command(flatten)]
    source: Source,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
    /// Skip the timing runs (encode, batched encode, decode, baseline): sizes and errors
    /// only, in a fraction of the time, for tuning the encoder. The times are `null`.
    #[arg(long)]
    no_timing: bool,
}

fn parse_profile(s: &str) -> Result<Profile, String> {
    Profile::from_name(s).ok_or_else(|| format!("unknown profile `{s}`: use exact, preview or raw"))
}

/// Runs a codec subcommand.
pub fn run(cmd: CodecCommand) -> Result<(), Box<dyn std::error::Error>> {
    match cmd {
        CodecCommand::Encode(a) => {
            let (_, stream) = encode_source(&a.source)?;
            std::fs::write(&a.out, stream.write())
                .map_err(|e| format!("{}: {e}", a.out.display()))?;
        }
        CodecCommand::Decode(a) => {
            let len = std::fs::metadata(&a.stream)
                .map_err(|e| format!("{}: {e}", a.stream.display()))?
                .len();
            if len > MAX_STREAM_FILE_BYTES {
                return Err(format!(
                    "{}: {len} bytes is over the {MAX_STREAM_FILE_BYTES}-byte limit",
                    a.stream.display()
                )
                .into());
            }
            let bytes =
                std::fs::read(&a.stream).map_err(|e| format!("{}: {e}", a.stream.display()))?;
            let stream =
                StreamFile::read(&bytes).map_err(|e| format!("{}: {e}", a.stream.display()))?;
            let frames = stream
                .decode_all()
                .map_err(|e| format!("{}: {e}", a.stream.display()))?;
            if a.json {
                emit(&serde_json::to_string(&stream_json(&stream, &frames))?);
            } else {
                emit(&format!(
                    "{}: {} profile, {} Hz, {} joints, {} frames, {} bytes",
                    a.stream.display(),
                    stream.layout.profile.name(),
                    stream.hz,
                    stream.joint_names.len(),
                    frames.len(),
                    bytes.len()
                ));
            }
        }
        CodecCommand::Bench(a) => {
            let report = bench(&a.source, !a.no_timing)?;
            if a.json {
                emit(&serde_json::to_string(&report)?);
            } else {
                emit(&bench_text(&report));
            }
        }
    }
    Ok(())
}

type Poses = Vec<(Vec<Transform>, Vec<f32>)>;

fn load(src: &Source) -> Result<(Asset, usize), Box<dyn std::error::Error>> {
    let asset = import_file(&src.file, src.unit_scale, &Limits::default())?;
    let clip = match &src.clip {
        Some(key) => asset.find_clip(key).ok_or_else(|| {
            let names: Vec<&str> = asset.clips.iter().map(|c| c.name.as_str()).collect();
            format!(
                "{}: no clip `{key}`; clips are {names:?} (or an index)",
                asset.name
            )
        })?,
        None if asset.clips.is_empty() => {
            return Err(format!("{}: the file has no animation clip", asset.name).into());
        }
        None => 0,
    };
    Ok((asset, clip))
}

fn morph_names(asset: &Asset) -> Vec<String> {
    let n = asset.skeleton.morph_weight_count();
    let names: Vec<String> = asset.morph_target_names.iter().flatten().cloned().collect();
    if names.len() == n {
        names
    } else {
        (0..n).map(|i| format!("weight{i}")).collect()
    }
}

fn encode_source(src: &Source) -> Result<(Poses, StreamFile), Box<dyn std::error::Error>> {
    encode_source_with(src).map(|(p, s, _)| (p, s))
}

/// Also returns the number of real joints (BVH End Sites are not joints: they carry no
/// channel and exist only to give the last bone a length).
fn encode_source_with(
    src: &Source,
) -> Result<(Poses, StreamFile, usize), Box<dyn std::error::Error>> {
    let (asset, clip) = load(src)?;
    let real_joints = asset.end_site.iter().filter(|e| !**e).count();
    let clip = &asset.clips[clip];
    let poses = sample_at_rate(&asset.skeleton, clip, src.hz)?;
    let channels = channels_from_clip(&asset.skeleton, clip);
    let stream = encode_poses(
        &asset.skeleton,
        &channels,
        &poses,
        src.hz,
        src.profile,
        morph_names(&asset),
    )?;
    Ok((poses, stream, real_joints))
}

fn stream_json(stream: &StreamFile, frames: &[(u64, DecodedPose)]) -> Value {
    let parents: Vec<i64> = stream.layout.nodes[1..]
        .iter()
        .map(|n| i64::from(n.parent) - 1)
        .collect();
    let frames: Vec<Value> = frames
        .iter()
        .map(|(tick, p)| {
            let local: Vec<Vec<f32>> = p
                .local
                .iter()
                .map(|t| {
                    let (tr, r, s) = (t.translation, t.rotation, t.scale);
                    vec![tr.x, tr.y, tr.z, r.x, r.y, r.z, r.w, s.x, s.y, s.z]
                })
                .collect();
            json!({"tick": tick, "local": local, "morph": p.morph})
        })
        .collect();
    json!({
        "format": "rigstream.stream/1",
        "profile": stream.layout.profile.name(),
        "hz": stream.hz,
        "joints": stream.joint_names,
        "parents": parents,
        "morph_names": stream.morph_names,
        "frames": frames,
    })
}

/// Best mean over repeated runs of `f` (at least 3 runs and 0.3 s).
/// Best mean time per call of `f` (which makes `calls` calls) over repeated runs, or `None`
/// when `timing` is off.
fn time_per_call(timing: bool, calls: usize, mut f: impl FnMut()) -> Option<f64> {
    if !timing {
        return None;
    }
    let mut best = f64::INFINITY;
    let start = Instant::now();
    let mut runs = 0;
    while runs < 3 || start.elapsed().as_secs_f64() < 0.3 {
        let t = Instant::now();
        f();
        best = best.min(t.elapsed().as_secs_f64() * 1e9 / calls as f64);
        runs += 1;
    }
    Some(best)
}

fn bench(src: &Source, timing: bool) -> Result<Value, Box<dyn std::error::Error>> {
    let (poses, stream, real_joints) = encode_source_with(src)?;
    let layout: Arc<Layout> = stream.layout.clone();
    let joints = real_joints.max(1) as f64;
    let frames = stream.frames.len();
    let (mut key_bytes, mut delta_bytes, mut deltas) = (0usize, 0usize, 0usize);
    for (_, f) in &stream.frames {
        if rigstream_codec::frame_kind(f) == Some(FrameKind::Delta) {
            delta_bytes += f.len();
            deltas += 1;
        } else {
            key_bytes += f.len();
        }
    }
    let total: usize = stream.frames.iter().map(|(_, f)| f.len()).sum();
    let decoded = stream.decode_all()?;
    let parents = layout_parents(&layout);
    let mut stats = ErrorStats::new();
    for ((orig, _), (_, dec)) in poses.iter().zip(&decoded) {
        stats.add(
            &parents,
            (&Transform::IDENTITY, &dec.world),
            (orig, &dec.local),
        );
    }
    let err = stats.summary();
    // Mid-stream keyframe size (what a joining subscriber gets).
    let mut enc = Encoder::new(layout.clone());
    let mut sink = Vec::new();
    let half = frames / 2;
    for (tick, (local, morph)) in poses.iter().enumerate().take(half + 1) {
        sink.clear();
        enc.encode(tick as u64, &pose_ref(local, morph), &mut sink)?;
    }
    let mut mid_key = Vec::new();
    enc.keyframe(&mut mid_key)?;
    let mut counter = Encoder::new(layout.clone());
    for (tick, (local, morph)) in poses.iter().enumerate() {
        sink.clear();
        counter.encode(tick as u64, &pose_ref(local, morph), &mut sink)?;
    }
    let refined = counter.refinements();
    // Encode timing: the whole stream per run.
    let mut buf = Vec::with_capacity(1 << 16);
    let encode_ns = time_per_call(timing, frames, || {
        let mut enc = Encoder::new(layout.clone());
        for (tick, (local, morph)) in poses.iter().enumerate() {
            buf.clear();
            let _ = enc.encode(tick as u64, &pose_ref(local, morph), &mut buf);
        }
    });
    // Sixteen characters on the take at once, one per vector lane (`EncoderBatch`): lane l
    // starts l/64 of the take in and every lane plays the same number of frames.
    let offset = |l: usize| l * frames / 64;
    let span = frames - offset(BATCH - 1);
    let mut outs: [Vec<u8>; BATCH] = std::array::from_fn(|_| Vec::with_capacity(1 << 12));
    let batch_ns = time_per_call(timing, span * BATCH, || {
        let mut batch = EncoderBatch::new(layout.clone());
        for t in 0..span {
            let refs: [PoseRef<'_>; BATCH] = std::array::from_fn(|l| {
                let (local, morph) = &poses[offset(l) + t];
                pose_ref(local, morph)
            });
            for o in &mut outs {
                o.clear();
            }
            let _ = batch.encode(t as u64, &refs, &mut outs);
        }
    });
    let mut out_pose = DecodedPose::new(&layout);
    let decode_ns = time_per_call(timing, frames, || {
        let mut dec = Decoder::new(layout.clone());
        for (tick, f) in &stream.frames {
            let _ = dec.decode(*tick, f);
            let _ = dec.pose(&mut out_pose);
        }
    });
    // Baseline: plain 12-bit smallest-three, same poses, same run.
    let mut base_stats = ErrorStats::new();
    let mut base_bytes = 0usize;
    let mut packed = Vec::new();
    for (orig, _) in &poses {
        packed.clear();
        let dec = pack_plain(&layout, orig, &mut packed);
        base_bytes += packed.len();
        base_stats.add(
            &parents,
            (&Transform::IDENTITY, &Transform::IDENTITY),
            (orig, &dec),
        );
    }
    let base_err = base_stats.summary();
    let mut unpacked = poses.first().map(|p| p.0.clone()).unwrap_or_default();
    let base_ns = time_per_call(timing, frames, || {
        for (orig, _) in &poses {
            packed.clear();
            pack_plain_into(&layout, orig, &mut packed, &mut unpacked);
            std::hint::black_box((&packed, &unpacked));
        }
    });
    let per_joint = |bytes: usize, count: usize| bytes as f64 / (joints * count.max(1) as f64);
    Ok(json!({
        "format": "rigstream.codec-bench/1",
        "file": src.file.display().to_string(),
        "profile": src.profile.name(),
        "hz": src.hz,
        "joints": real_joints,
        "nodes": layout.joint_count(),
        "frames": frames,
        "refined_joint_frames": refined,
        "bytes_per_joint": {
            "keyframe_first": per_joint(key_bytes, frames - deltas),
            "keyframe_mid": per_joint(mid_key.len(), 1),
            "delta": per_joint(delta_bytes, deltas),
            "average": per_joint(total, frames),
        },
        "error_m": {"max": err.max_m, "p99": err.p99_m, "root_max": err.root_max_m, "bound": layout.bound_m},
        "encode_ns_per_character": encode_ns,
        "encode_batch16_ns_per_character": batch_ns,
        "decode_ns_per_character": decode_ns,
        "baseline_12bit": {
            "bytes_per_joint": per_joint(base_bytes, frames),
            "error_m": {"max": base_err.max_m, "p99": base_err.p99_m},
            "encode_ns_per_character": base_ns,
        },
    }))
}

fn pose_ref<'a>(local: &'a [Transform], morph: &'a [f32]) -> PoseRef<'a> {
    PoseRef {
        world: Transform::IDENTITY,
        local,
        morph,
        physics: 0.0,
    }
}

fn layout_parents(layout: &Layout) -> Vec<u16> {
    layout.nodes[1..]
        .iter()
        .map(|n| {
            if n.parent == 0 {
                rigstream_anim::NO_PARENT
            } else {
                n.parent - 1
            }
        })
        .collect()
}

fn bench_text(r: &Value) -> String {
    let b = &r["bytes_per_joint"];
    let e = &r["error_m"];
    let base = &r["baseline_12bit"];
    format!(
        "{file} @ {hz} Hz, {profile}: {joints} joints × {frames} frames\n  \
         bytes/joint/frame: average {avg:.3}, delta {delta:.3}, first keyframe {key:.3}, mid-stream keyframe {mid:.3}\n  \
         error: max {max:.3e} m, p99 {p99:.3e} m, root {root:.3e} m (bound {bound:.1e} m); {refined} joint-frames refined\n  \
         {times}\n  \
         baseline 12-bit smallest-three: {bb:.3} bytes/joint, max {bmax:.3e} m, p99 {bp99:.3e} m{benc}",
        file = r["file"].as_str().unwrap_or(""),
        hz = r["hz"],
        profile = r["profile"].as_str().unwrap_or(""),
        joints = r["joints"],
        frames = r["frames"],
        avg = b["average"].as_f64().unwrap_or(0.0),
        delta = b["delta"].as_f64().unwrap_or(0.0),
        key = b["keyframe_first"].as_f64().unwrap_or(0.0),
        mid = b["keyframe_mid"].as_f64().unwrap_or(0.0),
        max = e["max"].as_f64().unwrap_or(0.0),
        p99 = e["p99"].as_f64().unwrap_or(0.0),
        root = e["root_max"].as_f64().unwrap_or(0.0),
        bound = e["bound"].as_f64().unwrap_or(0.0),
        refined = r["refined_joint_frames"],
        times = match (
            r["encode_ns_per_character"].as_f64(),
            r["encode_batch16_ns_per_character"].as_f64(),
            r["decode_ns_per_character"].as_f64(),
        ) {
            (Some(enc), Some(batch), Some(dec)) => format!(
                "encode {enc:.0} ns/character ({batch:.0} in batches of 16), decode {dec:.0} ns/character"
            ),
            _ => "not timed (--no-timing)".to_string(),
        },
        bb = base["bytes_per_joint"].as_f64().unwrap_or(0.0),
        bmax = base["error_m"]["max"].as_f64().unwrap_or(0.0),
        bp99 = base["error_m"]["p99"].as_f64().unwrap_or(0.0),
        benc = base["encode_ns_per_character"]
            .as_f64()
            .map(|t| format!(", encode {t:.0} ns/character"))
            .unwrap_or_default(),
    )
}
