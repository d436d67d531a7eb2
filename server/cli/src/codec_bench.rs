//! `rigstream codec bench`: the size, error and speed of a profile on a clip, beside the
//! 12-bit smallest-three baseline on the same poses, as a `rigstream.codec-bench/1` report.
//! Each measurement is one stage over [`CodecBench`]; the report is built from
//! [`Figures`].

use std::sync::Arc;
use std::time::Instant;

use rigstream_anim::Transform;
use rigstream_codec::baseline::{pack_plain, pack_plain_into};
use rigstream_codec::encoder_batch::BATCH;
use rigstream_codec::{
    DecodedPose, Decoder, Encoder, EncoderBatch, ErrorStats, ErrorSummary, FrameKind, Layout,
    PoseRef, Profile, SampledPoses, StreamFile,
};
use serde_json::{Value, json};

use crate::codec_cmd::{Source, encode_source_with};

/// Measures `profile` on `src`'s clip; with `timing` off the times are `null`.
pub(crate) fn bench(
    src: &Source,
    profile: Profile,
    timing: bool,
) -> Result<Value, Box<dyn std::error::Error>> {
    let (poses, stream, real_joints) = encode_source_with(src, profile)?;
    let b = CodecBench {
        layout: stream.layout.clone(),
        parents: layout_parents(&stream.layout),
        poses: &poses,
        stream: &stream,
        timing,
    };
    let frames = stream.frames.len();
    let figures = Figures {
        real_joints,
        frames,
        // Bytes by frame kind, the error of the decoded stream, and a keyframe mid-stream
        // (what a joining subscriber gets).
        sizes: b.frame_sizes(),
        error: b.decoded_error()?,
        mid_key_bytes: b.mid_keyframe_bytes()?,
        refined: b.refinements()?,
        // Times per character: one encoder, sixteen on vector lanes, one decoder.
        encode_ns: b.encode_ns(),
        batch_ns: b.batch_ns(),
        decode_ns: b.decode_ns(),
        // The plain 12-bit smallest-three baseline, same poses, same run.
        baseline: b.baseline(),
        // The Python and TypeScript decoders on the stream written to a file.
        clients: if timing {
            client_decode_ns(&stream)
        } else {
            ClientTimes::default()
        },
    };
    Ok(figures.report(src, profile, &b.layout))
}

/// What every measurement reads: the sampled poses and their stream.
struct CodecBench<'a> {
    /// The stream's layout.
    layout: Arc<Layout>,
    /// Each joint's parent among the layout's joints (the error metric's skeleton).
    parents: Vec<u16>,
    /// The poses sampled from the clip, one per frame.
    poses: &'a SampledPoses,
    /// Those poses encoded.
    stream: &'a StreamFile,
    /// Whether to run the timing loops.
    timing: bool,
}

/// Bytes of the stream by frame kind.
struct FrameSizes {
    /// All keyframes together.
    key_bytes: usize,
    /// All delta frames together.
    delta_bytes: usize,
    /// How many delta frames.
    deltas: usize,
    /// Every frame.
    total: usize,
}

/// The 12-bit smallest-three baseline on the same poses.
struct Baseline {
    /// Every packed frame together.
    bytes: usize,
    /// Its error.
    error: ErrorSummary,
    /// Time per character (None: not timed).
    encode_ns: Option<f64>,
}

/// Everything the report says.
struct Figures {
    /// Joints that carry channels (BVH End Sites do not).
    real_joints: usize,
    /// Frames in the stream.
    frames: usize,
    /// Bytes by frame kind.
    sizes: FrameSizes,
    /// The decoded stream's error.
    error: ErrorSummary,
    /// A keyframe written halfway through.
    mid_key_bytes: usize,
    /// Joint-frames the encoder refined to stay within the bound.
    refined: u64,
    /// Encoding time per character.
    encode_ns: Option<f64>,
    /// Encoding time per character, sixteen at once.
    batch_ns: Option<f64>,
    /// Decoding time per character.
    decode_ns: Option<f64>,
    /// The baseline's figures.
    baseline: Baseline,
    /// The client decoders' times.
    clients: ClientTimes,
}

/// Decoding time per frame of the whole stream file in the Python and TypeScript clients
/// (`None` where that decoder could not be run; `note` says why).
#[derive(Default)]
struct ClientTimes {
    python_ns: Option<f64>,
    typescript_ns: Option<f64>,
    note: Option<String>,
}

