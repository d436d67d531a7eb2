//! Loading a scenario: read the file, then build it stage by stage (assets, the world and
//! who is in it, the timeline and handlers, the camera), every name resolved with its line
//! and column; the stages live in `asset_build.rs`, `world_build.rs` and `schedule.rs`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use rigstream_assets::{Asset, ImportTransform, Limits, import_file};
use rigstream_sim::{CharacterAsset, Command, EventKind, World};

use crate::ScenarioError;
use crate::asset_build::{build_asset, import_transform};
use crate::format::{Action, AssetDef, CameraKey, ScenarioFile};
use crate::resolve::{Ctx, ReadText, Resolve, line_col, resolve_action};
use crate::schedule::check_camera;
use crate::world_build::SceneBuild;

/// Motor stiffness of `power` when the action gives none (acceleration-based, 1/s² per
/// radian; the powered-ragdoll test tracks a walk within a few degrees with it).
pub const DEFAULT_MOTOR_STIFFNESS: f32 = 200_000.0;

/// Most characters a scenario may create.
pub const MAX_CHARACTERS: u32 = 100_000;
/// Largest scenario file.
pub const MAX_SCENARIO_BYTES: usize = 4 << 20;

/// The largest ragdoll overrides file read.
pub const MAX_RAGDOLL_FILE_BYTES: u64 = 64 * 1024;

/// A resolved event handler.
#[derive(Debug, Clone)]
pub struct ResolvedHandler {
    /// Event kind.
    pub kind: EventKind,
    /// Characters it listens to (`None`: all).
    pub characters: Option<Vec<u32>>,
    /// Clip name filter.
    pub clip: Option<String>,
    /// Marker name filter.
    pub marker: Option<String>,
    /// Actions, resolved per character when the event fires.
    pub then: Vec<Action>,
}

/// A loaded scenario: the world at tick 0 and what is scheduled.
pub struct Scenario {
    /// The world.
    pub world: World,
    /// The scenario's assets by name (as their layers, blend spaces and IK declare them).
    pub assets: BTreeMap<String, Arc<CharacterAsset>>,
    /// Each asset's main file, as written in the scenario.
    pub asset_files: BTreeMap<String, String>,
    /// Each asset's `scale` and `up_axis`, applied to its files at import: whoever draws
    /// the file's meshes for this scenario's poses applies the same
    /// ([`ImportTransform::apply`]).
    pub asset_transforms: BTreeMap<String, ImportTransform>,
    /// Each asset's `unit_scale` (metres per file unit of a BVH; 1 for glTF), which a
    /// drawer of the file passes to its import.
    pub asset_unit_scales: BTreeMap<String, f32>,
    /// Character names, by id.
    pub names: Vec<String>,
    /// Commands by tick.
    pub timeline: BTreeMap<u64, Vec<(u32, Command)>>,
    /// Event handlers.
    pub handlers: Vec<ResolvedHandler>,
    /// Camera keyframes, by time.
    pub camera: Vec<CameraKey>,
    /// Default run length, seconds.
    pub duration_s: f32,
    /// The source text (for error positions).
    pub(crate) text: String,
    /// The source path.
    pub path: PathBuf,
    groups: BTreeMap<String, Vec<u32>>,
}

impl std::fmt::Debug for Scenario {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Scenario")
            .field("path", &self.path)
            .field("characters", &self.names.len())
            .finish()
    }
}

impl Scenario {
    /// Loads a scenario file (paths inside it are relative to it).
    ///
    /// # Errors
    /// [`ScenarioError`] with the line and column of the first problem.
    pub fn load(path: &Path) -> Result<Scenario, ScenarioError> {
        Self::load_with_threads(path, 0)
    }

    /// [`Scenario::load`] with `threads` worker threads (0: one per core).
    ///
    /// # Errors
    /// As [`Scenario::load`].
    pub fn load_with_threads(path: &Path, threads: usize) -> Result<Scenario, ScenarioError> {
        let meta = std::fs::metadata(path).map_err(|e| ScenarioError::Io {
            file: path.display().to_string(),
            message: e.to_string(),
        })?;
        if meta.len() > MAX_SCENARIO_BYTES as u64 {
            return Err(ScenarioError::Io {
                file: path.display().to_string(),
                message: format!(
                    "{} bytes is over the {MAX_SCENARIO_BYTES}-byte limit",
                    meta.len()
                ),
            });
        }
        let text = std::fs::read_to_string(path).map_err(|e| ScenarioError::Io {
            file: path.display().to_string(),
            message: e.to_string(),
        })?;
        Self::from_str(&text, path, threads)
    }

