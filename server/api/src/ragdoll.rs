//! A wire ragdoll command resolved against the character's asset and its ragdoll.

use rigstream_proto::v1 as pb;
use rigstream_sim::CharacterAsset;

use crate::Result;
use crate::command::clip;
use crate::error::bad;
use crate::ranges::{duration, finite, from_vec3};

/// A wire ragdoll command against the character's asset.
pub(crate) fn ragdoll(
    asset: &CharacterAsset,
    r: &pb::Ragdoll,
) -> Result<rigstream_sim::RagdollCommand> {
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
