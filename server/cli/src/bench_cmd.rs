//! `rigstream bench ragdoll`: steps of N active ragdolls beside a plain rapier world of the
//! same ragdolls. `rigstream bench crowd`: ticks of many characters with a two-layer blend (a base blend
//! space and a masked overlay) and IK on a tenth of them, beside the same characters with a
//! single clip and no layers, in the same run, each with the batched Evaluate stage and one
//! character at a time (`--no-batch`: one at a time only; `--max-isa`: cap the vector copies).

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use clap::{Args, Subcommand};
use rigstream_anim::glam::{Affine3A, Vec3};
use rigstream_anim::{
    Influences, Isa, MeshPrimitive, Skin, batch_is_vectorised, max_isa, set_max_isa,
};
use rigstream_assets::{Asset, Limits, import_file};
use rigstream_render::{
    AssetHandle, Backend, Camera, ComputeSkinner, Frame, Gpu, Instance, Renderer, Skinning,
    pose_instance,
};
use rigstream_sim::World;
use rigstream_sim::crowd::{CrowdSpec, crowd_worlds};
use serde_json::json;

use crate::asset_cmd::emit;

/// `rigstream bench` subcommands.
#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Tick a crowd: layered + IK against single-clip, same run.
    Crowd(CrowdArgs),
    /// Step N active ragdolls: rigstream's ragdoll world against a plain rapier world of the
    /// same ragdolls, same run.
    Ragdoll(RagdollArgs),
    /// Frames per second of headless renders (one character and a crowd per frame) and
    /// compute-skinning throughput against the CPU reference, same run.
    Render(RenderBenchArgs),
}

/// Arguments of `bench render`.
#[derive(Debug, Args)]
pub struct RenderBenchArgs {
    /// The character (glTF).
    #[arg(long, default_value = "assets/CesiumMan.glb")]
    asset: PathBuf,
    /// Characters in the crowd frame.
    #[arg(long, default_value_t = 100)]
    crowd: usize,
    /// Image side in pixels.
    #[arg(long, default_value_t = 512)]
    size: u32,
    /// Frames timed per case.
    #[arg(long, default_value_t = 60)]
    frames: usize,
    /// Vertices of the compute-skinning mesh (the character's, repeated).
    #[arg(long, default_value_t = 100_000)]
    vertices: usize,
    /// Print JSON lines.
    #[arg(long)]
    json: bool,
}

/// One timed render case.
struct RenderCase {
    /// What it draws.
    name: &'static str,
    /// Characters in the frame.
    characters: usize,
    /// Mean frames per second.
    fps: f64,
    /// Median frame time, milliseconds.
    p50_ms: f64,
}

/// Compute skinning against the CPU reference.
struct SkinningFigures {
    /// Vertices skinned per dispatch.
    vertices: usize,
    /// Joint influences per vertex.
    influences: usize,
    /// GPU vertices per second.
    gpu_vps: f64,
    /// CPU (one thread) vertices per second.
    cpu_vps: f64,
}

fn render_bench(a: RenderBenchArgs) -> Result<(), Box<dyn std::error::Error>> {
    let asset = import_file(&bundled_path(&a.asset)?, 1.0, &Limits::default())?;
    let gpu = Arc::new(Gpu::new(Backend::from_env()?)?);
    let adapter = gpu.describe();
    let mut r = Renderer::new(gpu.clone())?;
    let h = r.upload(&asset)?;
    // Frames: one character and a crowd, each with and without MSAA.
    let crowd = crowd_instances(&asset, h, a.crowd)?;
    let cases = time_render_cases(&mut r, &crowd, &a)?;
    // Compute skinning: the character's skinned primitive repeated to `vertices`.
    let skinning = time_compute_skinning(gpu, &asset, &crowd[0], a.vertices)?;
    if a.json {
        print_render_json(&a, &adapter, &cases, &skinning);
    } else {
        print_render_text(&a, &adapter, &cases, &skinning);
    }
    Ok(())
}