    /// Loads a scenario from text; `path` names it in errors and anchors relative paths.
    /// `threads` sizes the world's thread pool (0: one per core).
    ///
    /// # Errors
    /// As [`Scenario::load`].
    pub fn from_str(text: &str, path: &Path, threads: usize) -> Result<Scenario, ScenarioError> {
        let base = path.parent().unwrap_or(Path::new(".")).to_owned();
        let asset_base = base.clone();
        let resolve = move |file: &str, unit_scale: f32| {
            let path = asset_base.join(file);
            import_file(&path, unit_scale, &Limits::default())
                .map_err(|e| format!("{}: {e}", path.display()))
        };
        let read_text = move |file: &str| {
            let path = base.join(file);
            let len = std::fs::metadata(&path)
                .map_err(|e| format!("{}: {e}", path.display()))?
                .len();
            if len > MAX_RAGDOLL_FILE_BYTES {
                return Err(format!(
                    "{}: {len} bytes; a ragdoll file may have at most {MAX_RAGDOLL_FILE_BYTES}",
                    path.display()
                ));
            }
            std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))
        };
        Self::parse(text, path, threads, &resolve, Some(&read_text))
    }

    /// [`Scenario::from_str`] with the asset files resolved by `resolve(file, unit_scale)`
    /// instead of relative to `path` (the service resolves them in its asset store).
    ///
    /// # Errors
    /// As [`Scenario::load`]; `resolve`'s message is reported at the file's position.
    pub fn from_str_with(
        text: &str,
        path: &Path,
        threads: usize,
        resolve: &dyn Fn(&str, f32) -> Result<Asset, String>,
    ) -> Result<Scenario, ScenarioError> {
        Self::parse(text, path, threads, resolve, None)
    }

    /// [`Scenario::from_str_with`] that also reads the text files a scenario names
    /// (`ragdoll_file`) through `read_text(file)` (the service finds them among its bundled
    /// ones); each is at most [`MAX_RAGDOLL_FILE_BYTES`].
    ///
    /// # Errors
    /// As [`Scenario::load`]; `read_text`'s message is reported at the file's position.
    pub fn from_str_with_files(
        text: &str,
        path: &Path,
        threads: usize,
        resolve: &dyn Fn(&str, f32) -> Result<Asset, String>,
        read_text: &(dyn Fn(&str) -> Result<String, String> + 'static),
    ) -> Result<Scenario, ScenarioError> {
        Self::parse(text, path, threads, resolve, Some(read_text))
    }

    /// Parses and builds a scenario, one stage per part of the file, in the order the
    /// file's parts depend on each other (the first problem in that order is reported).
    fn parse(
        text: &str,
        path: &Path,
        threads: usize,
        resolve: &Resolve<'_>,
        read_text: Option<&ReadText>,
    ) -> Result<Scenario, ScenarioError> {
        let ctx = Ctx {
            text,
            path,
            resolve,
            read_text,
        };
        // The TOML itself: syntax, types and unknown keys, positioned by the parser.
        let file = read_toml(&ctx)?;
        // Top level: the tick rate and the default run length.
        check_top_level(&ctx, &file)?;
        // [[asset]]: every asset imported and built once.
        let (assets, asset_files, asset_transforms, asset_unit_scales) =
            build_assets(&ctx, &file.assets)?;
        let world = World::new(file.tick_rate, threads)
            .map_err(|e| ctx.key_err("tick_rate", e.to_string()))?;
        let mut scene = SceneBuild {
            ctx,
            assets,
            world,
            names: Vec::new(),
            groups: BTreeMap::new(),
        };
        // [physics] before the [[collider]]s, both before any ragdoll.
        scene.physics(file.physics.as_ref())?;
        scene.colliders(&file.colliders)?;
        // Who is in the scene: [[character]]s, then [[crowd]]s.
        scene.characters(&file.characters)?;
        scene.crowds(&file.crowds, file.seed)?;
        // What they do: [[timeline]] by tick, [[on]] handlers checked.
        let timeline = scene.timeline(&file.timeline, file.tick_rate)?;
        let handlers = scene.handlers(&file.on)?;
        // [[camera]] keys in time order.
        check_camera(&ctx, &file.camera)?;
        Ok(Scenario {
            world: scene.world,
            assets: scene.assets,
            asset_files,
            asset_transforms,
            asset_unit_scales,
            names: scene.names,
            timeline,
            handlers,
            camera: file.camera,
            duration_s: file.duration_s,
            text: text.to_owned(),
            path: path.to_owned(),
            groups: scene.groups,
        })
    }

    /// Character ids of a character or crowd name.
    pub fn members(&self, name: &str) -> Option<&[u32]> {
        self.groups.get(name).map(Vec::as_slice)
    }

    /// Resolves a handler action for one character at run time.
    pub(crate) fn resolve_runtime(&self, a: &Action, id: u32) -> Result<Command, ScenarioError> {
        let no_import = |_: &str, _: f32| Err("no imports at run time".to_owned());
        let ctx = Ctx {
            text: &self.text,
            path: &self.path,
            resolve: &no_import,
            read_text: None,
        };
        let asset = self
            .world
            .character(id)
            .ok_or_else(|| ctx.err(0..0, format!("character {id} no longer exists")))?
            .asset
            .clone();
        resolve_action(&ctx, a, &asset)
    }

    /// The camera at `t` seconds: position, target, fov (linear between keys).
    pub fn camera_at(&self, t: f32) -> Option<([f32; 3], [f32; 3], f32)> {
        let keys = &self.camera;
        let first = keys.first()?;
        if t <= *first.t.get_ref() {
            return Some((first.position, first.target, first.fov_deg));
        }
        for w in keys.windows(2) {
            let (a, b) = (&w[0], &w[1]);
            let (ta, tb) = (*a.t.get_ref(), *b.t.get_ref());
            if t <= tb {
                let s = if tb > ta { (t - ta) / (tb - ta) } else { 1.0 };
                let l = |x: [f32; 3], y: [f32; 3]| {
                    [
                        x[0] + (y[0] - x[0]) * s,
                        x[1] + (y[1] - x[1]) * s,
                        x[2] + (y[2] - x[2]) * s,
                    ]
                };
                return Some((
                    l(a.position, b.position),
                    l(a.target, b.target),
                    a.fov_deg + (b.fov_deg - a.fov_deg) * s,
                ));
            }
        }
        let last = keys.last()?;
        Some((last.position, last.target, last.fov_deg))
    }
}