impl CodecBench<'_> {
    /// Bytes of keyframes and of delta frames.
    fn frame_sizes(&self) -> FrameSizes {
        let mut sizes = FrameSizes {
            key_bytes: 0,
            delta_bytes: 0,
            deltas: 0,
            total: 0,
        };
        for (_, f) in &self.stream.frames {
            if rigstream_codec::frame_kind(f) == Some(FrameKind::Delta) {
                sizes.delta_bytes += f.len();
                sizes.deltas += 1;
            } else {
                sizes.key_bytes += f.len();
            }
            sizes.total += f.len();
        }
        sizes
    }

    /// The virtual-vertex error of the decoded stream against the sampled poses.
    fn decoded_error(&self) -> Result<ErrorSummary, Box<dyn std::error::Error>> {
        let decoded = self.stream.decode_all()?;
        let mut stats = ErrorStats::new();
        for ((orig, _), (_, dec)) in self.poses.iter().zip(&decoded) {
            stats.add(
                &self.parents,
                (&Transform::IDENTITY, &dec.world),
                (orig, &dec.local),
            );
        }
        Ok(stats.summary())
    }

    /// The size of a keyframe written after half the stream has been encoded.
    fn mid_keyframe_bytes(&self) -> Result<usize, Box<dyn std::error::Error>> {
        let mut enc = Encoder::new(self.layout.clone());
        let mut sink = Vec::new();
        let half = self.stream.frames.len() / 2;
        for (tick, (local, morph)) in self.poses.iter().enumerate().take(half + 1) {
            sink.clear();
            enc.encode(tick as u64, &pose_ref(local, morph), &mut sink)?;
        }
        let mut mid_key = Vec::new();
        enc.keyframe(&mut mid_key)?;
        Ok(mid_key.len())
    }

    /// Joint-frames refined over the whole stream.
    fn refinements(&self) -> Result<u64, Box<dyn std::error::Error>> {
        let mut counter = Encoder::new(self.layout.clone());
        let mut sink = Vec::new();
        for (tick, (local, morph)) in self.poses.iter().enumerate() {
            sink.clear();
            counter.encode(tick as u64, &pose_ref(local, morph), &mut sink)?;
        }
        Ok(counter.refinements())
    }

    /// Encoding time per frame: the whole stream per run.
    fn encode_ns(&self) -> Option<f64> {
        let mut buf = Vec::with_capacity(1 << 16);
        time_per_call(self.timing, self.stream.frames.len(), || {
            let mut enc = Encoder::new(self.layout.clone());
            for (tick, (local, morph)) in self.poses.iter().enumerate() {
                buf.clear();
                let _ = enc.encode(tick as u64, &pose_ref(local, morph), &mut buf);
            }
        })
    }

    /// Sixteen characters on the take at once, one per vector lane ([`EncoderBatch`]):
    /// lane l starts l/64 of the take in and every lane plays the same number of frames.
    fn batch_ns(&self) -> Option<f64> {
        let frames = self.stream.frames.len();
        let offset = |l: usize| l * frames / 64;
        let span = frames - offset(BATCH - 1);
        let mut outs: [Vec<u8>; BATCH] = std::array::from_fn(|_| Vec::with_capacity(1 << 12));
        time_per_call(self.timing, span * BATCH, || {
            let mut batch = EncoderBatch::new(self.layout.clone());
            for t in 0..span {
                let refs: [PoseRef<'_>; BATCH] = std::array::from_fn(|l| {
                    let (local, morph) = &self.poses[offset(l) + t];
                    pose_ref(local, morph)
                });
                for o in &mut outs {
                    o.clear();
                }
                let _ = batch.encode(t as u64, &refs, &mut outs);
            }
        })
    }

    /// Decoding time per frame, poses read out.
    fn decode_ns(&self) -> Option<f64> {
        let mut out_pose = DecodedPose::new(&self.layout);
        time_per_call(self.timing, self.stream.frames.len(), || {
            let mut dec = Decoder::new(self.layout.clone());
            for (tick, f) in &self.stream.frames {
                let _ = dec.decode(*tick, f);
                let _ = dec.pose(&mut out_pose);
            }
        })
    }

    /// The baseline's bytes and error, then its time.
    fn baseline(&self) -> Baseline {
        let mut stats = ErrorStats::new();
        let mut bytes = 0usize;
        let mut packed = Vec::new();
        for (orig, _) in self.poses {
            packed.clear();
            let dec = pack_plain(&self.layout, orig, &mut packed);
            bytes += packed.len();
            stats.add(
                &self.parents,
                (&Transform::IDENTITY, &Transform::IDENTITY),
                (orig, &dec),
            );
        }
        let mut unpacked = self.poses.first().map(|p| p.0.clone()).unwrap_or_default();
        let encode_ns = time_per_call(self.timing, self.stream.frames.len(), || {
            for (orig, _) in self.poses {
                packed.clear();
                pack_plain_into(&self.layout, orig, &mut packed, &mut unpacked);
                std::hint::black_box((&packed, &unpacked));
            }
        });
        Baseline {
            bytes,
            error: stats.summary(),
            encode_ns,
        }
    }
}