/// `count` characters on a square grid, each at its own time of the first clip.
fn crowd_instances(
    asset: &Asset,
    h: AssetHandle,
    count: usize,
) -> Result<Vec<Instance>, Box<dyn std::error::Error>> {
    let clip = (!asset.clips.is_empty()).then_some(0);
    let side = (count as f32).sqrt().ceil() as usize;
    let crowd = (0..count)
        .map(|i| {
            let place = Affine3A::from_translation(Vec3::new(
                (i % side) as f32 - side as f32 / 2.0,
                0.0,
                -((i / side) as f32),
            ));
            pose_instance(asset, h, clip, i as f32 * 0.03, place)
        })
        .collect::<Result<_, _>>()?;
    Ok(crowd)
}

/// Times `frames` renders of each case after a warm-up render (pipeline compilation).
fn time_render_cases(
    r: &mut Renderer,
    crowd: &[Instance],
    a: &RenderBenchArgs,
) -> Result<Vec<RenderCase>, Box<dyn std::error::Error>> {
    let one = &crowd[..1];
    let (c1, r1) = r.bounds(one).ok_or("the character has no joints")?;
    let (cn, rn) = r.bounds(crowd).ok_or("the character has no joints")?;
    let mut cases = Vec::new();
    let bar = crate::progress::bar(4 * a.frames as u64, "frames");
    for (name, instances, camera, msaa) in [
        ("one character", one, Camera::framing(c1, r1), true),
        ("crowd", crowd, Camera::framing(cn, rn), true),
        (
            "one character, no MSAA",
            one,
            Camera::framing(c1, r1),
            false,
        ),
        ("crowd, no MSAA", crowd, Camera::framing(cn, rn), false),
    ] {
        let mut frame = Frame::new(a.size, a.size, camera, instances);
        frame.msaa = msaa;
        r.render(&frame)?;
        let mut times = Vec::with_capacity(a.frames);
        for _ in 0..a.frames {
            let t = Instant::now();
            r.render(&frame)?;
            times.push(t.elapsed().as_secs_f64());
            bar.inc(1);
        }
        times.sort_by(f64::total_cmp);
        let mean = times.iter().sum::<f64>() / times.len() as f64;
        let p50 = times[times.len() / 2];
        cases.push(RenderCase {
            name,
            characters: instances.len(),
            fps: 1.0 / mean,
            p50_ms: p50 * 1e3,
        });
    }
    bar.finish_and_clear();
    Ok(cases)
}

/// The asset's first skinned primitive repeated until it has at least `vertices`
/// vertices (positions, normals and influences only), and its skin.
fn repeated_primitive(
    asset: &Asset,
    vertices: usize,
) -> Result<(MeshPrimitive, &Skin), Box<dyn std::error::Error>> {
    let m = asset
        .meshes
        .iter()
        .find(|m| m.skin.is_some())
        .ok_or("the asset has no skinned mesh")?;
    let inf = m.primitive.influences.as_ref().ok_or("no influences")?;
    let base = m.primitive.vertex_count();
    let reps = vertices.div_ceil(base).max(1);
    let mut prim = m.primitive.clone();
    prim.positions = (0..reps)
        .flat_map(|_| m.primitive.positions.clone())
        .collect();
    prim.normals = m
        .primitive
        .normals
        .as_ref()
        .map(|n| (0..reps).flat_map(|_| n.clone()).collect());
    prim.uvs = None;
    prim.tangents = None;
    prim.indices = None;
    prim.morph_targets.clear();
    let skin = &asset.skins[m.skin.unwrap_or(0)];
    prim.influences = Some(Influences::new(
        inf.per_vertex(),
        (0..reps).flat_map(|_| inf.joints().to_vec()).collect(),
        (0..reps).flat_map(|_| inf.weights().to_vec()).collect(),
        base * reps,
        skin.joints.len(),
    )?);
    Ok((prim, skin))
}

