//! Between the wire types (`rigstream_proto::v1`) and the simulation's: transforms, easing
//! and loop modes, skeleton descriptions, and controller commands resolved by name.

use rigstream_anim::glam::{Quat, Vec3};
use rigstream_anim::{LoopMode, NO_PARENT, Transform};
use rigstream_assets::Asset;
use rigstream_proto::v1 as pb;
use rigstream_sim::{CharacterAsset, Command, Easing, LayerOp, Queued};

use crate::error::{Result, ServiceError};

fn bad(msg: impl Into<String>) -> ServiceError {
    ServiceError::InvalidArgument(msg.into())
}

fn finite(what: &str, v: f32) -> Result<f32> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(bad(format!("{what} must be a finite number, got {v}")))
    }
}

fn duration(what: &str, v: f32) -> Result<f32> {
    if v.is_finite() && (0.0..=3600.0).contains(&v) {
        Ok(v)
    } else {
        Err(bad(format!("{what} must be 0..=3600 seconds, got {v}")))
    }
}

/// A wire vector.
pub fn vec3(v: Vec3) -> pb::Vec3 {
    pb::Vec3 {
        x: v.x,
        y: v.y,
        z: v.z,
    }
}

/// A wire transform.
pub fn transform(t: &Transform) -> pb::Transform {
    pb::Transform {
        translation: Some(vec3(t.translation)),
        rotation: Some(pb::Quat {
            x: t.rotation.x,
            y: t.rotation.y,
            z: t.rotation.z,
            w: t.rotation.w,
        }),
        scale: Some(vec3(t.scale)),
    }
}

fn from_vec3(what: &str, v: &pb::Vec3) -> Result<Vec3> {
    Ok(Vec3::new(
        finite(what, v.x)?,
        finite(what, v.y)?,
        finite(what, v.z)?,
    ))
}

/// A transform from the wire: unset parts are identity, the rotation is normalised.
///
/// # Errors
/// [`ServiceError::InvalidArgument`] for non-finite values or a zero rotation.
pub fn from_transform(t: &pb::Transform) -> Result<Transform> {
    let translation = t
        .translation
        .as_ref()
        .map_or(Ok(Vec3::ZERO), |v| from_vec3("world.translation", v))?;
    let scale = t
        .scale
        .as_ref()
        .map_or(Ok(Vec3::ONE), |v| from_vec3("world.scale", v))?;
    let rotation = match &t.rotation {
        None => Quat::IDENTITY,
        Some(q) => {
            let q = Quat::from_xyzw(
                finite("world.rotation", q.x)?,
                finite("world.rotation", q.y)?,
                finite("world.rotation", q.z)?,
                finite("world.rotation", q.w)?,
            );
            if q.length_squared() < 1e-12 {
                return Err(bad("world.rotation must not be all zeros"));
            }
            q.normalize()
        }
    };
    Ok(Transform {
        translation,
        rotation,
        scale,
    })
}

/// How far from the origin a position a client sends may lie, in metres (the codec's
/// world grid covers several times this at every profile's step).
pub const MAX_POSITION_M: f32 = 10_000.0;
/// The range of each scale component a client sends, in magnitude.
pub const SCALE_RANGE: (f32, f32) = (1e-3, 1e3);
/// The largest magnitude of a morph weight a client sends (glTF weights are usually 0..=1;
/// over- and negative shoots are allowed).
pub const MAX_MORPH_WEIGHT: f32 = 10.0;

/// The ranges a new transform must keep (checked when a call is accepted, not when the
/// journal replays: rows accepted before a range existed still replay as they ran).
///
/// # Errors
/// [`ServiceError::InvalidArgument`] naming the field.
pub fn check_transform_ranges(t: &pb::Transform) -> Result<()> {
    if let Some(v) = &t.translation {
        position("world.translation", v)?;
    }
    if let Some(v) = &t.scale {
        scale("world.scale", v)?;
    }
    if let Some(q) = &t.rotation {
        let l = Quat::from_xyzw(q.x, q.y, q.z, q.w).length_squared();
        // Components whose squares overflow f32 cannot be normalised.
        if !l.is_finite() {
            return Err(bad(format!(
                "world.rotation must be a normalisable quaternion (each component within \
                 ±1e18), got ({}, {}, {}, {})",
                q.x, q.y, q.z, q.w
            )));
        }
    }
    Ok(())
}