impl Figures {
    /// The `rigstream.codec-bench/1` report.
    fn report(&self, src: &Source, profile: Profile, layout: &Layout) -> Value {
        let (frames, s) = (self.frames, &self.sizes);
        let joints = self.real_joints.max(1) as f64;
        let per_joint = |bytes: usize, count: usize| bytes as f64 / (joints * count.max(1) as f64);
        let per_jf = |ns: Option<f64>| ns.map(|t| t / joints);
        let (err, base) = (&self.error, &self.baseline);
        json!({
            "format": "rigstream.codec-bench/1",
            "file": src.file.display().to_string(),
            "profile": profile.name(),
            "joints_note": "joints exclude BVH End Sites (leaves the importer adds)",
            "ns_per_joint_frame": {
                "encode": per_jf(self.encode_ns),
                "encode_batched": per_jf(self.batch_ns),
                "decode_rust": per_jf(self.decode_ns),
                "decode_python": per_jf(self.clients.python_ns),
                "decode_typescript": per_jf(self.clients.typescript_ns),
                "baseline_encode": per_jf(base.encode_ns),
            },
            "client_decoders_note": self.clients.note,
            "hz": src.hz,
            "joints": self.real_joints,
            "nodes": layout.joint_count(),
            "frames": frames,
            "refined_joint_frames": self.refined,
            "bytes_per_joint": {
                "keyframe_first": per_joint(s.key_bytes, frames - s.deltas),
                "keyframe_mid": per_joint(self.mid_key_bytes, 1),
                "delta": per_joint(s.delta_bytes, s.deltas),
                "average": per_joint(s.total, frames),
            },
            "error_m": {"max": err.max_m, "p99": err.p99_m, "root_max": err.root_max_m, "bound": layout.bound_m},
            "encode_ns_per_character": self.encode_ns,
            "encode_batch16_ns_per_character": self.batch_ns,
            "decode_ns_per_character": self.decode_ns,
            "baseline_12bit": {
                "bytes_per_joint": per_joint(base.bytes, frames),
                "error_m": {"max": base.error.max_m, "p99": base.error.p99_m},
                "encode_ns_per_character": base.encode_ns,
            },
        })
    }
}

/// Best mean time per call of `f` (which makes `calls` calls) over repeated runs (at least
/// 3 runs and 0.3 s), or `None` when `timing` is off.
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

/// A sampled pose as the encoder reads it (at the origin, no physics blend).
fn pose_ref<'a>(local: &'a [Transform], morph: &'a [f32]) -> PoseRef<'a> {
    PoseRef {
        world: Transform::IDENTITY,
        local,
        morph,
        physics: 0.0,
    }
}

/// Each joint's parent among the layout's joints (the layout's node 0 is the root node).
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

/// The Python decoder's timing loop: best time of `decode_stream` over the file, in ns.
const PYTHON_TIMER: &str = concat!(
    "import sys, time\n",
    "from rigstream.codec import decode_stream\n",
    "data = open(sys.argv[1], 'rb').read()\n",
    "best, start, runs = float('inf'), time.perf_counter(), 0\n",
    "while runs < 3 or time.perf_counter() - start < 1.0:\n",
    "    t = time.perf_counter()\n",
    "    decode_stream(data)\n",
    "    best, runs = min(best, time.perf_counter() - t), runs + 1\n",
    "print(best * 1e9)\n",
);