/// Vertices per second of 20 linear-blend dispatches on the GPU (after one warm-up) and of
/// 20 runs of the CPU reference on one thread, with the pose of `pose`.
fn time_compute_skinning(
    gpu: Arc<Gpu>,
    asset: &Asset,
    pose: &Instance,
    vertices: usize,
) -> Result<SkinningFigures, Box<dyn std::error::Error>> {
    let (prim, skin) = repeated_primitive(asset, vertices)?;
    let influences = prim.influences.as_ref().ok_or("no influences")?;
    let n = prim.vertex_count();
    let mut pal = vec![Affine3A::IDENTITY; skin.joints.len()];
    rigstream_anim::skinning_palette(skin, &pose.joints, &mut pal)?;
    let skinner = ComputeSkinner::new(gpu)?;
    let job = skinner.prepare(&prim, None)?;
    skinner.dispatch(&job, Skinning::Linear, &pal, &[])?;
    let reps = 20;
    let t = Instant::now();
    for _ in 0..reps {
        skinner.dispatch(&job, Skinning::Linear, &pal, &[])?;
    }
    let gpu_vps = (n * reps) as f64 / t.elapsed().as_secs_f64();
    let normals = prim.normals.clone().unwrap_or_default();
    let (mut p, mut nn) = (vec![Vec3::ZERO; n], vec![Vec3::ZERO; normals.len()]);
    let t = Instant::now();
    for _ in 0..reps {
        rigstream_anim::skin_linear(influences, &pal, &prim.positions, &normals, &mut p, &mut nn)?;
    }
    let cpu_vps = (n * reps) as f64 / t.elapsed().as_secs_f64();
    Ok(SkinningFigures {
        vertices: n,
        influences: influences.per_vertex(),
        gpu_vps,
        cpu_vps,
    })
}

/// The render bench as JSON lines (`rigstream.bench-render/1`), one per case.
fn print_render_json(
    a: &RenderBenchArgs,
    adapter: &str,
    cases: &[RenderCase],
    s: &SkinningFigures,
) {
    for c in cases {
        println!(
            "{}",
            json!({"format": "rigstream.bench-render/1", "case": c.name, "characters": c.characters, "size": a.size, "frames_per_s": c.fps, "frame_p50_ms": c.p50_ms, "adapter": adapter})
        );
    }
    println!(
        "{}",
        json!({"format": "rigstream.bench-render/1", "case": "compute skinning", "vertices": s.vertices, "influences": s.influences, "gpu_vertices_per_s": s.gpu_vps, "cpu_vertices_per_s": s.cpu_vps, "ratio": s.gpu_vps / s.cpu_vps, "adapter": adapter})
    );
}

/// The render bench as text, one line per case.
fn print_render_text(
    a: &RenderBenchArgs,
    adapter: &str,
    cases: &[RenderCase],
    s: &SkinningFigures,
) {
    println!("adapter: {adapter}");
    for c in cases {
        let (name, count, fps, p50) = (c.name, c.characters, c.fps, c.p50_ms);
        println!(
            "{name:>14}: {count:>4} characters, {0}×{0}: {fps:7.1} frames/s (p50 {p50:.2} ms)",
            a.size
        );
    }
    println!(
        "compute LBS, {} vertices × {} influences: GPU {:.1} M vertices/s, CPU reference (1 thread) {:.1} M vertices/s, ratio {:.2}",
        s.vertices,
        s.influences,
        s.gpu_vps / 1e6,
        s.cpu_vps / 1e6,
        s.gpu_vps / s.cpu_vps
    );
}

/// Arguments of `bench ragdoll`.
#[derive(Debug, Args)]
pub struct RagdollArgs {
    /// Ragdolls (comma-separated for a sweep).
    #[arg(long, default_value = "100", value_delimiter = ',')]
    count: Vec<usize>,
    /// Simulated seconds (at 60 Hz); dropped from 0.5 m they are all awake for about 2 s.
    #[arg(long, default_value_t = 2.0)]
    seconds: f32,
    /// The rig (a BVH: its first frame is the pose they drop in).
    #[arg(long, default_value = "assets/cmu_02_01_walk.bvh")]
    asset: PathBuf,
    /// Metres per file unit.
    #[arg(long, default_value_t = 0.0564)]
    unit_scale: f32,
    /// Print JSON lines.
    #[arg(long)]
    json: bool,
}