/// The ranges a new command's values must keep (see [`check_transform_ranges`]).
///
/// # Errors
/// [`ServiceError::InvalidArgument`] naming the field.
pub fn check_command_ranges(c: &pb::Command) -> Result<()> {
    use pb::command::Op;
    match &c.op {
        Some(Op::World(w)) => check_transform_ranges(w),
        Some(Op::MorphWeight(m)) => morph_weight("morph_weight.weight", m.weight).map(|_| ()),
        Some(Op::IkTarget(t)) => t
            .target
            .as_ref()
            .map_or(Ok(()), |v| position("ik_target.target", v).map(|_| ())),
        _ => Ok(()),
    }
}

/// A position within ±[`MAX_POSITION_M`] per axis.
fn position(what: &str, v: &pb::Vec3) -> Result<Vec3> {
    let p = from_vec3(what, v)?;
    if p.abs().max_element() > MAX_POSITION_M {
        return Err(bad(format!(
            "{what} must lie within ±{MAX_POSITION_M} m on each axis, got {p}"
        )));
    }
    Ok(p)
}

/// A scale whose components' magnitudes lie in [`SCALE_RANGE`].
fn scale(what: &str, v: &pb::Vec3) -> Result<Vec3> {
    let s = from_vec3(what, v)?;
    let (lo, hi) = SCALE_RANGE;
    if s.abs().min_element() < lo || s.abs().max_element() > hi {
        return Err(bad(format!(
            "{what} components must be {lo}..={hi} in magnitude, got {s}"
        )));
    }
    Ok(s)
}

/// A morph weight within ±[`MAX_MORPH_WEIGHT`].
fn morph_weight(what: &str, w: f32) -> Result<f32> {
    let w = finite(what, w)?;
    if w.abs() > MAX_MORPH_WEIGHT {
        return Err(bad(format!(
            "{what} must be within ±{MAX_MORPH_WEIGHT}, got {w}"
        )));
    }
    Ok(w)
}

/// The easing curve of a wire enum value (unset: linear).
///
/// # Errors
/// [`ServiceError::InvalidArgument`] for an unknown value.
pub fn easing(v: i32) -> Result<Easing> {
    match v {
        0 => Ok(Easing::Linear),
        1..=32 => Ok(Easing::ALL[(v - 1) as usize]),
        _ => Err(bad(format!("easing {v} is not an Easing value (0..=32)"))),
    }
}

/// The loop mode of a wire enum value (unset: loop; clamp holds the end like once).
///
/// # Errors
/// [`ServiceError::InvalidArgument`] for an unknown value.
pub fn loop_mode(v: i32) -> Result<LoopMode> {
    match v {
        0 | 1 => Ok(LoopMode::Loop),
        2 | 4 => Ok(LoopMode::Once),
        3 => Ok(LoopMode::PingPong),
        _ => Err(bad(format!(
            "loop_mode {v} is not a LoopMode value (0..=4)"
        ))),
    }
}

/// A clip by name or index.
///
/// # Errors
/// [`ServiceError::InvalidArgument`] listing the clips.
pub fn clip(asset: &CharacterAsset, key: &str) -> Result<u16> {
    asset.find_clip(key).map(|c| c as u16).ok_or_else(|| {
        let names: Vec<&str> = asset.clips.iter().map(|c| c.name.as_str()).collect();
        bad(format!(
            "asset `{}` has no clip `{key}`; clips are {names:?} (or their index)",
            asset.name
        ))
    })
}