/// The file as TOML, a syntax or type error at the parser's position.
fn read_toml(ctx: &Ctx<'_>) -> Result<ScenarioFile, ScenarioError> {
    toml::from_str(ctx.text).map_err(|e| {
        let (line, column) = e.span().map_or((1, 1), |s| line_col(ctx.text, s.start));
        ScenarioError::Invalid {
            file: ctx.path.display().to_string(),
            line,
            column,
            message: e.message().to_owned(),
        }
    })
}

/// `tick_rate` in 1..=1000, `duration_s` a number ≥ 0.
fn check_top_level(ctx: &Ctx<'_>, file: &ScenarioFile) -> Result<(), ScenarioError> {
    if file.tick_rate == 0 || file.tick_rate > 1000 {
        return Err(ctx.key_err(
            "tick_rate",
            format!("tick_rate {} must be 1..=1000", file.tick_rate),
        ));
    }
    if !(file.duration_s.is_finite() && file.duration_s >= 0.0) {
        return Err(ctx.key_err("duration_s", "duration_s must be a number ≥ 0"));
    }
    Ok(())
}

/// Every asset built, by name, and each one's main file, transform and unit scale as the
/// scenario writes them.
fn build_assets(ctx: &Ctx<'_>, defs: &[AssetDef]) -> Result<AssetsByName, ScenarioError> {
    let mut assets = BTreeMap::new();
    let mut asset_files = BTreeMap::new();
    let mut transforms = BTreeMap::new();
    let mut unit_scales = BTreeMap::new();
    for def in defs {
        if assets.contains_key(def.name.get_ref()) {
            return Err(ctx.err(
                def.name.span(),
                format!("asset `{}` is defined twice", def.name.get_ref()),
            ));
        }
        let a = build_asset(ctx, def)?;
        asset_files.insert(def.name.get_ref().clone(), def.file.get_ref().clone());
        transforms.insert(def.name.get_ref().clone(), import_transform(ctx, def)?);
        unit_scales.insert(def.name.get_ref().clone(), def.unit_scale);
        assets.insert(def.name.get_ref().clone(), Arc::new(a));
    }
    Ok((assets, asset_files, transforms, unit_scales))
}

/// Assets by name, their main files, their import transforms and unit scales by name.
type AssetsByName = (
    BTreeMap<String, Arc<CharacterAsset>>,
    BTreeMap<String, String>,
    BTreeMap<String, ImportTransform>,
    BTreeMap<String, f32>,
);
