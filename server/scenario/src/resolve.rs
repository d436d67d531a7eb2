//! Names to indices: the loading context that turns a span into a line and column, the
//! lookups of clips, joints, easings and loop modes, and the resolution of one action into
//! a simulation [`Command`] for a character of one asset.

use std::ops::Range;
use std::path::Path;

use rigstream_anim::glam::{Quat, Vec3};
use rigstream_anim::{LoopMode, Skeleton, Transform};
use rigstream_assets::Asset;
use rigstream_sim::{CharacterAsset, Command, Easing, LayerOp, Queued, RagdollCommand};
use toml::Spanned;

use crate::ScenarioError;
use crate::format::{Action, MAX_FADE_S, MAX_MORPH_WEIGHT, MAX_SPEED};
use crate::scenario::DEFAULT_MOTOR_STIFFNESS;

/// Line and column (1-based) of a byte offset.
pub(crate) fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(text.len());
    let before = &text[..offset];
    let line = before.matches('\n').count() + 1;
    let col = before.rfind('\n').map_or(offset, |i| offset - i - 1) + 1;
    (line, col)
}

/// Reads a text file named relative to the scenario.
pub(crate) type ReadText = dyn Fn(&str) -> Result<String, String>;

/// Imports an asset file named in the scenario, at a unit scale.
pub(crate) type Resolve<'a> = dyn Fn(&str, f32) -> Result<Asset, String> + 'a;

/// What every loading stage needs: the source (for positions) and the ways to reach files.
#[derive(Clone, Copy)]
pub(crate) struct Ctx<'a> {
    /// The scenario's text.
    pub text: &'a str,
    /// The scenario's path, as errors name it.
    pub path: &'a Path,
    /// Imports the asset files.
    pub resolve: &'a Resolve<'a>,
    /// Reads a small text file relative to the scenario (None: the scenario did not come
    /// from disk, as in the service).
    pub read_text: Option<&'a ReadText>,
}

impl Ctx<'_> {
    /// An error at the start of `span`.
    pub fn err(&self, span: Range<usize>, message: impl Into<String>) -> ScenarioError {
        let (line, column) = line_col(self.text, span.start);
        ScenarioError::Invalid {
            file: self.path.display().to_string(),
            line,
            column,
            message: message.into(),
        }
    }

    /// An error at the first place `key` appears (top-level keys keep no span).
    pub fn key_err(&self, key: &str, message: impl Into<String>) -> ScenarioError {
        let at = self.text.find(key).unwrap_or(0);
        self.err(at..at, message)
    }
}

/// The easing named, linear when none is.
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

/// The loop mode named, `loop` when none is.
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

/// The index of the clip `name` in `asset`.
pub(crate) fn clip_of(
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

/// The index of the joint `name` in the skeleton of the asset named `owner`.
pub(crate) fn joint_of(
    ctx: &Ctx<'_>,
    skeleton: &Skeleton,
    owner: &str,
    name: &Spanned<String>,
) -> Result<u16, ScenarioError> {
    skeleton
        .find(name.get_ref())
        .map(|j| j as u16)
        .ok_or_else(|| {
            ctx.err(
                name.span(),
                format!("asset `{owner}` has no joint `{}`", name.get_ref()),
            )
        })
}

/// The key `what` that command `op` needs, or an error at the command.
fn need<'a, T>(
    ctx: &Ctx<'_>,
    op: &Spanned<String>,
    v: &'a Option<T>,
    what: &str,
) -> Result<&'a T, ScenarioError> {
    v.as_ref()
        .ok_or_else(|| ctx.err(op.span(), format!("`{}` needs `{what}`", op.get_ref())))
}

/// The asset's morph weight names (`weightN` where the file names none).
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

