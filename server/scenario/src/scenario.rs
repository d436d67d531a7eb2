//! Loading a scenario: parse, resolve every name against the assets (errors carry line and
//! column), import the assets, build the world.

use std::collections::BTreeMap;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use rigstream_anim::glam::{Quat, Vec3};
use rigstream_anim::{Clip, Interpolation, JointMask, LoopMode, Track, Transform};
use rigstream_assets::{Asset, Limits, import_file};
use rigstream_sim::RagdollCommand;
use rigstream_sim::rigstream_physics::{PhysicsConfig, RagdollDef, RigInput, SceneCollider};
use rigstream_sim::{
    BlendSpace, CharacterAsset, Command, Easing, EventKind, IkChain, LayerDef, LayerKind, LayerOp,
    Queued, World,
};
use toml::Spanned;

/// Motor stiffness of `power` when the action gives none (acceleration-based, 1/s² per
/// radian; the powered-ragdoll test tracks a walk within a few degrees with it).
pub const DEFAULT_MOTOR_STIFFNESS: f32 = 200_000.0;

use crate::format::{Action, AssetDef, CameraKey, ScenarioFile};

struct TimelineView<'a> {
    at: &'a Option<Spanned<f32>>,
    tick: &'a Option<Spanned<u64>>,
    action: Action,
}
use crate::ScenarioError;
use crate::rng::SplitMix64;

/// Most characters a scenario may create.
pub const MAX_CHARACTERS: u32 = 100_000;
/// Largest scenario file.
pub const MAX_SCENARIO_BYTES: usize = 4 << 20;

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

/// Line and column (1-based) of a byte offset.
pub(crate) fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(text.len());
    let before = &text[..offset];
    let line = before.matches('\n').count() + 1;
    let col = before.rfind('\n').map_or(offset, |i| offset - i - 1) + 1;
    (line, col)
}

struct Ctx<'a> {
    text: &'a str,
    path: &'a Path,
    resolve: &'a dyn Fn(&str, f32) -> Result<Asset, String>,
    /// Reads a small text file relative to the scenario (None: the scenario did not come
    /// from disk, as in the service).
    read_text: Option<&'a ReadText>,
}

/// Reads a text file named relative to the scenario.
type ReadText = dyn Fn(&str) -> Result<String, String>;

/// The largest ragdoll overrides file read.
const MAX_RAGDOLL_FILE_BYTES: u64 = 64 * 1024;

impl Ctx<'_> {
    fn err(&self, span: Range<usize>, message: impl Into<String>) -> ScenarioError {
        let (line, column) = line_col(self.text, span.start);
        ScenarioError::Invalid {
            file: self.path.display().to_string(),
            line,
            column,
            message: message.into(),
        }
    }

    fn key_err(&self, key: &str, message: impl Into<String>) -> ScenarioError {
        let at = self.text.find(key).unwrap_or(0);
        self.err(at..at, message)
    }
}

fn easing(ctx: &Ctx<'_>, e: &Option<Spanned<String>>) -> Result<Easing, ScenarioError> {
    match e {
        None => Ok(Easing::Linear),
        Some(s) => Easing::from_name(s.get_ref()).ok_or_else(|| {
            ctx.err(
                s.span(),
                format!(
                    "unknown easing `{}`; use linear, smoothstep, quad_in, …, bounce_in_out",
                    s.get_ref()
                ),
            )
        }),
    }
}

fn loop_mode(ctx: &Ctx<'_>, m: &Option<Spanned<String>>) -> Result<LoopMode, ScenarioError> {
    match m.as_ref().map(|s| (s.get_ref().as_str(), s.span())) {
        None | Some(("loop", _)) => Ok(LoopMode::Loop),
        Some(("once", _)) => Ok(LoopMode::Once),
        Some(("ping_pong", _)) => Ok(LoopMode::PingPong),
        Some((other, span)) => Err(ctx.err(
            span,
            format!("unknown loop mode `{other}`; use loop, once or ping_pong"),
        )),
    }
}

