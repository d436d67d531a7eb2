//! `rigstream render`: server-side frames of a scenario (or of one asset with a clip) to PNG
//! or JPEG files, one frame or a numbered sequence with progress.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use rigstream_anim::glam::{Affine3A, Vec3};
use rigstream_assets::{Limits, import_file};
use rigstream_render::{
    AssetHandle, Backend, Camera, Encoding, Frame, Gpu, Ground, Instance, Renderer, Shading,
    Skinning, instance_from_pose, pose_instance,
};
use rigstream_scenario::{Runner, Scenario};

/// Arguments of `rigstream render`.
#[derive(Debug, clap::Args)]
pub struct RenderArgs {
    /// A scenario (.toml), or an asset (.glb, .gltf) to pose with `--clip`.
    pub input: PathBuf,
    /// Seconds into the scenario (or clip) of the first frame.
    #[arg(long, default_value_t = 0.0)]
    pub time: f32,
    /// Clip name or index (asset input only; default: the rest pose).
    #[arg(long)]
    pub clip: Option<String>,
    /// Frames to render; above 1, `--out` is a folder that gets frame_00000.png, ….
    #[arg(long, default_value_t = 1)]
    pub frames: u32,
    /// Frames per second of a sequence.
    #[arg(long, default_value_t = 30.0)]
    pub fps: f32,
    /// Output file (.png, .jpg) or, with `--frames N`, folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Image size, WIDTHxHEIGHT.
    #[arg(long, default_value = "512x512")]
    pub size: String,
    /// lit, toon or flat.
    #[arg(long, default_value = "lit")]
    pub shading: String,
    /// lbs or dqs.
    #[arg(long, default_value = "lbs")]
    pub skinning: String,
    /// Toon shading without outlines.
    #[arg(long)]
    pub no_outline: bool,
    /// No 4× multisampling (faster, jagged edges).
    #[arg(long)]
    pub no_msaa: bool,
    /// Camera: `X,Y,Z:TX,TY,TZ[:FOV]` (default: the scenario's camera path, else framing).
    #[arg(long)]
    pub camera: Option<String>,
    /// JPEG quality 1..=100 for .jpg output.
    #[arg(long, default_value_t = 90)]
    pub quality: u8,
    /// No ground under a scenario's characters (by default a checkerboard at y = 0, its
    /// cells sized to the scene).
    #[arg(long)]
    pub no_ground: bool,
}

fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("--size `{s}`: expected WIDTHxHEIGHT"))?;
    let p = |v: &str| {
        v.trim()
            .parse::<u32>()
            .map_err(|_| format!("--size `{s}`: not a number"))
    };
    Ok((p(w)?, p(h)?))
}

/// Parses `X,Y,Z:TX,TY,TZ[:FOV]`.
pub fn parse_camera(s: &str) -> Result<Camera, String> {
    let parts: Vec<&str> = s.split(':').collect();
    let v = |t: &str| -> Result<Vec3, String> {
        let n: Vec<f32> = t
            .split(',')
            .map(|x| x.trim().parse::<f32>())
            .collect::<Result<_, _>>()
            .map_err(|_| format!("--camera `{s}`: `{t}` is not X,Y,Z"))?;
        match n[..] {
            [x, y, z] => Ok(Vec3::new(x, y, z)),
            _ => Err(format!("--camera `{s}`: `{t}` is not X,Y,Z")),
        }
    };
    if !(2..=3).contains(&parts.len()) {
        return Err(format!("--camera `{s}`: expected X,Y,Z:TX,TY,TZ[:FOV]"));
    }
    let fov_y_deg = match parts.get(2) {
        Some(f) => f
            .parse()
            .map_err(|_| format!("--camera `{s}`: fov `{f}` is not a number"))?,
        None => 45.0,
    };
    Ok(Camera {
        position: v(parts[0])?,
        target: v(parts[1])?,
        fov_y_deg,
    })
}