/// Resolves one wire command against the character's asset.
///
/// # Errors
/// [`ServiceError::InvalidArgument`] naming the field.
pub fn command(asset: &CharacterAsset, c: &pb::Command) -> Result<Command> {
    use pb::command::Op;
    let layer_count = asset.layers.len();
    if c.layer as usize >= layer_count {
        return Err(bad(format!(
            "layer {} does not exist: asset `{}` has {layer_count} layers",
            c.layer, asset.name
        )));
    }
    let op = c
        .op
        .as_ref()
        .ok_or_else(|| bad("command has no op: set one of play, crossfade, queue, stop, speed, seek_s, layer_weight, morph_weight, ik_target, world, play_space, set_param"))?;
    match op {
        Op::MorphWeight(m) => Ok(Command::Morph {
            index: morph_target(asset, &m.target)?,
            target: Some((
                finite("morph_weight.weight", m.weight)?,
                duration("morph_weight.ramp_s", m.ramp_s)?,
                easing(m.easing)?,
            )),
        }),
        Op::IkTarget(t) => {
            let target = t
                .target
                .as_ref()
                .ok_or_else(|| bad("ik_target.target is required"))?;
            Ok(Command::Ik {
                chain: ik_stage(asset, &t.stage)?,
                target: from_vec3("ik_target.target", target)?,
                pole: None,
                weight: finite("ik_target.weight", t.weight)?.clamp(0.0, 1.0),
                duration: 0.0,
            })
        }
        Op::World(w) => Ok(Command::Place(from_transform(w)?)),
        Op::Ragdoll(r) => Ok(Command::Ragdoll(ragdoll(asset, r)?)),
        op => Ok(Command::Layer {
            layer: c.layer as u8,
            op: layer_op(asset, op)?,
        }),
    }
}

/// A wire command that acts on one controller layer.
fn layer_op(asset: &CharacterAsset, op: &pb::command::Op) -> Result<LayerOp> {
    use pb::command::Op;
    Ok(match op {
        Op::Play(p) => LayerOp::Play {
            clip: clip(asset, &p.clip)?,
            fade: duration("play.fade_in_s", p.fade_in_s)?,
            easing: easing(p.easing)?,
            mode: loop_mode(p.loop_mode)?,
        },
        Op::Crossfade(p) => LayerOp::Play {
            clip: clip(asset, &p.clip)?,
            fade: duration("crossfade.duration_s", p.duration_s)?,
            easing: easing(p.easing)?,
            mode: loop_mode(p.loop_mode)?,
        },
        Op::Queue(q) => LayerOp::Queue(Queued {
            clip: clip(asset, &q.clip)?,
            fade: duration("queue.fade_s", q.fade_s)?,
            easing: easing(q.easing)?,
            mode: LoopMode::Loop,
            at_marker: if q.at_marker.is_empty() {
                None
            } else {
                Some(marker(asset, &q.at_marker)?)
            },
        }),
        Op::Stop(s) => LayerOp::Stop {
            fade: duration("stop.fade_out_s", s.fade_out_s)?,
            easing: easing(s.easing)?,
        },
        Op::Speed(s) => {
            let s = finite("speed", *s)?;
            if s.abs() > 100.0 {
                return Err(bad(format!("speed must be within ±100, got {s}")));
            }
            LayerOp::Speed(s)
        }
        Op::SeekS(t) => LayerOp::Seek(duration("seek_s", *t)?),
        Op::LayerWeight(w) => LayerOp::Weight {
            weight: finite("layer_weight.weight", w.weight)?.clamp(0.0, 1.0),
            duration: duration("layer_weight.ramp_s", w.ramp_s)?,
            easing: easing(w.easing)?,
        },
        Op::PlaySpace(p) => LayerOp::PlaySpace {
            space: blend_space(asset, &p.space)?,
            fade: duration("play_space.fade_in_s", p.fade_in_s)?,
            easing: easing(p.easing)?,
            param: [finite("play_space.x", p.x)?, finite("play_space.y", p.y)?],
        },
        Op::SetParam(p) => LayerOp::SetParam {
            param: [finite("set_param.x", p.x)?, finite("set_param.y", p.y)?],
            duration: duration("set_param.duration_s", p.duration_s)?,
            easing: easing(p.easing)?,
        },
        Op::MorphWeight(_) | Op::IkTarget(_) | Op::World(_) | Op::Ragdoll(_) => {
            return Err(bad("this op does not act on a layer"));
        }
    })
}