fn clip_of(
    ctx: &Ctx<'_>,
    asset: &CharacterAsset,
    name: &Spanned<String>,
) -> Result<u16, ScenarioError> {
    asset
        .find_clip(name.get_ref())
        .map(|c| c as u16)
        .ok_or_else(|| {
            let names: Vec<&str> = asset.clips.iter().map(|c| c.name.as_str()).collect();
            ctx.err(
                name.span(),
                format!(
                    "asset `{}` has no clip `{}`; clips are {names:?}",
                    asset.name,
                    name.get_ref()
                ),
            )
        })
}

fn joint_of(
    ctx: &Ctx<'_>,
    asset: &rigstream_anim::Skeleton,
    owner: &str,
    name: &Spanned<String>,
) -> Result<u16, ScenarioError> {
    asset.find(name.get_ref()).map(|j| j as u16).ok_or_else(|| {
        ctx.err(
            name.span(),
            format!("asset `{owner}` has no joint `{}`", name.get_ref()),
        )
    })
}

fn need<'a, T>(
    ctx: &Ctx<'_>,
    op: &Spanned<String>,
    v: &'a Option<T>,
    what: &str,
) -> Result<&'a T, ScenarioError> {
    v.as_ref()
        .ok_or_else(|| ctx.err(op.span(), format!("`{}` needs `{what}`", op.get_ref())))
}