/// The source of frames.
enum Source {
    Scenario {
        runner: Box<Runner>,
        handles: Vec<(Arc<rigstream_sim::CharacterAsset>, AssetHandle)>,
    },
    Asset {
        asset: Box<rigstream_assets::Asset>,
        handle: AssetHandle,
        clip: Option<usize>,
    },
}

impl Source {
    fn instances(&mut self, t: f32) -> Result<Vec<Instance>, Box<dyn std::error::Error>> {
        match self {
            Source::Asset {
                asset,
                handle,
                clip,
            } => Ok(vec![pose_instance(
                asset,
                *handle,
                *clip,
                t,
                Affine3A::IDENTITY,
            )?]),
            Source::Scenario { runner, handles } => {
                let world = &runner.scenario.world;
                let target = (t.max(0.0) * world.tick_hz() as f32).round() as u64;
                while runner.scenario.world.tick() < target {
                    runner.step();
                }
                let mut out = Vec::new();
                for c in runner.scenario.world.characters() {
                    let Some((_, h)) = handles.iter().find(|(a, _)| Arc::ptr_eq(a, &c.asset))
                    else {
                        continue;
                    };
                    out.push(instance_from_pose(
                        *h,
                        &c.asset.skeleton,
                        &c.pose,
                        c.world.to_affine(),
                        &c.morph,
                    )?);
                }
                Ok(out)
            }
        }
    }

    fn camera_at(&self, t: f32) -> Option<Camera> {
        match self {
            Source::Scenario { runner, .. } => {
                runner.scenario.camera_at(t).map(|(p, tg, fov)| Camera {
                    position: Vec3::from(p),
                    target: Vec3::from(tg),
                    fov_y_deg: fov,
                })
            }
            Source::Asset { .. } => None,
        }
    }
}

fn load(
    input: &Path,
    clip: Option<&str>,
    renderer: &mut Renderer,
) -> Result<Source, Box<dyn std::error::Error>> {
    let ext = input
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    if ext == "toml" {
        if clip.is_some() {
            return Err(
                "--clip applies to an asset input; a scenario's characters play its clips".into(),
            );
        }
        let scenario = Scenario::load_with_threads(input, 1)?;
        let base = input.parent().unwrap_or(Path::new("."));
        let mut handles = Vec::new();
        let mut uploaded: HashMap<String, AssetHandle> = HashMap::new();
        for (name, ca) in &scenario.assets {
            let Some(file) = scenario.asset_files.get(name) else {
                continue;
            };
            // The meshes scaled and turned as the scenario's poses are.
            let placement = scenario
                .asset_transforms
                .get(name)
                .copied()
                .unwrap_or_default();
            let key = format!("{file}@{placement:?}");
            let h = match uploaded.get(&key) {
                Some(h) => *h,
                None => {
                    let unit = scenario.asset_unit_scales.get(name).copied().unwrap_or(1.0);
                    let a = import_file(&base.join(file), unit, &Limits::default())?;
                    let h = renderer.upload(&placement.apply(a)?)?;
                    uploaded.insert(key, h);
                    h
                }
            };
            handles.push((ca.clone(), h));
        }
        Ok(Source::Scenario {
            runner: Box::new(Runner::new(scenario)),
            handles,
        })
    } else {
        let asset = import_file(input, 1.0, &Limits::default())?;
        let clip = match clip {
            None => None,
            Some(c) => Some(asset.find_clip(c).ok_or_else(|| {
                let names: Vec<&str> = asset.clips.iter().map(|c| c.name.as_str()).collect();
                format!(
                    "no clip `{c}` in {}; clips: {}",
                    input.display(),
                    names.join(", ")
                )
            })?),
        };
        let handle = renderer.upload(&asset)?;
        Ok(Source::Asset {
            asset: Box::new(asset),
            handle,
            clip,
        })
    }
}

