//! `rigstream codec …`: encode a clip into a stream file, decode one to JSON, and measure
//! the codec on a clip.

use std::path::PathBuf;

use clap::{Args, Subcommand};
use rigstream_assets::{Asset, Limits, import_file};
use rigstream_codec::{
    DecodedPose, Profile, SampledPoses, StreamFile, channels_from_clip, encode_poses,
    sample_at_rate,
};
use serde_json::{Value, json};

use crate::asset_cmd::emit;
use crate::codec_bench::bench;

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
    pub(crate) file: PathBuf,
    /// Clip name or index (default: the first).
    #[arg(long)]
    clip: Option<String>,
    /// Metres per file unit (BVH only).
    #[arg(long, default_value_t = 1.0)]
    unit_scale: f32,
    /// Sample rate in Hz.
    #[arg(long)]
    pub(crate) hz: f32,
    /// `exact` (≤ 0.1 mm), `preview` (≤ 1 mm), `crowd` (≤ 1 mm, cheap to encode) or `raw`
    /// (f32). Required by `encode`; `bench` without it measures exact, preview and crowd.
    #[arg(long, value_parser = parse_profile)]
    pub(crate) profile: Option<Profile>,
}

impl Source {
    /// The profile `encode` and `decode` need.
    fn profile(&self) -> Result<Profile, Box<dyn std::error::Error>> {
        self.profile
            .ok_or_else(|| "--profile is required: exact, preview, crowd or raw".into())
    }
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
    Profile::from_name(s)
        .ok_or_else(|| format!("unknown profile `{s}`: use exact, preview, crowd or raw"))
}

/// Runs a codec subcommand.
pub fn run(cmd: CodecCommand) -> Result<(), Box<dyn std::error::Error>> {
    match cmd {
        CodecCommand::Encode(a) => {
            let (_, stream) = encode_source(&a.source, a.source.profile()?)?;
            let bytes = stream.write();
            std::fs::write(&a.out, &bytes).map_err(|e| format!("{}: {e}", a.out.display()))?;
            emit(&encode_summary(&a.out, &stream, bytes.len()));
        }
        CodecCommand::Decode(a) => decode(&a)?,
        CodecCommand::Bench(a) => {
            // One profile: its report; none: exact, preview and crowd in one run (the
            // baseline measured beside each).
            let profiles = match a.source.profile {
                Some(p) => vec![p],
                None => vec![Profile::Exact, Profile::Preview, Profile::Crowd],
            };
            let mut reports = Vec::new();
            for p in &profiles {
                reports.push(bench(&a.source, *p, !a.no_timing)?);
            }
            if a.json {
                let out = match reports.as_slice() {
                    [one] => one.clone(),
                    _ => json!({"format": "rigstream.codec-bench-set/1", "reports": reports}),
                };
                emit(&serde_json::to_string(&out)?);
            } else {
                let text: Vec<String> = reports.iter().map(bench_text).collect();
                emit(&format!(
                    "{}\n  (joints exclude BVH End Sites, the leaves the importer adds)",
                    text.join("\n")
                ));
            }
        }
    }
    Ok(())
}

/// The one line `codec encode` prints: what it wrote and how large the frames are.
fn encode_summary(out: &std::path::Path, stream: &StreamFile, file_bytes: usize) -> String {
    let frame_bytes: usize = stream.frames.iter().map(|(_, f)| f.len()).sum();
    let joint_frames = (stream.frames.len() * stream.joint_names.len()).max(1);
    format!(
        "wrote {}: {} frames of {} joints at {} Hz, {file_bytes} bytes ({:.3} frame bytes per joint-frame)",
        out.display(),
        stream.frames.len(),
        stream.joint_names.len(),
        stream.hz,
        frame_bytes as f64 / joint_frames as f64
    )
}

/// `codec decode`: a stream file read (within the size limit), decoded, printed as JSON or
/// summarised.
fn decode(a: &DecodeArgs) -> Result<(), Box<dyn std::error::Error>> {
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
    let bytes = std::fs::read(&a.stream).map_err(|e| format!("{}: {e}", a.stream.display()))?;
    let stream = StreamFile::read(&bytes).map_err(|e| format!("{}: {e}", a.stream.display()))?;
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
    Ok(())
}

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

fn encode_source(
    src: &Source,
    profile: Profile,
) -> Result<(SampledPoses, StreamFile), Box<dyn std::error::Error>> {
    encode_source_with(src, profile).map(|(p, s, _)| (p, s))
}

/// Also returns the number of real joints (BVH End Sites are not joints: they carry no
/// channel and exist only to give the last bone a length).
pub(crate) fn encode_source_with(
    src: &Source,
    profile: Profile,
) -> Result<(SampledPoses, StreamFile, usize), Box<dyn std::error::Error>> {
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
        profile,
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
        times = per_joint_times(r),
        bb = base["bytes_per_joint"].as_f64().unwrap_or(0.0),
        bmax = base["error_m"]["max"].as_f64().unwrap_or(0.0),
        bp99 = base["error_m"]["p99"].as_f64().unwrap_or(0.0),
        benc = base["encode_ns_per_character"]
            .as_f64()
            .map(|t| format!(", encode {t:.0} ns/character"))
            .unwrap_or_default(),
    )
}

/// The times line of `bench_text`: per joint-frame, encode one at a time and batched, decode
/// in the three languages, the batched encode against the 12-bit packing of the same run.
fn per_joint_times(r: &Value) -> String {
    let t = &r["ns_per_joint_frame"];
    let f = |v: &Value| v.as_f64().map_or("—".to_string(), |x| format!("{x:.1}"));
    if t["encode"].is_null() {
        return "not timed (--no-timing)".to_string();
    }
    format!(
        "ns/joint-frame: encode {} one at a time, {} batched (16 lanes; {:.2}× the 12-bit packing's {}); decode Rust {}, Python {}, TypeScript {}{}",
        f(&t["encode"]),
        f(&t["encode_batched"]),
        t["encode_batched"].as_f64().unwrap_or(0.0) / t["baseline_encode"].as_f64().unwrap_or(1.0),
        f(&t["baseline_encode"]),
        f(&t["decode_rust"]),
        f(&t["decode_python"]),
        f(&t["decode_typescript"]),
        r["client_decoders_note"]
            .as_str()
            .map(|n| format!(" ({n})"))
            .unwrap_or_default(),
    )
}