/// Resolves one action for a character of `asset`.
fn resolve_action(
    ctx: &Ctx<'_>,
    a: &Action,
    asset: &CharacterAsset,
) -> Result<Command, ScenarioError> {
    let layer = match &a.layer {
        None => 0,
        Some(l) => asset.find_layer(l.get_ref()).ok_or_else(|| {
            let names: Vec<&str> = asset.layers.iter().map(|l| l.name.as_str()).collect();
            ctx.err(
                l.span(),
                format!(
                    "asset `{}` has no layer `{}`; layers are {names:?}",
                    asset.name,
                    l.get_ref()
                ),
            )
        })? as u8,
    };
    let ease = easing(ctx, &a.easing)?;
    let layer_op = |op| Ok(Command::Layer { layer, op });
    match a.op.get_ref().as_str() {
        "play" | "crossfade" => {
            let clip = clip_of(ctx, asset, need(ctx, &a.op, &a.clip, "clip")?)?;
            layer_op(LayerOp::Play { clip, fade: a.duration, easing: ease, mode: loop_mode(ctx, &a.mode)? })
        }
        "queue" => {
            let clip = clip_of(ctx, asset, need(ctx, &a.op, &a.clip, "clip")?)?;
            let at_marker = match &a.at_marker {
                None => None,
                Some(m) => Some(asset.find_marker(m.get_ref()).ok_or_else(|| {
                    ctx.err(m.span(), format!("asset `{}` has no marker `{}`", asset.name, m.get_ref()))
                })? as u16),
            };
            layer_op(LayerOp::Queue(Queued { clip, fade: a.duration, easing: ease, mode: loop_mode(ctx, &a.mode)?, at_marker }))
        }
        "stop" => layer_op(LayerOp::Stop { fade: a.duration, easing: ease }),
        "speed" => layer_op(LayerOp::Speed(*need(ctx, &a.op, &a.value, "value")?)),
        "seek" => layer_op(LayerOp::Seek(*need(ctx, &a.op, &a.value, "value")?)),
        "weight" => layer_op(LayerOp::Weight { weight: *need(ctx, &a.op, &a.value, "value")?, duration: a.duration, easing: ease }),
        "play_space" | "param" => {
            let p = need(ctx, &a.op, &a.param, "param")?;
            let param = [p.first().copied().unwrap_or(0.0), p.get(1).copied().unwrap_or(0.0)];
            if a.op.get_ref() == "param" {
                return layer_op(LayerOp::SetParam { param, duration: a.duration, easing: ease });
            }
            let s = need(ctx, &a.op, &a.space, "space")?;
            let space = asset.blend_spaces.iter().position(|b| b.name == *s.get_ref()).ok_or_else(|| {
                ctx.err(s.span(), format!("asset `{}` has no blend space `{}`", asset.name, s.get_ref()))
            })? as u16;
            layer_op(LayerOp::PlaySpace { space, fade: a.duration, easing: ease, param })
        }
        "morph" => {
            let t = need(ctx, &a.op, &a.target, "target")?;
            let names = morph_names(asset);
            let index = names
                .iter()
                .position(|n| n == t.get_ref())
                .or_else(|| t.get_ref().parse::<usize>().ok().filter(|&i| i < asset.skeleton.morph_weight_count()))
                .ok_or_else(|| ctx.err(t.span(), format!("asset `{}` has no morph target `{}`; targets are {names:?}", asset.name, t.get_ref())))?;
            Ok(Command::Morph { index: index as u16, target: a.value.map(|v| (v, a.duration, ease)) })
        }
        "ik" => {
            let c = need(ctx, &a.op, &a.chain, "chain")?;
            let chain = rigstream_sim::world::find_chain(asset, c.get_ref())
                .ok_or_else(|| ctx.err(c.span(), format!("asset `{}` has no IK chain `{}`", asset.name, c.get_ref())))?;
            let target = Vec3::from_array(*need(ctx, &a.op, &a.position, "position")?);
            Ok(Command::Ik { chain: chain as u16, target, pole: a.pole.map(Vec3::from_array), weight: a.value.unwrap_or(1.0), duration: a.duration })
        }
        "place" => {
            let p = Vec3::from_array(*need(ctx, &a.op, &a.position, "position")?);
            Ok(Command::Place(Transform { translation: p, rotation: Quat::from_rotation_y(a.yaw_deg.unwrap_or(0.0).to_radians()), scale: Vec3::ONE }))
        }
        "ragdoll" => Ok(Command::Ragdoll(RagdollCommand::Ragdoll)),
        "animate" => Ok(Command::Ragdoll(RagdollCommand::Animate)),
        "unpower" => Ok(Command::Ragdoll(RagdollCommand::Unpower)),
        "partial_ragdoll" => {
            let joint = joint_of(ctx, &asset.skeleton, &asset.name, need(ctx, &a.op, &a.joint, "joint")?)?;
            Ok(Command::Ragdoll(RagdollCommand::Partial { joint }))
        }
        "power" => {
            let stiffness = a.stiffness.unwrap_or(DEFAULT_MOTOR_STIFFNESS);
            let damping = a.damping.unwrap_or(2.0 * stiffness.max(0.0).sqrt());
            Ok(Command::Ragdoll(RagdollCommand::Power { stiffness, damping }))
        }
        "impulse" => {
            let joint = joint_of(ctx, &asset.skeleton, &asset.name, need(ctx, &a.op, &a.joint, "joint")?)?;
            let impulse = Vec3::from_array(*need(ctx, &a.op, &a.impulse, "impulse")?);
            Ok(Command::Ragdoll(RagdollCommand::Impulse { joint, impulse }))
        }
        "blend_back" => {
            let up = clip_of(ctx, asset, need(ctx, &a.op, &a.clip, "clip")?)?;
            let down = match &a.clip_down {
                Some(c) => clip_of(ctx, asset, c)?,
                None => up,
            };
            Ok(Command::Ragdoll(RagdollCommand::BlendBack { duration: a.duration, face_up_clip: up, face_down_clip: down }))
        }
        other => Err(ctx.err(a.op.span(), format!("unknown command `{other}`; use play, crossfade, queue, stop, speed, seek, weight, play_space, param, morph, ik, place, ragdoll, partial_ragdoll, power, unpower, impulse, blend_back or animate"))),
    }
}