/// Runs the command.
pub fn run(a: RenderArgs) -> Result<(), Box<dyn std::error::Error>> {
    let (width, height) = parse_size(&a.size)?;
    let shading = Shading::from_name(&a.shading)
        .ok_or_else(|| format!("--shading `{}`: use lit, toon or flat", a.shading))?;
    let skinning = match a.skinning.as_str() {
        "lbs" => Skinning::Linear,
        "dqs" => Skinning::DualQuaternion,
        s => return Err(format!("--skinning `{s}`: use lbs or dqs").into()),
    };
    if a.frames == 0 || !(a.fps.is_finite() && a.fps > 0.0) {
        return Err("--frames must be ≥ 1 and --fps > 0".into());
    }
    let fixed_camera = a.camera.as_deref().map(parse_camera).transpose()?;
    let gpu = Arc::new(Gpu::new(Backend::from_env()?)?);
    eprintln!("rendering on {}", gpu.describe());
    let mut renderer = Renderer::new(gpu)?;
    let mut source = load(&a.input, a.clip.as_deref(), &mut renderer)?;
    if a.frames > 1 {
        std::fs::create_dir_all(&a.out).map_err(|e| format!("{}: {e}", a.out.display()))?;
    }
    let jpeg = |p: &Path| {
        p.extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| matches!(e.to_ascii_lowercase().as_str(), "jpg" | "jpeg"))
    };
    let mut framing: Option<Camera> = None;
    let mut ground: Option<AssetHandle> = None;
    let with_ground = !a.no_ground && matches!(source, Source::Scenario { .. });
    // A sequence shows a bar with the time left on a terminal, a line per frame elsewhere.
    let bar = crate::progress::bar(if a.frames > 1 { u64::from(a.frames) } else { 0 }, "frames");
    for f in 0..a.frames {
        let t = a.time + f as f32 / a.fps;
        let mut instances = source.instances(t)?;
        let (centre, radius) = renderer.bounds(&instances).unwrap_or((Vec3::ZERO, 1.0));
        let camera = match fixed_camera.or_else(|| source.camera_at(t)) {
            Some(c) => c,
            None => *framing.get_or_insert_with(|| Camera::framing(centre, radius)),
        };
        let characters = instances.len();
        if with_ground {
            let h = match ground {
                Some(h) => h,
                None => {
                    let extent = Vec3::new(centre.x, 0.0, centre.z).length() + radius;
                    *ground.insert(renderer.upload(&Ground::covering(extent).asset())?)
                }
            };
            instances.push(Ground::instance(h, 0.0));
        }
        let mut frame = Frame::new(width, height, camera, &instances);
        frame.shading = shading;
        frame.skinning = skinning;
        frame.outline = !a.no_outline;
        frame.msaa = !a.no_msaa;
        let img = renderer.render(&frame)?;
        let path = if a.frames > 1 {
            a.out.join(format!("frame_{f:05}.png"))
        } else {
            a.out.clone()
        };
        let enc = if jpeg(&path) {
            Encoding::Jpeg(a.quality)
        } else {
            Encoding::Png
        };
        std::fs::write(&path, img.encode(enc)?).map_err(|e| format!("{}: {e}", path.display()))?;
        report_frame(&bar, a.frames, f, t, characters, &path);
    }
    if a.frames > 1 && !bar.is_hidden() {
        bar.finish_and_clear();
        eprintln!("{} frames → {}", a.frames, a.out.display());
    }
    Ok(())
}

/// Frame `f` of `frames` written to `path`: a line for a single frame or off a terminal, a
/// step of the bar on one.
fn report_frame(
    bar: &indicatif::ProgressBar,
    frames: u32,
    f: u32,
    t: f32,
    characters: usize,
    path: &std::path::Path,
) {
    if frames == 1 {
        eprintln!("t={t:.3}s {characters} characters → {}", path.display());
    } else if bar.is_hidden() {
        eprintln!("frame {}/{frames} t={t:.3}s → {}", f + 1, path.display());
    } else {
        bar.inc(1);
    }
}