fn ragdoll_bench(a: RagdollArgs) -> Result<(), Box<dyn std::error::Error>> {
    use rigstream_sim::rigstream_physics::{Overrides, RagdollDef, RigInput, bench};
    let imported = import_file(&bundled_path(&a.asset)?, a.unit_scale, &Limits::default())?;
    let input = RigInput {
        candidates: imported.body_candidates(),
        points: imported.rest_vertices(),
        motion: RigInput::sample_motion(&imported.skeleton, &imported.clips, 30),
    };
    let pose = imported.neutral_pose();
    let def = RagdollDef::build(&imported.skeleton, &pose, &input, &Overrides::default())?;
    let mut joints = vec![rigstream_anim::glam::Affine3A::IDENTITY; pose.len()];
    rigstream_anim::local_to_model(
        &imported.skeleton,
        &pose,
        &rigstream_anim::glam::Affine3A::IDENTITY,
        &mut joints,
    )?;
    let steps = (a.seconds.max(0.0) * 60.0).round().max(1.0) as usize;
    let budget_ms = 1000.0 / 60.0;
    for &n in &a.count {
        let (mut world, ragdolls) = bench::ragdoll_grid(&def, &joints, n);
        let ours = bench::run_ragdolls(&mut world, &ragdolls, steps);
        let mut plain = bench::plain_grid(&def, &joints, n);
        let base = bench::run_plain(&mut plain, steps);
        if a.json {
            let s = |x: &bench::StepTimes| json!({"step_p50_ms": x.pct(0.5), "step_p99_ms": x.pct(0.99), "steps_per_s": x.steps_per_s(), "min_awake_ragdolls": x.min_awake});
            emit(&serde_json::to_string(&json!({
                "format": "rigstream.bench-ragdoll/1", "count": n, "bodies_per_ragdoll": def.bodies.len(), "steps": steps,
                "rigstream": s(&ours), "plain_rapier": s(&base), "ratio": base.steps_per_s() / ours.steps_per_s(),
            }))?);
        } else {
            for (name, x) in [
                ("rigstream ragdoll world", &ours),
                ("plain rapier world", &base),
            ] {
                emit(&format!(
                    "{name}: {n} ragdolls × {} bodies, {steps} steps: step p50 {:.2} ms, p99 {:.2} ms ({}), {:.0} steps/s, at least {} awake",
                    def.bodies.len(),
                    x.pct(0.5),
                    x.pct(0.99),
                    if x.pct(0.99) <= budget_ms {
                        "holds 60 Hz"
                    } else {
                        "over 16.7 ms"
                    },
                    x.steps_per_s(),
                    x.min_awake
                ));
            }
            emit(&format!(
                "plain / rigstream steps/s: {:.2}×",
                base.steps_per_s() / ours.steps_per_s()
            ));
        }
    }
    Ok(())
}

/// Arguments of `bench crowd`.
#[derive(Debug, Args)]
pub struct CrowdArgs {
    /// Characters.
    #[arg(long, default_value_t = 1000)]
    count: u32,
    /// Simulated seconds per configuration (at 60 Hz).
    #[arg(long, default_value_t = 5.0)]
    seconds: f32,
    /// Worker threads (0: one per core).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// The character (a glTF with clips Walk, Run and Survey).
    #[arg(long, default_value = "assets/Fox.glb")]
    asset: PathBuf,
    /// Print JSON.
    #[arg(long)]
    json: bool,
    /// Evaluate every character one at a time only (skip the batched runs).
    #[arg(long)]
    no_batch: bool,
    /// Cap the vector instruction set (`portable`, `avx2`, `avx512`: whatever the CPU has);
    /// the figures of the copies a CPU without AVX-512 runs. Results are the same bits.
    #[arg(long, value_parser = parse_isa)]
    max_isa: Option<Isa>,
}