/// The asset's ragdoll: built for every rig the builder accepts (a few milliseconds), with
/// the scenario's overrides; an error only when overrides were given and do not fit.
fn ragdoll_of(
    ctx: &Ctx<'_>,
    def: &AssetDef,
    imported: &Asset,
    clips: &[rigstream_anim::Clip],
) -> Result<Option<Arc<RagdollDef>>, ScenarioError> {
    let input = RigInput {
        candidates: imported.body_candidates(),
        points: imported.rest_vertices(),
        motion: RigInput::sample_motion(&imported.skeleton, clips, 30),
    };
    let from_file = match &def.ragdoll_file {
        None => None,
        Some(f) => {
            if def.ragdoll.is_some() {
                return Err(ctx.err(f.span(), "give `ragdoll` or `ragdoll_file`, not both"));
            }
            let read = ctx.read_text.ok_or_else(|| {
                ctx.err(
                    f.span(),
                    "`ragdoll_file` is read only for scenarios loaded from disk; inline it as `ragdoll = { … }`",
                )
            })?;
            let text = read(f.get_ref()).map_err(|e| ctx.err(f.span(), e))?;
            let o: rigstream_sim::rigstream_physics::Overrides = toml::from_str(&text)
                .map_err(|e| ctx.err(f.span(), format!("{}: {}", f.get_ref(), e.message())))?;
            Some(o)
        }
    };
    let given = def.ragdoll.is_some() || from_file.is_some();
    let overrides = def.ragdoll.clone().or(from_file).unwrap_or_default();
    match RagdollDef::build(
        &imported.skeleton,
        &imported.neutral_pose(),
        &input,
        &overrides,
    ) {
        Ok(r) => Ok(Some(Arc::new(r))),
        Err(e) if given => Err(ctx.err(def.name.span(), e.to_string())),
        Err(_) => Ok(None),
    }
}

fn morph_names(asset: &CharacterAsset) -> Vec<String> {
    (0..asset.skeleton.morph_weight_count())
        .map(|i| {
            asset
                .morph_names
                .get(i)
                .cloned()
                .unwrap_or_else(|| format!("weight{i}"))
        })
        .collect()
}

fn import(ctx: &Ctx<'_>, file: &Spanned<String>, unit_scale: f32) -> Result<Asset, ScenarioError> {
    (ctx.resolve)(file.get_ref(), unit_scale).map_err(|e| ctx.err(file.span(), e))
}