/// The TypeScript decoder's timing loop (on `codec.ts` compiled next to it): best time of
/// `decodeStream` over the file, in ns.
const NODE_TIMER: &str = "import { readFileSync } from 'node:fs';\n\
import { decodeStream } from './codec.js';\n\
const data = new Uint8Array(readFileSync(process.argv[2]));\n\
let best = Infinity, runs = 0; const start = performance.now();\n\
while (runs < 3 || performance.now() - start < 1000) {\n\
  const t = performance.now(); const r = decodeStream(data);\n\
  if (!r.ok) throw new Error(r.error.message);\n\
  best = Math.min(best, performance.now() - t); runs++;\n\
}\n\
console.log(best * 1e6);\n";

/// The repository checkout the client decoders are run from: the working directory when it
/// has `clients/`, else the source tree this binary was built from.
fn checkout() -> Option<std::path::PathBuf> {
    let here = std::env::current_dir().ok()?;
    if here.join("clients").is_dir() {
        return Some(here);
    }
    let built = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    built.join("clients").is_dir().then_some(built)
}

/// Times the Python (`.venv/bin/python`) and TypeScript (`node`, with `codec.ts` compiled by
/// the checkout's `tsc`) decoders on `stream` written to a temporary file, per frame.
fn client_decode_ns(stream: &StreamFile) -> ClientTimes {
    let mut t = ClientTimes::default();
    let Some(root) = checkout() else {
        t.note = Some("no checkout with clients/ found: client decoders not timed".into());
        return t;
    };
    let dir = std::env::temp_dir().join(format!("rigstream-codec-bench-{}", std::process::id()));
    if std::fs::create_dir_all(&dir).is_err() {
        t.note = Some(format!("cannot create {}", dir.display()));
        return t;
    }
    let file = dir.join("stream.rgst");
    let frames = stream.frames.len().max(1) as f64;
    let mut missing = Vec::new();
    if std::fs::write(&file, stream.write()).is_ok() {
        t.python_ns = python_ns(&root, &file, &mut missing).map(|ns| ns / frames);
        t.typescript_ns = typescript_ns(&root, &dir, &file, &mut missing).map(|ns| ns / frames);
    }
    let _ = std::fs::remove_dir_all(&dir);
    if !missing.is_empty() {
        t.note = Some(format!("not timed: {}", missing.join("; ")));
    }
    t
}

/// Runs `cmd` and parses the number it prints; on failure adds `what` to `missing`.
fn timed(mut cmd: std::process::Command, what: &str, missing: &mut Vec<String>) -> Option<f64> {
    let out = cmd.output();
    let value = out.ok().filter(|o| o.status.success()).and_then(|o| {
        String::from_utf8_lossy(&o.stdout)
            .trim()
            .parse::<f64>()
            .ok()
    });
    if value.is_none() {
        missing.push(format!("{what} failed"));
    }
    value
}

fn python_ns(
    root: &std::path::Path,
    file: &std::path::Path,
    missing: &mut Vec<String>,
) -> Option<f64> {
    let python = root.join(".venv/bin/python");
    if !python.exists() {
        missing.push(format!("Python: {} not present", python.display()));
        return None;
    }
    let mut cmd = std::process::Command::new(python);
    cmd.env("PYTHONPATH", root.join("clients/python/src"))
        .args(["-c", PYTHON_TIMER])
        .arg(file);
    timed(cmd, "the Python decoder", missing)
}

fn typescript_ns(
    root: &std::path::Path,
    dir: &std::path::Path,
    file: &std::path::Path,
    missing: &mut Vec<String>,
) -> Option<f64> {
    let web = root.join("clients/web");
    let tsc = web.join("node_modules/.bin/tsc");
    if !tsc.exists() {
        missing.push(format!(
            "TypeScript: {} not present (npm ci)",
            tsc.display()
        ));
        return None;
    }
    let compiled = std::process::Command::new(tsc)
        .args([
            "--ignoreConfig",
            "--module",
            "es2022",
            "--target",
            "es2022",
            "--skipLibCheck",
        ])
        .arg("--outDir")
        .arg(dir)
        .arg(web.join("src/codec.ts"))
        .status()
        .is_ok_and(|s| s.success());
    let runner = dir.join("time.mjs");
    if !compiled || std::fs::write(&runner, NODE_TIMER).is_err() {
        missing.push("TypeScript: codec.ts did not compile".into());
        return None;
    }
    let mut cmd = std::process::Command::new("node");
    cmd.arg(runner).arg(file);
    timed(cmd, "the TypeScript decoder (node)", missing)
}
