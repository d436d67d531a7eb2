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
    let layered_asset = Arc::new(layered_asset(sk, clips, neck, head, a)?);
    let plain_asset = Arc::new(CharacterAsset::new(
        "plain".into(),
        sk.clone(),
        clips.to_vec(),
        vec![LayerDef::default()],
        None,
    )?);
    let plain = plain_world(&plain_asset, a)?;
    let layered = layered_world(&layered_asset, a)?;
    Ok((plain, layered))
}

/// The layered crowd's asset: a base layer with the gait blend space (`walk` to `run`), a
/// head layer masked to the subtree of `neck`, and look-at IK on `head`.
fn layered_asset(
    sk: &Skeleton,
    clips: &[Clip],
    neck: usize,
    head: u16,
    a: CrowdSpec,
) -> Result<CharacterAsset, SimError> {
    let head_name = sk.names()[neck].clone();
    let mask = Arc::new(
        JointMask::from_subtrees(sk, &[head_name.as_str()])
            .map_err(|e| SimError::Definition(e.to_string()))?,
    );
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
            points: vec![(a.walk, [1.0, 0.0]), (a.run, [3.0, 0.0])],
        }
        .sorted(),
    );
    c.ik.push(IkChain::LookAt {
        name: "look".into(),
        joint: head,
        forward: Vec3::Y,
        max_angle: 0.8,
    });
    Ok(c)
}

/// Where character `i` stands: rows of 100, 2 m apart, each turned a little more.
fn place(i: u32) -> Transform {
    Transform {
        translation: Vec3::new((i % 100) as f32 * 2.0, 0.0, (i / 100) as f32 * 2.0),
        rotation: Quat::from_rotation_y(i as f32 * 0.37),
        scale: Vec3::ONE,
    }
}

/// Same characters, single clip, no layers: `walk` looping, each a little further in.
fn plain_world(asset: &Arc<CharacterAsset>, a: CrowdSpec) -> Result<World, SimError> {
    let mut plain = World::new(60, a.threads)?;
    for i in 0..a.count {
        let id = plain.spawn(asset.clone(), place(i));
        plain.apply(id, Command::play_looping(a.walk))?;
        plain.apply(
            id,
            Command::Layer {
                layer: 0,
                op: LayerOp::Seek(i as f32 * 0.013),
            },
        )?;
    }
    Ok(plain)
}

/// Every character on the gait blend space with its parameter ramping across over
/// `a.seconds`, the `survey` overlay at 0.7 on the head layer, and every tenth looking at a
/// point beside it.
fn layered_world(asset: &Arc<CharacterAsset>, a: CrowdSpec) -> Result<World, SimError> {
    let mut layered = World::new(60, a.threads)?;
    for i in 0..a.count {
        let id = layered.spawn(asset.clone(), place(i));
        let p = 1.0 + 2.0 * ((i * 7919) % 100) as f32 / 100.0;
        let ops = [
            (
                0,
                LayerOp::PlaySpace {
                    space: 0,
                    fade: 0.0,
                    easing: Easing::Linear,
                    param: [p, 0.0],
                },
            ),
            (
                0,
                LayerOp::SetParam {
                    param: [4.0 - p, 0.0],
                    duration: a.seconds,
                    easing: Easing::SineInOut,
                },
            ),
            (
                1,
                LayerOp::Play {
                    clip: a.survey,
                    fade: 0.0,
                    easing: Easing::Linear,
                    mode: LoopMode::Loop,
                },
            ),
            (
                1,
                LayerOp::Weight {
                    weight: 0.7,
                    duration: 0.0,
                    easing: Easing::Linear,
                },
            ),
        ];
        for (layer, op) in ops {
            layered.apply(id, Command::Layer { layer, op })?;
        }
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
    Ok(layered)
}