fn build_asset(ctx: &Ctx<'_>, def: &AssetDef) -> Result<CharacterAsset, ScenarioError> {
    let imported = import(ctx, &def.file, def.unit_scale)?;
    let mut clips = imported.clips.clone();
    for extra in &def.clips {
        let other = import(ctx, &extra.file, def.unit_scale)?;
        if other.skeleton.names() != imported.skeleton.names() {
            return Err(ctx.err(
                extra.file.span(),
                format!(
                    "{} has other joints than {}: clips must come from the same rig",
                    extra.file.get_ref(),
                    def.file.get_ref()
                ),
            ));
        }
        let mut c = other
            .clips
            .into_iter()
            .next()
            .ok_or_else(|| ctx.err(extra.file.span(), "the file has no clip"))?;
        c.name = extra.name.clone();
        clips.push(c);
    }
    let sk = &imported.skeleton;
    let mut offset_clips = Vec::new();
    for o in &def.offsets {
        let mut rotations = Vec::new();
        let mut translations = Vec::new();
        for j in &o.joints {
            let joint = joint_of(ctx, sk, def.name.get_ref(), &j.joint)?;
            let rest = sk.rest_pose()[joint as usize];
            let [x, y, z] = j.rotate_deg.map(f32::to_radians);
            let q = rest.rotation * Quat::from_euler(rigstream_anim::glam::EulerRot::XYZ, x, y, z);
            let t = rest.translation + Vec3::from_array(j.translate);
            let track = |label: &str| format!("{}/{}/{label}", o.name, j.joint.get_ref());
            let err = |e: rigstream_anim::AnimError| ctx.err(j.joint.span(), e.to_string());
            rotations.push(
                Track::new(
                    joint,
                    Interpolation::Linear,
                    vec![0.0],
                    vec![q],
                    1,
                    &track("r"),
                )
                .map_err(err)?,
            );
            translations.push(
                Track::new(
                    joint,
                    Interpolation::Linear,
                    vec![0.0],
                    vec![t],
                    1,
                    &track("t"),
                )
                .map_err(err)?,
            );
        }
        let clip = Clip::new(
            o.name.clone(),
            translations,
            rotations,
            vec![],
            vec![],
            sk.joint_count(),
            sk.morph_slots().len(),
        )
        .map_err(|e| ctx.err(def.name.span(), e.to_string()))?;
        offset_clips.push(clips.len());
        clips.push(clip);
    }
    let mut layers = Vec::new();
    for l in &def.layers {
        let kind = match l.kind.as_ref().map(|k| (k.get_ref().as_str(), k.span())) {
            None | Some(("override", _)) => LayerKind::Override,
            Some(("additive", _)) => LayerKind::Additive,
            Some((other, span)) => {
                return Err(ctx.err(
                    span,
                    format!("unknown layer kind `{other}`; use override or additive"),
                ));
            }
        };
        let mask = if l.mask.is_empty() {
            None
        } else {
            for m in &l.mask {
                joint_of(ctx, sk, def.name.get_ref(), m)?;
            }
            let roots: Vec<&str> = l.mask.iter().map(|m| m.get_ref().as_str()).collect();
            Some(Arc::new(
                JointMask::from_subtrees(sk, &roots)
                    .map_err(|e| ctx.err(l.mask[0].span(), e.to_string()))?,
            ))
        };
        layers.push(LayerDef {
            name: l.name.clone(),
            kind,
            mask,
            sync: l.sync,
        });
    }
    if layers.is_empty() {
        layers.push(LayerDef {
            name: "base".into(),
            ..Default::default()
        });
    }
    let root = match &def.root_motion {
        None => None,
        Some(j) => Some(joint_of(ctx, sk, def.name.get_ref(), j)?),
    };
    let mut asset = CharacterAsset::new(
        def.name.get_ref().clone(),
        imported.skeleton.clone(),
        clips,
        layers,
        root,
    )
    .map_err(|e| ctx.err(def.name.span(), e.to_string()))?;
    asset.ragdoll = ragdoll_of(ctx, def, &imported, &asset.clips)?;
    asset.morph_names = imported
        .morph_target_names
        .iter()
        .flatten()
        .cloned()
        .collect();
    for c in offset_clips {
        asset
            .use_rest_as_reference(c)
            .map_err(|e| ctx.err(def.name.span(), e.to_string()))?;
    }
    for m in &def.markers {
        let clip = clip_of(ctx, &asset, &m.clip)?;
        asset
            .add_marker(clip as usize, &m.name, *m.time.get_ref())
            .map_err(|e| ctx.err(m.time.span(), e.to_string()))?;
    }
    for b in &def.blend_spaces {
        let dims = b.points.first().map_or(1, |p| p.at.get_ref().len());
        let mut points = Vec::new();
        for p in &b.points {
            let at = p.at.get_ref();
            if at.len() != dims || !(1..=2).contains(&at.len()) || at.iter().any(|v| !v.is_finite())
            {
                return Err(ctx.err(p.at.span(), format!("blend space `{}`: every point needs 1 or 2 finite coordinates, all the same count", b.name)));
            }
            points.push((
                clip_of(ctx, &asset, &p.clip)?,
                [at[0], at.get(1).copied().unwrap_or(0.0)],
            ));
        }
        asset.blend_spaces.push(
            BlendSpace {
                name: b.name.clone(),
                dims: dims as u8,
                points,
            }
            .sorted(),
        );
    }
    for ik in &def.ik {
        let name = def.name.get_ref();
        let chain = match ik.kind.get_ref().as_str() {
            "two_bone" => {
                let j = |f: &Option<Spanned<String>>, what: &str| match f {
                    Some(s) => joint_of(ctx, &asset.skeleton, name, s),
                    None => Err(ctx.err(
                        ik.kind.span(),
                        format!("two_bone chain `{}` needs `{what}`", ik.name),
                    )),
                };
                let bend = ik.bend_deg.unwrap_or([5.0, 180.0]);
                IkChain::TwoBone {
                    name: ik.name.clone(),
                    root: j(&ik.root, "root")?,
                    mid: j(&ik.mid, "mid")?,
                    tip: j(&ik.tip, "tip")?,
                    bend_limits: (bend[0].to_radians(), bend[1].to_radians()),
                }
            }
            "look_at" => {
                let joint = match &ik.joint {
                    Some(s) => joint_of(ctx, &asset.skeleton, name, s)?,
                    None => {
                        return Err(ctx.err(
                            ik.kind.span(),
                            format!("look_at chain `{}` needs `joint`", ik.name),
                        ));
                    }
                };
                IkChain::LookAt {
                    name: ik.name.clone(),
                    joint,
                    forward: Vec3::from_array(ik.forward.unwrap_or([0.0, 0.0, 1.0]))
                        .normalize_or_zero(),
                    max_angle: ik.max_angle_deg.unwrap_or(70.0).to_radians(),
                }
            }
            other => {
                return Err(ctx.err(
                    ik.kind.span(),
                    format!("unknown IK kind `{other}`; use two_bone or look_at"),
                ));
            }
        };
        asset.ik.push(chain);
    }
    Ok(asset)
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

    fn parse(
        text: &str,
        path: &Path,
        threads: usize,
        resolve: &dyn Fn(&str, f32) -> Result<Asset, String>,
        read_text: Option<&ReadText>,
    ) -> Result<Scenario, ScenarioError> {
        let ctx = Ctx {
            text,
            path,
            resolve,
            read_text,
        };
        let file: ScenarioFile = toml::from_str(text).map_err(|e| {
            let (line, column) = e.span().map_or((1, 1), |s| line_col(text, s.start));
            ScenarioError::Invalid {
                file: path.display().to_string(),
                line,
                column,
                message: e.message().to_owned(),
            }
        })?;
        if file.tick_rate == 0 || file.tick_rate > 1000 {
            return Err(ctx.key_err(
                "tick_rate",
                format!("tick_rate {} must be 1..=1000", file.tick_rate),
            ));
        }
        if !(file.duration_s.is_finite() && file.duration_s >= 0.0) {
            return Err(ctx.key_err("duration_s", "duration_s must be a number ≥ 0"));
        }
        let mut assets: BTreeMap<String, Arc<CharacterAsset>> = BTreeMap::new();
        let mut asset_files: BTreeMap<String, String> = BTreeMap::new();
        for def in &file.assets {
            if assets.contains_key(def.name.get_ref()) {
                return Err(ctx.err(
                    def.name.span(),
                    format!("asset `{}` is defined twice", def.name.get_ref()),
                ));
            }
            let a = build_asset(&ctx, def)?;
            asset_files.insert(def.name.get_ref().clone(), def.file.get_ref().clone());
            assets.insert(def.name.get_ref().clone(), Arc::new(a));
        }
        let asset_of = |name: &Spanned<String>| {
            assets.get(name.get_ref()).cloned().ok_or_else(|| {
                ctx.err(
                    name.span(),
                    format!(
                        "no asset `{}`; assets are {:?}",
                        name.get_ref(),
                        assets.keys().collect::<Vec<_>>()
                    ),
                )
            })
        };
        let mut world = World::new(file.tick_rate, threads)
            .map_err(|e| ctx.key_err("tick_rate", e.to_string()))?;
        if let Some(p) = &file.physics {
            let mut config = PhysicsConfig::default();
            if let Some(g) = p.gravity {
                config.gravity = Vec3::from_array(g);
            }
            if let Some(t) = p.impact_threshold_n {
                config.impact_threshold = t;
            }
            if let Some(v) = p.ragdoll_vs_ragdoll {
                config.ragdoll_vs_ragdoll = v;
            }
            if !(config.gravity.is_finite()
                && config.impact_threshold.is_finite()
                && config.impact_threshold >= 0.0)
            {
                return Err(ctx.key_err(
                    "physics",
                    "gravity and impact_threshold_n must be finite (the threshold ≥ 0)",
                ));
            }
            world
                .set_physics_config(config)
                .map_err(|e| ctx.key_err("physics", e.to_string()))?;
        }
        for c in &file.colliders {
            let collider = match c.kind.get_ref().as_str() {
                "ground" => SceneCollider::Ground { y: c.y },
                "box" => SceneCollider::Box {
                    center: Vec3::from_array(c.center),
                    half_extents: Vec3::from_array(c.half_extents.ok_or_else(|| {
                        ctx.err(c.kind.span(), "a box collider needs `half_extents`")
                    })?),
                    yaw_deg: c.yaw_deg,
                },
                "sphere" => SceneCollider::Sphere {
                    center: Vec3::from_array(c.center),
                    radius: c.radius.ok_or_else(|| {
                        ctx.err(c.kind.span(), "a sphere collider needs `radius`")
                    })?,
                },
                other => {
                    return Err(ctx.err(
                        c.kind.span(),
                        format!("unknown collider kind `{other}`; use ground, box or sphere"),
                    ));
                }
            };
            world
                .add_collider(collider)
                .map_err(|e| ctx.err(c.kind.span(), e.to_string()))?;
        }
        let mut names = Vec::new();
        let mut groups: BTreeMap<String, Vec<u32>> = BTreeMap::new();
        let mut total = 0u32;
        for c in &file.characters {
            let asset = asset_of(&c.asset)?;
            if groups.contains_key(c.name.get_ref()) {
                return Err(ctx.err(
                    c.name.span(),
                    format!("character `{}` is defined twice", c.name.get_ref()),
                ));
            }
            let t = Transform {
                translation: Vec3::from_array(c.position),
                rotation: Quat::from_rotation_y(c.yaw_deg.to_radians()),
                scale: Vec3::ONE,
            };
            let id = world.spawn(asset.clone(), t);
            if let Some(clip) = &c.clip {
                let clip = clip_of(&ctx, &asset, clip)?;
                world
                    .apply(id, Command::play_looping(clip))
                    .map_err(|e| ctx.err(c.name.span(), e.to_string()))?;
            }
            if c.ragdoll {
                world
                    .apply(id, Command::Ragdoll(RagdollCommand::Animate))
                    .map_err(|e| ctx.err(c.name.span(), e.to_string()))?;
            }
            names.push(c.name.get_ref().clone());
            groups.insert(c.name.get_ref().clone(), vec![id]);
            total += 1;
        }
        for crowd in &file.crowds {
            let asset = asset_of(&crowd.asset)?;
            let count = *crowd.count.get_ref();
            total = total.saturating_add(count);
            if total > MAX_CHARACTERS {
                return Err(ctx.err(
                    crowd.count.span(),
                    format!("{total} characters is over the limit of {MAX_CHARACTERS}"),
                ));
            }
            if crowd.clips.is_empty() {
                return Err(ctx.err(crowd.name.span(), "a crowd needs at least one clip"));
            }
            let clips: Vec<u16> = crowd
                .clips
                .iter()
                .map(|c| clip_of(&ctx, &asset, c))
                .collect::<Result<_, _>>()?;
            let mut rng = SplitMix64::new(file.seed ^ SplitMix64::hash(crowd.name.get_ref()));
            let mut ids = Vec::with_capacity(count as usize);
            for i in 0..count {
                let clip = clips[rng.below(clips.len() as u64) as usize];
                let x = (rng.unit() - 0.5) * crowd.area[0];
                let z = (rng.unit() - 0.5) * crowd.area[1];
                let yaw = rng.unit() * std::f32::consts::TAU;
                let speed = crowd.speed[0] + rng.unit() * (crowd.speed[1] - crowd.speed[0]);
                let phase = rng.unit();
                let t = Transform {
                    translation: Vec3::new(x, 0.0, z),
                    rotation: Quat::from_rotation_y(yaw),
                    scale: Vec3::ONE,
                };
                let id = world.spawn(asset.clone(), t);
                let err = |e: rigstream_sim::SimError| ctx.err(crowd.name.span(), e.to_string());
                world.apply(id, Command::play_looping(clip)).map_err(err)?;
                world
                    .apply(
                        id,
                        Command::Layer {
                            layer: 0,
                            op: LayerOp::Speed(speed),
                        },
                    )
                    .map_err(err)?;
                if crowd.random_phase {
                    let d = asset.clips[clip as usize].duration();
                    world
                        .apply(
                            id,
                            Command::Layer {
                                layer: 0,
                                op: LayerOp::Seek(phase * d),
                            },
                        )
                        .map_err(err)?;
                }
                names.push(format!("{}{i}", crowd.name.get_ref()));
                ids.push(id);
            }
            groups.insert(crowd.name.get_ref().clone(), ids);
        }
        let members = |name: &Spanned<String>| {
            groups.get(name.get_ref()).cloned().ok_or_else(|| {
                ctx.err(
                    name.span(),
                    format!(
                        "no character or crowd `{}`; names are {:?}",
                        name.get_ref(),
                        groups.keys().collect::<Vec<_>>()
                    ),
                )
            })
        };
        let mut timeline: BTreeMap<u64, Vec<(u32, Command)>> = BTreeMap::new();
        let mut last_tick = 0u64;
        for raw in &file.timeline {
            let entry = TimelineView {
                at: &raw.at,
                tick: &raw.tick,
                action: raw.action(),
            };
            let tick = match (entry.at, entry.tick) {
                (Some(at), None) => {
                    let s = *at.get_ref();
                    if !(s.is_finite() && s >= 0.0) {
                        return Err(ctx.err(at.span(), "`at` must be seconds ≥ 0"));
                    }
                    (s * file.tick_rate as f32).round() as u64 + 1
                }
                (None, Some(t)) if *t.get_ref() >= 1 => *t.get_ref(),
                (None, Some(t)) => {
                    return Err(ctx.err(t.span(), "`tick` starts at 1 (the first computed tick)"));
                }
                _ => {
                    return Err(ctx.err(
                        entry.action.op.span(),
                        "a timeline entry needs exactly one of `at` (seconds) or `tick`",
                    ));
                }
            };
            if tick < last_tick {
                return Err(ctx.err(entry.at.as_ref().map_or_else(|| entry.tick.as_ref().map_or(0..0, |t| t.span()), |a| a.span()), format!("timeline out of order: tick {tick} comes after tick {last_tick}; list entries by time")));
            }
            last_tick = tick;
            let who = entry.action.character.as_ref().ok_or_else(|| {
                ctx.err(entry.action.op.span(), "a timeline entry needs `character`")
            })?;
            for id in members(who)? {
                let asset = world.characters()[id as usize].asset.clone();
                let cmd = resolve_action(&ctx, &entry.action, &asset)?;
                timeline.entry(tick).or_default().push((id, cmd));
            }
        }
        let mut handlers = Vec::new();
        for h in &file.on {
            let kind = EventKind::from_name(h.event.get_ref()).ok_or_else(|| {
                ctx.err(h.event.span(), format!("unknown event `{}`; use clip_started, clip_ended, clip_looped, marker, fade_finished or blend_transition", h.event.get_ref()))
            })?;
            let chars = match &h.character {
                None => None,
                Some(c) => Some(members(c)?),
            };
            // Check every action against every character it can run for.
            let candidates: Vec<u32> = chars
                .clone()
                .unwrap_or_else(|| (0..world.characters().len() as u32).collect());
            let mut seen_assets: Vec<*const CharacterAsset> = Vec::new();
            for &id in &candidates {
                let asset = world.characters()[id as usize].asset.clone();
                if seen_assets.contains(&Arc::as_ptr(&asset)) {
                    continue;
                }
                seen_assets.push(Arc::as_ptr(&asset));
                if let Some(c) = &h.clip {
                    clip_of(&ctx, &asset, c)?;
                }
                if let Some(m) = &h.marker
                    && asset.find_marker(m.get_ref()).is_none()
                {
                    return Err(ctx.err(
                        m.span(),
                        format!("asset `{}` has no marker `{}`", asset.name, m.get_ref()),
                    ));
                }
                for a in &h.then {
                    match &a.character {
                        Some(c) => {
                            for t in members(c)? {
                                resolve_action(
                                    &ctx,
                                    a,
                                    &world.characters()[t as usize].asset.clone(),
                                )?;
                            }
                        }
                        None => {
                            resolve_action(&ctx, a, &asset)?;
                        }
                    }
                }
            }
            handlers.push(ResolvedHandler {
                kind,
                characters: chars,
                clip: h.clip.as_ref().map(|c| c.get_ref().clone()),
                marker: h.marker.as_ref().map(|m| m.get_ref().clone()),
                then: h.then.clone(),
            });
        }
        for w in file.camera.windows(2) {
            if w[1].t.get_ref() < w[0].t.get_ref() {
                return Err(ctx.err(w[1].t.span(), "camera keys out of order: list them by time"));
            }
        }
        Ok(Scenario {
            world,
            assets,
            asset_files,
            names,
            timeline,
            handlers,
            camera: file.camera,
            duration_s: file.duration_s,
            text: text.to_owned(),
            path: path.to_owned(),
            groups,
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