/// A marker of the asset by name.
fn marker(asset: &CharacterAsset, name: &str) -> Result<u16> {
    let m = asset.find_marker(name).ok_or_else(|| {
        bad(format!(
            "asset `{}` has no marker `{name}`; markers are {:?}",
            asset.name, asset.marker_names
        ))
    })?;
    Ok(m as u16)
}

/// A morph target of the asset by name or index.
fn morph_target(asset: &CharacterAsset, target: &str) -> Result<u16> {
    let index = asset
        .morph_names
        .iter()
        .position(|n| n == target)
        .or_else(|| {
            target
                .parse::<usize>()
                .ok()
                .filter(|&i| i < asset.skeleton.morph_weight_count())
        })
        .ok_or_else(|| {
            bad(format!(
                "asset `{}` has no morph target `{target}`; targets are {:?} (or their index)",
                asset.name, asset.morph_names
            ))
        })?;
    Ok(index as u16)
}

/// An IK stage of the asset by name.
fn ik_stage(asset: &CharacterAsset, stage: &str) -> Result<u16> {
    let chain = asset
        .ik
        .iter()
        .position(|c| c.name() == stage)
        .ok_or_else(|| {
            let names: Vec<&str> = asset.ik.iter().map(|c| c.name()).collect();
            bad(format!(
                "asset `{}` has no IK stage `{stage}`; stages are {names:?}",
                asset.name
            ))
        })?;
    Ok(chain as u16)
}

/// A blend space of the asset by name.
fn blend_space(asset: &CharacterAsset, space: &str) -> Result<u16> {
    let i = asset
        .blend_spaces
        .iter()
        .position(|b| b.name == space)
        .ok_or_else(|| {
            let names: Vec<&str> = asset.blend_spaces.iter().map(|b| b.name.as_str()).collect();
            bad(format!(
                "asset `{}` has no blend space `{space}`; blend spaces are {names:?}",
                asset.name
            ))
        })?;
    Ok(i as u16)
}

/// A wire ragdoll command against the character's asset.
fn ragdoll(asset: &CharacterAsset, r: &pb::Ragdoll) -> Result<rigstream_sim::RagdollCommand> {
    use pb::ragdoll::Action;
    use rigstream_sim::RagdollCommand as R;
    if asset.ragdoll.is_none() {
        return Err(bad(format!(
            "asset `{}` has no ragdoll (the builder found no joint to carry a body)",
            asset.name
        )));
    }
    let joint = || {
        asset
            .skeleton
            .find(&r.joint)
            .map(|j| j as u16)
            .ok_or_else(|| {
                bad(format!(
                    "asset `{}` has no joint `{}` (ragdoll.joint)",
                    asset.name, r.joint
                ))
            })
    };
    Ok(
        match Action::try_from(r.action).unwrap_or(Action::Unspecified) {
            Action::Unspecified => {
                return Err(bad(
                    "ragdoll.action is required: ACTION_RAGDOLL, ACTION_PARTIAL, ACTION_POWER, ACTION_UNPOWER, ACTION_IMPULSE, ACTION_BLEND_BACK or ACTION_ANIMATE",
                ));
            }
            Action::Animate => R::Animate,
            Action::Ragdoll => R::Ragdoll,
            Action::Partial => R::Partial { joint: joint()? },
            Action::Power => {
                let k = finite("ragdoll.stiffness", r.stiffness)?;
                if k < 0.0 || r.damping < 0.0 {
                    return Err(bad("ragdoll.stiffness and ragdoll.damping must be ≥ 0"));
                }
                let stiffness = if k == 0.0 {
                    rigstream_scenario::DEFAULT_MOTOR_STIFFNESS
                } else {
                    k
                };
                let damping = finite("ragdoll.damping", r.damping)?;
                R::Power {
                    stiffness,
                    damping: if damping == 0.0 {
                        2.0 * stiffness.sqrt()
                    } else {
                        damping
                    },
                }
            }
            Action::Unpower => R::Unpower,
            Action::Impulse => {
                let i = r
                    .impulse
                    .as_ref()
                    .ok_or_else(|| bad("ragdoll.impulse is required for ACTION_IMPULSE"))?;
                let impulse = from_vec3("ragdoll.impulse", i)?;
                if impulse.length() > 10_000.0 {
                    return Err(bad("ragdoll.impulse must be under 10000 N·s"));
                }
                R::Impulse {
                    joint: joint()?,
                    impulse,
                }
            }
            Action::BlendBack => {
                let up = clip(asset, &r.clip)?;
                let down = if r.clip_down.is_empty() {
                    up
                } else {
                    clip(asset, &r.clip_down)?
                };
                R::BlendBack {
                    duration: duration("ragdoll.duration_s", r.duration_s)?,
                    face_up_clip: up,
                    face_down_clip: down,
                }
            }
        },
    )
}

