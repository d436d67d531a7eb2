//! The benchmark crowd (used by `rigstream bench crowd` and the criterion bench): the same
//! characters twice — layered (a base blend space whose parameter ramps, a masked overlay,
//! look-at IK on every tenth) and plain (one clip on one layer).

use std::sync::Arc;

use rigstream_anim::glam::{Quat, Vec3};
use rigstream_anim::{Clip, JointMask, LoopMode, Skeleton, Transform};

use crate::{
    BlendSpace, CharacterAsset, Command, Easing, IkChain, LayerDef, LayerOp, SimError, World,
};

/// What the benchmark crowd is made of.
#[derive(Debug, Clone, Copy)]
pub struct CrowdSpec {
    /// Characters per world.
    pub count: u32,
    /// Seconds over which the blend-space parameter ramps.
    pub seconds: f32,
    /// Worker threads (0: one per core).
    pub threads: usize,
    /// Clip indices: the two ends of the blend space and the overlay clip.
    pub walk: u16,
    /// See `walk`.
    pub run: u16,
    /// See `walk`.
    pub survey: u16,
}

/// Builds `(plain, layered)` worlds of the same characters. `neck` roots the overlay's mask,
/// `head` is the look-at joint.
///
/// # Errors
/// [`SimError`] when the clips or joints do not fit the skeleton.
pub fn crowd_worlds(
    sk: &Skeleton,
    clips: &[Clip],
    neck: usize,
    head: u16,
    a: CrowdSpec,
) -> Result<(World, World), SimError> {
    let (walk, run, survey) = (a.walk, a.run, a.survey);
    let head_name = sk.names()[neck].clone();
    let look_joint = head;
    let mask = Arc::new(
        JointMask::from_subtrees(sk, &[head_name.as_str()])
            .map_err(|e| SimError::Definition(e.to_string()))?,
    );
    let layered_asset = {
        let mut c = CharacterAsset::new(
            "layered".into(),
            sk.clone(),
            clips.to_vec(),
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
        clips.to_vec(),
        vec![LayerDef::default()],
        None,
    )?);
    let place = |i: u32| Transform {
        translation: Vec3::new((i % 100) as f32 * 2.0, 0.0, (i / 100) as f32 * 2.0),
        rotation: Quat::from_rotation_y(i as f32 * 0.37),
        scale: Vec3::ONE,
    };
    // Same characters, single clip, no layers.
    let mut plain = World::new(60, a.threads)?;
    for i in 0..a.count {
        let id = plain.spawn(plain_asset.clone(), place(i));
        plain.apply(id, Command::play_looping(walk))?;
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
    Ok((plain, layered))
}