/// `--max-isa`'s value.
fn parse_isa(s: &str) -> Result<Isa, String> {
    match s {
        "portable" => Ok(Isa::Portable),
        "avx2" => Ok(Isa::Avx2),
        "avx512" => Ok(Isa::Avx512),
        _ => Err(format!("`{s}`: expected portable, avx2 or avx512")),
    }
}

struct Stats {
    p50_ms: f64,
    p99_ms: f64,
    char_ticks_per_s: f64,
    live_bytes: usize,
    /// Characters evaluated in a batch, averaged over the ticks.
    batched_lanes: f64,
}

fn measure(world: &mut World, ticks: u64, bar: &indicatif::ProgressBar) -> Stats {
    let mut times = Vec::with_capacity(ticks as usize);
    let mut lanes = 0usize;
    let start = Instant::now();
    for _ in 0..ticks {
        let t = Instant::now();
        world.step();
        times.push(t.elapsed().as_secs_f64());
        lanes += world.batched_lanes();
        bar.inc(1);
    }
    let wall = start.elapsed().as_secs_f64();
    times.sort_by(f64::total_cmp);
    let pct = |p: f64| times[((times.len() - 1) as f64 * p).round() as usize] * 1e3;
    let n = world.characters().len();
    let live = world
        .characters()
        .iter()
        .map(|c| c.live_bytes())
        .max()
        .unwrap_or(0);
    Stats {
        p50_ms: pct(0.5),
        p99_ms: pct(0.99),
        char_ticks_per_s: n as f64 * ticks as f64 / wall,
        live_bytes: live,
        batched_lanes: lanes as f64 / ticks as f64,
    }
}

/// Runs a bench subcommand.
pub fn run(cmd: BenchCommand) -> Result<(), Box<dyn std::error::Error>> {
    match cmd {
        BenchCommand::Crowd(a) => crowd_bench(a),
        BenchCommand::Ragdoll(a) => ragdoll_bench(a),
        BenchCommand::Render(a) => render_bench(a),
    }
}

fn crowd_bench(a: CrowdArgs) -> Result<(), Box<dyn std::error::Error>> {
    let imported = import_file(&bundled_path(&a.asset)?, 1.0, &Limits::default())?;
    let clip = |name: &str| {
        imported
            .find_clip(name)
            .ok_or_else(|| format!("{}: needs a clip `{name}`", a.asset.display()))
    };
    let (walk, run, survey) = (
        clip("Walk")? as u16,
        clip("Run")? as u16,
        clip("Survey")? as u16,
    );
    let sk = &imported.skeleton;
    let neck = sk
        .find("b_Neck_04")
        .or_else(|| sk.find("Neck"))
        .unwrap_or(0);
    let head = sk.find("b_Head_05").unwrap_or(neck) as u16;
    let spec = CrowdSpec {
        count: a.count,
        seconds: a.seconds,
        threads: a.threads,
        walk,
        run,
        survey,
    };
    if let Some(isa) = a.max_isa {
        set_max_isa(isa);
    }
    let ticks = (a.seconds.max(0.0) * 60.0).round().max(1.0) as u64;
    // One at a time, then (unless --no-batch) the same worlds batched, in the same run.
    let configurations = if a.no_batch { 1 } else { 2 };
    let bar = crate::progress::bar(2 * ticks * configurations, "ticks");
    let mut runs = Vec::new();
    for batched in [false, true] {
        if batched && a.no_batch {
            continue;
        }
        let (mut plain, mut layered) = crowd_worlds(sk, &imported.clips, neck, head, spec)?;
        plain.set_batched_evaluate(batched);
        layered.set_batched_evaluate(batched);
        // Warm up both (first ticks allocate per-thread scratch), then measure.
        for _ in 0..5 {
            plain.step();
            layered.step();
        }
        let base = measure(&mut plain, ticks, &bar);
        let full = measure(&mut layered, ticks, &bar);
        runs.push(CrowdRun {
            batched,
            full,
            base,
        });
    }
    bar.finish_and_clear();
    print_crowd(&a, ticks, &runs)
}

