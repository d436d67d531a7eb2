//! `rigstream bench crowd`: ticks of many characters with a two-layer blend (a base blend
//! space and a masked overlay) and IK on a tenth of them, beside the same characters with a
//! single clip and no layers, in the same run.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use clap::{Args, Subcommand};
use rigstream_anim::glam::{Quat, Vec3};
use rigstream_anim::{JointMask, LoopMode, Transform};
use rigstream_assets::{Limits, import_file};
use rigstream_sim::{
    BlendSpace, CharacterAsset, Command, Easing, IkChain, LayerDef, LayerOp, World,
};
use serde_json::json;

use crate::asset_cmd::emit;

/// `rigstream bench` subcommands.
#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Tick a crowd: layered + IK against single-clip, same run.
    Crowd(CrowdArgs),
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
}

struct Stats {
    p50_ms: f64,
    p99_ms: f64,
    char_ticks_per_s: f64,
    live_bytes: usize,
}

fn measure(world: &mut World, ticks: u64) -> Stats {
    let mut times = Vec::with_capacity(ticks as usize);
    let start = Instant::now();
    for _ in 0..ticks {
        let t = Instant::now();
        world.step();
        times.push(t.elapsed().as_secs_f64());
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
    }
}

/// Runs a bench subcommand.
pub fn run(cmd: BenchCommand) -> Result<(), Box<dyn std::error::Error>> {
    let BenchCommand::Crowd(a) = cmd;
    let imported = import_file(&a.asset, 1.0, &Limits::default())?;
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
    let head = sk
        .find("b_Neck_04")
        .or_else(|| sk.find("Neck"))
        .unwrap_or(0);
    let head_name = sk.names()[head].clone();
    let look_joint = sk.find("b_Head_05").unwrap_or(head) as u16;
    let mask = Arc::new(JointMask::from_subtrees(sk, &[head_name.as_str()])?);
    let layered_asset = {
        let mut c = CharacterAsset::new(
            "layered".into(),
            sk.clone(),
            imported.clips.clone(),
            vec![
                LayerDef {
                    name: "base".into(),
                    ..Default::default()
                },
                LayerDef {
                    name: "head".into(),
                    mask: Some(mask),
                    ..Default::default()
                },
            ],
            None,
        )?;
        c.blend_spaces.push(
            BlendSpace {
                name: "gait".into(),
                dims: 1,
                points: vec![(walk, [1.0, 0.0]), (run, [3.0, 0.0])],
            }
            .sorted(),
        );
        c.ik.push(IkChain::LookAt {
            name: "look".into(),
            joint: look_joint,
            forward: Vec3::Y,
            max_angle: 0.8,
        });
        Arc::new(c)
    };
    let plain_asset = Arc::new(CharacterAsset::new(
        "plain".into(),
        sk.clone(),
        imported.clips.clone(),
        vec![LayerDef::default()],
        None,
    )?);
    let ticks = (a.seconds.max(0.0) * 60.0).round().max(1.0) as u64;
    let place = |i: u32| Transform {
        translation: Vec3::new((i % 100) as f32 * 2.0, 0.0, (i / 100) as f32 * 2.0),
        rotation: Quat::from_rotation_y(i as f32 * 0.37),
        scale: Vec3::ONE,
    };
    // Same characters, single clip, no layers.
    let mut plain = World::new(60, a.threads)?;
    for i in 0..a.count {
        let id = plain.spawn(plain_asset.clone(), place(i));
        plain.apply(
            id,
            Command::Layer {
                layer: 0,
                op: LayerOp::Play {
                    clip: walk,
                    fade: 0.0,
                    easing: Easing::Linear,
                    mode: LoopMode::Loop,
                },
            },
        )?;
        plain.apply(
            id,
            Command::Layer {
                layer: 0,
                op: LayerOp::Seek(i as f32 * 0.013),
            },
        )?;
    }
    let mut layered = World::new(60, a.threads)?;
    for i in 0..a.count {
        let id = layered.spawn(layered_asset.clone(), place(i));
        let p = 1.0 + 2.0 * ((i * 7919) % 100) as f32 / 100.0;
        layered.apply(
            id,
            Command::Layer {
                layer: 0,
                op: LayerOp::PlaySpace {
                    space: 0,
                    fade: 0.0,
                    easing: Easing::Linear,
                    param: [p, 0.0],
                },
            },
        )?;
        layered.apply(
            id,
            Command::Layer {
                layer: 0,
                op: LayerOp::SetParam {
                    param: [4.0 - p, 0.0],
                    duration: a.seconds,
                    easing: Easing::SineInOut,
                },
            },
        )?;
        layered.apply(
            id,
            Command::Layer {
                layer: 1,
                op: LayerOp::Play {
                    clip: survey,
                    fade: 0.0,
                    easing: Easing::Linear,
                    mode: LoopMode::Loop,
                },
            },
        )?;
        layered.apply(
            id,
            Command::Layer {
                layer: 1,
                op: LayerOp::Weight {
                    weight: 0.7,
                    duration: 0.0,
                    easing: Easing::Linear,
                },
            },
        )?;
        if i % 10 == 0 {
            let t = place(i).translation + Vec3::new(1.0, 1.0, 3.0);
            layered.apply(
                id,
                Command::Ik {
                    chain: 0,
                    target: t,
                    pole: None,
                    weight: 1.0,
                    duration: 0.0,
                },
            )?;
        }
    }
    // Warm up both (first ticks allocate per-thread scratch), then measure.
    for _ in 0..5 {
        plain.step();
        layered.step();
    }
    let base = measure(&mut plain, ticks);
    let full = measure(&mut layered, ticks);
    let budget_ms = 1000.0 / 60.0;
    if a.json {
        let s = |x: &Stats| json!({"tick_p50_ms": x.p50_ms, "tick_p99_ms": x.p99_ms, "character_ticks_per_s": x.char_ticks_per_s, "live_bytes_per_character": x.live_bytes});
        emit(&serde_json::to_string(&json!({
            "format": "rigstream.bench-crowd/1", "count": a.count, "ticks": ticks, "threads": a.threads,
            "layered": s(&full), "single_clip": s(&base), "ratio": base.char_ticks_per_s / full.char_ticks_per_s,
        }))?);
    } else {
        for (name, x) in [
            ("layered (blend space + masked overlay, IK on 1/10)", &full),
            ("single clip, no layers", &base),
        ] {
            emit(&format!(
                "{name}: {} characters × {ticks} ticks: tick p50 {:.2} ms, p99 {:.2} ms ({}), {:.0} character-ticks/s, live state {} B/character",
                a.count,
                x.p50_ms,
                x.p99_ms,
                if x.p99_ms <= budget_ms {
                    "within 16.7 ms"
                } else {
                    "over 16.7 ms"
                },
                x.char_ticks_per_s,
                x.live_bytes
            ));
        }
        emit(&format!(
            "single clip / layered: {:.2}×",
            base.char_ticks_per_s / full.char_ticks_per_s
        ));
    }
    Ok(())
}
