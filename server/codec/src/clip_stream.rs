//! Building a stream from a clip: which channels a clip animates, and sampling it at a
//! fixed rate through an [`Encoder`].

use std::sync::Arc;

use rigstream_anim::{Clip, SamplingCursor, Skeleton, Transform, sample_clip};

use crate::CodecError;
use crate::encoder::{Encoder, PoseRef};
use crate::layout::{Channels, Layout, LayoutSpec, Profile};
use crate::stream_file::StreamFile;

/// Sampled poses: `(local joint transforms, morph weights)` per tick.
pub type SampledPoses = Vec<(Vec<Transform>, Vec<f32>)>;

/// Tolerance under which a key counts as equal to the rest value (a tenth of what the
/// encoder accepts for an uncoded channel, so sampled values between such keys pass).
const REST_TOLERANCE: f32 = 1e-7;

/// The channels of each joint that `clip` moves away from the rest pose.
pub fn channels_from_clip(skeleton: &Skeleton, clip: &Clip) -> Vec<Channels> {
    let rest = skeleton.rest_pose();
    let mut ch = vec![Channels::NONE; skeleton.joint_count()];
    for t in clip.translations() {
        let j = t.target() as usize;
        let r = rest[j].translation;
        if t.values()
            .iter()
            .any(|v| (*v - r).abs().max_element() > REST_TOLERANCE)
        {
            ch[j].translation = true;
        }
    }
    for t in clip.rotations() {
        let j = t.target() as usize;
        let r = rest[j].rotation;
        if t.values()
            .iter()
            .any(|v| crate::encoder::quat_distance(*v, r) > REST_TOLERANCE)
        {
            ch[j].rotation = true;
        }
    }
    for t in clip.scales() {
        let j = t.target() as usize;
        let r = rest[j].scale;
        if t.values()
            .iter()
            .any(|v| (*v - r).abs().max_element() > REST_TOLERANCE)
        {
            ch[j].scale = true;
        }
    }
    ch
}

/// The poses of `clip` sampled at `hz` from its start to its end (inclusive of the last
/// whole tick): `(local pose, morph weights)` per tick.
///
/// # Errors
/// [`CodecError::PoseMismatch`] when the clip does not fit the skeleton or `hz` is not
/// positive.
pub fn sample_at_rate(
    skeleton: &Skeleton,
    clip: &Clip,
    hz: f32,
) -> Result<SampledPoses, CodecError> {
    if !(hz.is_finite() && hz > 0.0) {
        return Err(CodecError::PoseMismatch(format!(
            "sample rate {hz} must be positive"
        )));
    }
    let ticks = (clip.duration() * hz).floor() as usize + 1;
    let mut cursor = SamplingCursor::new(clip);
    let mut out = Vec::with_capacity(ticks);
    for tick in 0..ticks {
        let mut pose = vec![Transform::IDENTITY; skeleton.joint_count()];
        let mut morph = vec![0.0; skeleton.morph_weight_count()];
        let t = tick as f32 / hz;
        sample_clip(clip, skeleton, t, &mut cursor, &mut pose, &mut morph)
            .map_err(|e| CodecError::PoseMismatch(e.to_string()))?;
        out.push((pose, morph));
    }
    Ok(out)
}

/// Encodes sampled poses into a stream file on a layout for `skeleton` with the channels
/// the poses use.
///
/// # Errors
/// Whatever [`Layout::build`] or [`Encoder::encode`] returns.
pub fn encode_poses(
    skeleton: &Skeleton,
    channels: &[Channels],
    poses: &[(Vec<Transform>, Vec<f32>)],
    hz: f32,
    profile: Profile,
    morph_names: Vec<String>,
) -> Result<StreamFile, CodecError> {
    let defaults = skeleton.default_morph_weights();
    let layout = Arc::new(Layout::build(
        &LayoutSpec {
            parents: skeleton.parents(),
            rest: skeleton.rest_pose(),
            channels,
            world: Channels::NONE,
            morph_defaults: &defaults,
            physics: false,
        },
        profile,
    )?);
    let mut enc = Encoder::new(layout.clone());
    let mut frames = Vec::with_capacity(poses.len());
    for (tick, (local, morph)) in poses.iter().enumerate() {
        let mut bytes = Vec::new();
        enc.encode(
            tick as u64,
            &PoseRef {
                world: Transform::IDENTITY,
                local,
                morph,
                physics: 0.0,
            },
            &mut bytes,
        )?;
        frames.push((tick as u64, bytes));
    }
    Ok(StreamFile {
        hz,
        joint_names: skeleton.names().to_vec(),
        morph_names,
        layout,
        frames,
    })
}