/// One configuration of the crowd bench: both worlds, batched or one at a time.
struct CrowdRun {
    batched: bool,
    full: Stats,
    base: Stats,
}

/// The crowd bench's figures: JSON, or a line per configuration and their ratios (single
/// clip / layered, and batched / one at a time where both ran).
fn print_crowd(
    a: &CrowdArgs,
    ticks: u64,
    runs: &[CrowdRun],
) -> Result<(), Box<dyn std::error::Error>> {
    let budget_ms = 1000.0 / 60.0;
    let find = |batched: bool| runs.iter().find(|r| r.batched == batched);
    // Batched ÷ one at a time, in character-ticks per second (above 1: batching gains).
    let speedup = |f: fn(&CrowdRun) -> &Stats| {
        find(true)
            .zip(find(false))
            .map(|(b, o)| f(b).char_ticks_per_s / f(o).char_ticks_per_s)
    };
    let (layered_gain, single_gain) = (speedup(|r| &r.full), speedup(|r| &r.base));
    if a.json {
        let s = |x: &Stats| json!({"tick_p50_ms": x.p50_ms, "tick_p99_ms": x.p99_ms, "character_ticks_per_s": x.char_ticks_per_s, "live_bytes_per_character": x.live_bytes, "batched_lanes_per_tick": x.batched_lanes});
        let run = |r: &CrowdRun| json!({"batched": r.batched, "layered": s(&r.full), "single_clip": s(&r.base), "ratio": r.base.char_ticks_per_s / r.full.char_ticks_per_s});
        let last = runs.last().ok_or("no run")?;
        emit(&serde_json::to_string(&json!({
            "format": "rigstream.bench-crowd/1", "count": a.count, "ticks": ticks, "threads": a.threads,
            "max_isa": format!("{:?}", max_isa()), "batched_by_default": batch_is_vectorised(),
            "layered": s(&last.full), "single_clip": s(&last.base), "ratio": last.base.char_ticks_per_s / last.full.char_ticks_per_s,
            "runs": runs.iter().map(run).collect::<Vec<_>>(),
            "batched_over_one_at_a_time": {"layered": layered_gain, "single_clip": single_gain},
        }))?);
        return Ok(());
    }
    emit(&format!(
        "vector copies up to {:?}; by default the world batches {}",
        max_isa(),
        if batch_is_vectorised() {
            "(the AVX-512 copy runs)"
        } else {
            "nothing (no AVX-512 copy to run here; the batched runs below force it)"
        }
    ));
    for r in runs {
        let how = if r.batched {
            "batched"
        } else {
            "one at a time"
        };
        for (name, x) in [
            (
                "layered (blend space + masked overlay, IK on 1/10)",
                &r.full,
            ),
            ("single clip, no layers", &r.base),
        ] {
            emit(&format!(
                "{name}, {how}: {} characters × {ticks} ticks: tick p50 {:.2} ms, p99 {:.2} ms ({}), {:.0} character-ticks/s, {:.0} batched lanes/tick, live state {} B/character",
                a.count,
                x.p50_ms,
                x.p99_ms,
                if x.p99_ms <= budget_ms {
                    "within 16.7 ms"
                } else {
                    "over 16.7 ms"
                },
                x.char_ticks_per_s,
                x.batched_lanes,
                x.live_bytes
            ));
        }
        emit(&format!(
            "single clip / layered, {how}: {:.2}×",
            r.base.char_ticks_per_s / r.full.char_ticks_per_s
        ));
    }
    if let (Some(l), Some(s)) = (layered_gain, single_gain) {
        emit(&format!(
            "batched / one at a time (character-ticks/s): layered {l:.2}×, single clip {s:.2}×"
        ));
    }
    Ok(())
}

/// `path` as given when it exists, else the bundled file of that name wherever the binary
/// finds it ([`rigstream_service::config::bundled`]), so the defaults work from any
/// directory; the error names every path tried.
fn bundled_path(path: &std::path::Path) -> Result<PathBuf, String> {
    if path.exists() {
        return Ok(path.to_path_buf());
    }
    rigstream_service::config::bundled(path)
}