/// The skeleton description of an imported asset (without a codec layout).
pub fn skeleton_description(hash: &str, asset: &Asset) -> pb::SkeletonDescription {
    let sk = &asset.skeleton;
    let joints = sk
        .names()
        .iter()
        .zip(sk.parents())
        .zip(sk.rest_pose())
        .zip(&asset.source_index)
        .map(|(((name, &parent), rest), &source)| pb::Joint {
            name: name.clone(),
            source_index: source as u32,
            parent: if parent == NO_PARENT {
                -1
            } else {
                i32::from(parent)
            },
            rest: Some(transform(rest)),
        })
        .collect();
    let skins = asset
        .skins
        .iter()
        .map(|s| pb::Skin {
            name: s.name.clone().unwrap_or_default(),
            joints: s.joints.iter().map(|&j| u32::from(j)).collect(),
            inverse_bind_matrices: s
                .inverse_bind
                .iter()
                .flat_map(|m| m.to_cols_array())
                .collect(),
        })
        .collect();
    let morph_sets = sk
        .morph_slots()
        .iter()
        .enumerate()
        .map(|(i, m)| pb::MorphSet {
            joint: u32::from(m.joint),
            target_names: asset.morph_target_names.get(i).cloned().unwrap_or_default(),
            default_weights: m.defaults.clone(),
        })
        .collect();
    pb::SkeletonDescription {
        asset_hash: hash.to_owned(),
        joints,
        skins,
        morph_sets,
        codec_layout: Vec::new(),
    }
}

/// The wire event kind.
pub fn event_kind(k: rigstream_sim::EventKind) -> pb::EventKind {
    use rigstream_sim::EventKind as K;
    match k {
        K::ClipStarted => pb::EventKind::ClipStarted,
        K::ClipEnded => pb::EventKind::ClipEnded,
        K::ClipLooped => pb::EventKind::ClipLooped,
        K::MarkerReached => pb::EventKind::Marker,
        K::FadeFinished => pb::EventKind::FadeFinished,
        K::BlendTransition => pb::EventKind::BlendTransition,
        K::Impact => pb::EventKind::Impact,
        K::BlendedBack => pb::EventKind::BlendedBack,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn easing_values_follow_the_proto_enum() {
        assert_eq!(easing(0).unwrap(), Easing::Linear);
        assert_eq!(
            easing(pb::Easing::Smoothstep as i32).unwrap(),
            Easing::Smoothstep
        );
        assert_eq!(
            easing(pb::Easing::BounceInOut as i32).unwrap(),
            Easing::BounceInOut
        );
        assert_eq!(
            easing(pb::Easing::ExpoOut as i32).unwrap().name(),
            "expo_out"
        );
        assert!(easing(33).is_err());
        assert_eq!(
            loop_mode(pb::LoopMode::PingPong as i32).unwrap(),
            LoopMode::PingPong
        );
        assert!(loop_mode(-1).is_err());
    }

    #[test]
    fn transforms_refuse_nan_and_zero_rotations() {
        let mut t = transform(&Transform::IDENTITY);
        assert_eq!(from_transform(&t).unwrap(), Transform::IDENTITY);
        t.rotation = Some(pb::Quat::default());
        assert!(
            from_transform(&t)
                .unwrap_err()
                .to_string()
                .contains("all zeros")
        );
        t.rotation = None;
        t.translation = Some(pb::Vec3 {
            x: f32::NAN,
            y: 0.0,
            z: 0.0,
        });
        assert!(
            from_transform(&t)
                .unwrap_err()
                .to_string()
                .contains("world.translation")
        );
    }
}
