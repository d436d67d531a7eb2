//! One wire command resolved against a character's asset: which layer, which op, and the
//! names it uses (clips, markers, morph targets, IK stages, blend spaces) turned into indices.

use rigstream_anim::LoopMode;
use rigstream_proto::v1 as pb;
use rigstream_sim::{CharacterAsset, Command, Easing, LayerOp, Queued};

use crate::Result;
use crate::error::bad;
use crate::ragdoll::ragdoll;
use crate::ranges::{duration, finite, from_vec3};
use crate::transform::from_transform;

/// The easing curve of a wire enum value (unset: linear).
///
/// # Errors
/// [`ApiError::InvalidField`](crate::ApiError::InvalidField) for an unknown value.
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
/// [`ApiError::InvalidField`](crate::ApiError::InvalidField) for an unknown value.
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
/// [`ApiError::InvalidField`](crate::ApiError::InvalidField) listing the clips.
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
/// [`ApiError::InvalidField`](crate::ApiError::InvalidField) naming the field.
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
}