/// Resolves one action for a character of `asset`: the layer and the easing first (any
/// command may name them), then the command's own keys.
pub(crate) fn resolve_action(
    ctx: &Ctx<'_>,
    a: &Action,
    asset: &CharacterAsset,
) -> Result<Command, ScenarioError> {
    let layer = layer_of(ctx, a, asset)?;
    let ease = easing(ctx, &a.easing)?;
    let on_layer = |op| Command::Layer { layer, op };
    let value = |lo, hi| {
        let v = *need(ctx, &a.op, &a.value, "value")?;
        value_in(ctx, a, v, lo, hi)
    };
    Ok(match a.op.get_ref().as_str() {
        "play" | "crossfade" => on_layer(LayerOp::Play {
            clip: clip_of(ctx, asset, need(ctx, &a.op, &a.clip, "clip")?)?,
            fade: a.duration,
            easing: ease,
            mode: loop_mode(ctx, &a.mode)?,
        }),
        "queue" => on_layer(queue_op(ctx, a, asset, ease)?),
        "stop" => on_layer(LayerOp::Stop {
            fade: a.duration,
            easing: ease,
        }),
        "speed" => on_layer(LayerOp::Speed(value(-MAX_SPEED, MAX_SPEED)?)),
        "seek" => on_layer(LayerOp::Seek(value(0.0, MAX_FADE_S)?)),
        "weight" => on_layer(LayerOp::Weight {
            weight: value(0.0, 1.0)?,
            duration: a.duration,
            easing: ease,
        }),
        "play_space" | "param" => on_layer(blend_space_op(ctx, a, asset, ease)?),
        "morph" => morph_command(ctx, a, asset, ease)?,
        "ik" => ik_command(ctx, a, asset)?,
        "place" => Command::Place(Transform {
            translation: Vec3::from_array(*need(ctx, &a.op, &a.position, "position")?),
            rotation: Quat::from_rotation_y(a.yaw_deg.unwrap_or(0.0).to_radians()),
            scale: Vec3::ONE,
        }),
        "ragdoll" => Command::Ragdoll(RagdollCommand::Ragdoll),
        "animate" => Command::Ragdoll(RagdollCommand::Animate),
        "unpower" => Command::Ragdoll(RagdollCommand::Unpower),
        "partial_ragdoll" => Command::Ragdoll(RagdollCommand::Partial {
            joint: body_joint(ctx, a, asset)?,
        }),
        "power" => {
            let stiffness = a.stiffness.unwrap_or(DEFAULT_MOTOR_STIFFNESS);
            let damping = a.damping.unwrap_or(2.0 * stiffness.max(0.0).sqrt());
            Command::Ragdoll(RagdollCommand::Power { stiffness, damping })
        }
        "impulse" => Command::Ragdoll(RagdollCommand::Impulse {
            joint: body_joint(ctx, a, asset)?,
            impulse: Vec3::from_array(*need(ctx, &a.op, &a.impulse, "impulse")?),
        }),
        "blend_back" => Command::Ragdoll(blend_back(ctx, a, asset)?),
        other => {
            return Err(ctx.err(
                a.op.span(),
                format!(
                    "unknown command `{other}`; use play, crossfade, queue, stop, speed, seek, \
                     weight, play_space, param, morph, ik, place, ragdoll, partial_ragdoll, \
                     power, unpower, impulse, blend_back or animate"
                ),
            ));
        }
    })
}

/// A timeline `value` within its command's range (`docs/scenarios.md`, "Ranges"), refused at
/// the entry's `do` naming the key and the command.
fn value_in(ctx: &Ctx<'_>, a: &Action, v: f32, lo: f32, hi: f32) -> Result<f32, ScenarioError> {
    if (lo..=hi).contains(&v) {
        return Ok(v);
    }
    Err(ctx.err(
        a.op.span(),
        format!(
            "`value` of `{}` must be within {lo}..={hi}, got {v}",
            a.op.get_ref()
        ),
    ))
}

/// The layer an action names, the base layer (0) when it names none.
fn layer_of(ctx: &Ctx<'_>, a: &Action, asset: &CharacterAsset) -> Result<u8, ScenarioError> {
    let Some(l) = &a.layer else {
        return Ok(0);
    };
    let layer = asset.find_layer(l.get_ref()).ok_or_else(|| {
        let names: Vec<&str> = asset.layers.iter().map(|l| l.name.as_str()).collect();
        ctx.err(
            l.span(),
            format!(
                "asset `{}` has no layer `{}`; layers are {names:?}",
                asset.name,
                l.get_ref()
            ),
        )
    })?;
    Ok(layer as u8)
}

/// `queue`: the clip to start when the current one ends, loops or reaches `at_marker`.
fn queue_op(
    ctx: &Ctx<'_>,
    a: &Action,
    asset: &CharacterAsset,
    ease: Easing,
) -> Result<LayerOp, ScenarioError> {
    let clip = clip_of(ctx, asset, need(ctx, &a.op, &a.clip, "clip")?)?;
    let at_marker = match &a.at_marker {
        None => None,
        Some(m) => Some(asset.find_marker(m.get_ref()).ok_or_else(|| {
            ctx.err(
                m.span(),
                format!("asset `{}` has no marker `{}`", asset.name, m.get_ref()),
            )
        })? as u16),
    };
    Ok(LayerOp::Queue(Queued {
        clip,
        fade: a.duration,
        easing: ease,
        mode: loop_mode(ctx, &a.mode)?,
        at_marker,
    }))
}

