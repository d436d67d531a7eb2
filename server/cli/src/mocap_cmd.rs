//! `rigstream mocap clean`: a take (a BVH or glTF clip), optionally retargeted onto a glTF
//! humanoid, through a filter stack; its figures as JSON (`rigstream.mocap-clean/1`,
//! docs/cli-json.md), and the cleaned take written as BVH.

use std::collections::BTreeMap;
use std::path::PathBuf;

use clap::{Args, Subcommand};
use rigstream_assets::{
    BvhExport, GlbAnimationExport, Limits, export_bvh, export_glb_animation, import_file,
};
use rigstream_mocap::{FilterSpec, FilterStack, Mode, Take, retarget};
use serde_json::json;

/// Mocap subcommands.
#[derive(Debug, Subcommand)]
pub enum MocapCommand {
    /// Clean a take with a filter stack and export it as BVH.
    Clean(CleanArgs),
}

/// Arguments of `mocap clean`.
#[derive(Debug, Args)]
pub struct CleanArgs {
    /// A .bvh, .glb or .gltf file.
    input: PathBuf,
    /// The filter stack: a JSON file (`{"filters": [{"kind": "butterworth", "cutoff_hz": 8}]}`).
    #[arg(long)]
    stack: Option<PathBuf>,
    /// One filter as JSON, after the stack's (repeatable): `--filter '{"kind":"spikes"}'`.
    #[arg(long = "filter")]
    filters: Vec<String>,
    /// The clip to clean (name or index; default the first).
    #[arg(long)]
    clip: Option<String>,
    /// Metres per file unit (BVH only).
    #[arg(long, default_value_t = 1.0)]
    unit_scale: f32,
    /// Frames a second the take is sampled at (default: the BVH's own rate, else 60).
    #[arg(long)]
    rate: Option<f32>,
    /// Run the stack as it runs on live takes (causal filters; no trim or loop).
    #[arg(long)]
    live: bool,
    /// Retarget the take onto this glTF humanoid first (the filters then run on it).
    #[arg(long)]
    onto: Option<PathBuf>,
    /// A bone map for the target: JSON of humanoid bone → joint name (`{"LeftFoot": "l_ankle"}`).
    #[arg(long)]
    bone_map: Option<PathBuf>,
    /// A bone map for the source take, as `--bone-map`.
    #[arg(long)]
    source_bone_map: Option<PathBuf>,
    /// Write the cleaned take here: `.bvh` (lengths in file units of `--unit-scale`; a
    /// retargeted take in metres), or `.glb`: the target's (or the input's) GLB with the take
    /// as one more animation, `baked`.
    #[arg(long)]
    out: Option<PathBuf>,
}

/// A bone map file: humanoid bone → joint name.
fn bone_map(
    path: Option<&PathBuf>,
) -> Result<BTreeMap<String, String>, Box<dyn std::error::Error>> {
    let Some(p) = path else {
        return Ok(BTreeMap::new());
    };
    Ok(serde_json::from_slice(&std::fs::read(p)?).map_err(|e| format!("{}: {e}", p.display()))?)
}

/// Runs a mocap subcommand.
pub fn run(cmd: MocapCommand) -> Result<(), Box<dyn std::error::Error>> {
    match cmd {
        MocapCommand::Clean(a) => clean(a),
    }
}

fn clean(a: CleanArgs) -> Result<(), Box<dyn std::error::Error>> {
    let asset = import_file(&a.input, a.unit_scale, &Limits::default())?;
    let clip_index = match &a.clip {
        None => 0,
        Some(c) => asset
            .find_clip(c)
            .ok_or_else(|| format!("no clip `{c}` in {}", a.input.display()))?,
    };
    let clip = asset
        .clips
        .get(clip_index)
        .ok_or_else(|| format!("{} has no clip to clean", a.input.display()))?;
    let rate = a.rate.unwrap_or_else(|| own_rate(clip).unwrap_or(60.0));
    let mut stack = match &a.stack {
        Some(p) => serde_json::from_slice::<FilterStack>(&std::fs::read(p)?)
            .map_err(|e| format!("{}: {e}", p.display()))?,
        None => FilterStack::default(),
    };
    for (i, f) in a.filters.iter().enumerate() {
        let spec: FilterSpec =
            serde_json::from_str(f).map_err(|e| format!("--filter #{}: {e}", i + 1))?;
        stack.filters.push(spec);
    }
    let mut take = Take::from_clip(&asset.skeleton, clip, rate)?;
    let (mut end_site, mut unit_scale) = (asset.end_site.clone(), a.unit_scale);
    let mut retargeted = None;
    // The skeleton's own file, for a `.glb` out: the target's, else the input's.
    let mut owner = (a.input.clone(), asset.clone());
    if let Some(onto) = &a.onto {
        let target = import_file(onto, 1.0, &Limits::default())?;
        owner = (onto.clone(), target.clone());
        let (on, f) = retarget(
            &take,
            &target.skeleton,
            &bone_map(a.source_bone_map.as_ref())?,
            &bone_map(a.bone_map.as_ref())?,
        )?;
        retargeted = Some(
            json!({"onto": onto.display().to_string(), "bones": f.bones, "direction_max_deg": f.direction_max_deg, "leg_scale": f.scale}),
        );
        (take, end_site, unit_scale) = (on, target.end_site, 1.0);
    }
    let mode = if a.live { Mode::Live } else { Mode::Offline };
    let (clean, reports) = stack.apply(&take, mode)?;
    if let Some(out) = &a.out {
        let bytes = if out
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("glb"))
        {
            export_glb_animation(&GlbAnimationExport {
                glb: &std::fs::read(&owner.0)?,
                asset: &owner.1,
                frames: &clean.frames,
                frame_time: 1.0 / rate as f64,
                name: "baked",
            })?
        } else {
            export_bvh(&BvhExport {
                skeleton: &clean.skeleton,
                end_site: &end_site,
                frames: &clean.frames,
                frame_time: 1.0 / rate as f64,
                unit_scale,
            })?
            .into_bytes()
        };
        std::fs::write(out, bytes)?;
    }
    let report = json!({
        "schema": "rigstream.mocap-clean/1",
        "input": a.input.display().to_string(),
        "clip": clip.name,
        "rate_hz": rate,
        "mode": if a.live { "live" } else { "offline" },
        "retarget": retargeted,
        "frames_in": take.frame_count(),
        "frames_out": clean.frame_count(),
        "filters": reports,
        "out": a.out.as_ref().map(|p| p.display().to_string()),
    });
    println!("{}", serde_json::to_string_pretty(&report)?);
    Ok(())
}

/// The rate of a clip keyed once per frame at even spacing (a BVH's), rounded to 0.01 Hz.
fn own_rate(clip: &rigstream_anim::Clip) -> Option<f32> {
    let times = clip.rotations().first()?.times();
    let dt = (times.get(1)? - times[0]) as f64;
    (dt > 0.0).then(|| ((1.0 / dt) * 100.0).round() as f32 / 100.0)
}