/// `play_space` (start a blend space at a parameter) or `param` (ramp the parameter).
fn blend_space_op(
    ctx: &Ctx<'_>,
    a: &Action,
    asset: &CharacterAsset,
    ease: Easing,
) -> Result<LayerOp, ScenarioError> {
    let p = need(ctx, &a.op, &a.param, "param")?;
    let param = [
        p.first().copied().unwrap_or(0.0),
        p.get(1).copied().unwrap_or(0.0),
    ];
    if a.op.get_ref() == "param" {
        return Ok(LayerOp::SetParam {
            param,
            duration: a.duration,
            easing: ease,
        });
    }
    let s = need(ctx, &a.op, &a.space, "space")?;
    let space = asset
        .blend_spaces
        .iter()
        .position(|b| b.name == *s.get_ref())
        .ok_or_else(|| {
            ctx.err(
                s.span(),
                format!(
                    "asset `{}` has no blend space `{}`",
                    asset.name,
                    s.get_ref()
                ),
            )
        })? as u16;
    Ok(LayerOp::PlaySpace {
        space,
        fade: a.duration,
        easing: ease,
        param,
    })
}

/// `morph`: a morph target by name or index, ramped to `value` or handed back to the clips.
fn morph_command(
    ctx: &Ctx<'_>,
    a: &Action,
    asset: &CharacterAsset,
    ease: Easing,
) -> Result<Command, ScenarioError> {
    let t = need(ctx, &a.op, &a.target, "target")?;
    let names = morph_names(asset);
    let index = names
        .iter()
        .position(|n| n == t.get_ref())
        .or_else(|| {
            t.get_ref()
                .parse::<usize>()
                .ok()
                .filter(|&i| i < asset.skeleton.morph_weight_count())
        })
        .ok_or_else(|| {
            ctx.err(
                t.span(),
                format!(
                    "asset `{}` has no morph target `{}`; targets are {names:?}",
                    asset.name,
                    t.get_ref()
                ),
            )
        })?;
    Ok(Command::Morph {
        index: index as u16,
        target: a
            .value
            .map(|v| value_in(ctx, a, v, -MAX_MORPH_WEIGHT, MAX_MORPH_WEIGHT))
            .transpose()?
            .map(|v| (v, a.duration, ease)),
    })
}

/// `ik`: aim a chain at a world position and ramp its weight.
fn ik_command(ctx: &Ctx<'_>, a: &Action, asset: &CharacterAsset) -> Result<Command, ScenarioError> {
    let c = need(ctx, &a.op, &a.chain, "chain")?;
    let chain = rigstream_sim::world::find_chain(asset, c.get_ref()).ok_or_else(|| {
        ctx.err(
            c.span(),
            format!("asset `{}` has no IK chain `{}`", asset.name, c.get_ref()),
        )
    })?;
    let target = Vec3::from_array(*need(ctx, &a.op, &a.position, "position")?);
    Ok(Command::Ik {
        chain: chain as u16,
        target,
        pole: a.pole.map(Vec3::from_array),
        weight: value_in(ctx, a, a.value.unwrap_or(1.0), 0.0, 1.0)?,
        duration: a.duration,
    })
}

/// The joint whose ragdoll body `partial_ragdoll` makes limp or `impulse` pushes.
fn body_joint(ctx: &Ctx<'_>, a: &Action, asset: &CharacterAsset) -> Result<u16, ScenarioError> {
    joint_of(
        ctx,
        &asset.skeleton,
        &asset.name,
        need(ctx, &a.op, &a.joint, "joint")?,
    )
}

/// `blend_back`: the face-up clip, and the face-down one (the face-up one when not given).
fn blend_back(
    ctx: &Ctx<'_>,
    a: &Action,
    asset: &CharacterAsset,
) -> Result<RagdollCommand, ScenarioError> {
    let up = clip_of(ctx, asset, need(ctx, &a.op, &a.clip, "clip")?)?;
    let down = match &a.clip_down {
        Some(c) => clip_of(ctx, asset, c)?,
        None => up,
    };
    Ok(RagdollCommand::BlendBack {
        duration: a.duration,
        face_up_clip: up,
        face_down_clip: down,
    })
}
