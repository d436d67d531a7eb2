//! [`Take`]: a clip sampled at a fixed rate into one local pose per frame, the form every
//! filter reads and writes, and back into a clip.

use rigstream_anim::glam::{Quat, Vec3};
use rigstream_anim::{
    Clip, Interpolation, SamplingCursor, Skeleton, Track, Transform, sample_clip,
};

use crate::MocapError;

/// The most frames a take may hold (10 minutes at 120 Hz).
pub const MAX_FRAMES: usize = 72_000;
/// The most joint-frames a take may hold (frames × joints: 10 minutes at 120 Hz of a
/// 55-joint rig, about 160 MB of transforms), so one request cannot ask for gigabytes.
pub const MAX_JOINT_FRAMES: usize = 4_000_000;

/// A take: one local pose per frame at `rate_hz`, frame 0 at time 0.
#[derive(Debug, Clone, PartialEq)]
pub struct Take {
    /// The skeleton the poses fit.
    pub skeleton: Skeleton,
    /// Frames a second.
    pub rate_hz: f32,
    /// Frame-major local poses, one transform per joint.
    pub frames: Vec<Vec<Transform>>,
}

impl Take {
    /// `clip` sampled on `skeleton` every `1 / rate_hz` seconds from 0 to its end (the last
    /// frame at or before the end).
    ///
    /// # Errors
    /// [`MocapError::BadParameter`] for a rate outside 1..=1000 Hz or a clip longer than
    /// [`MAX_FRAMES`] at that rate; [`MocapError::Anim`] when the clip does not fit.
    pub fn from_clip(skeleton: &Skeleton, clip: &Clip, rate_hz: f32) -> Result<Self, MocapError> {
        if !(1.0..=1000.0).contains(&rate_hz) {
            return Err(MocapError::BadParameter {
                parameter: "rate_hz".into(),
                value: rate_hz as f64,
                range: "1..=1000".into(),
            });
        }
        let count = (clip.duration() as f64 * rate_hz as f64 + 1e-4).floor() as usize + 1;
        if count > MAX_FRAMES || count.saturating_mul(skeleton.joint_count()) > MAX_JOINT_FRAMES {
            return Err(MocapError::BadParameter {
                parameter: "rate_hz".into(),
                value: rate_hz as f64,
                range: format!(
                    "at most {MAX_FRAMES} frames and {MAX_JOINT_FRAMES} joint-frames over the clip's {} s of {} joints",
                    clip.duration(),
                    skeleton.joint_count()
                ),
            });
        }
        let mut cursor = SamplingCursor::new(clip);
        let mut morph = skeleton.default_morph_weights();
        let mut frames = Vec::with_capacity(count);
        for f in 0..count {
            let mut pose = skeleton.rest_pose().to_vec();
            let t = (f as f64 / rate_hz as f64) as f32;
            sample_clip(clip, skeleton, t, &mut cursor, &mut pose, &mut morph)?;
            frames.push(pose);
        }
        Ok(Self {
            skeleton: skeleton.clone(),
            rate_hz,
            frames,
        })
    }

    /// Frames in the take.
    pub fn frame_count(&self) -> usize {
        self.frames.len()
    }

    /// Seconds from the first frame to the last.
    pub fn duration(&self) -> f32 {
        self.frames.len().saturating_sub(1) as f32 / self.rate_hz
    }

    /// The take as a clip: a linear track per joint for translation, rotation and scale,
    /// one key per frame; a channel that never leaves the rest pose gets no track.
    ///
    /// # Errors
    /// [`MocapError::TooShort`] for an empty take, [`MocapError::Anim`] for non-finite values.
    pub fn to_clip(&self, name: &str) -> Result<Clip, MocapError> {
        if self.frames.is_empty() {
            return Err(MocapError::TooShort {
                what: "a clip".into(),
                frames: 0,
                needed: 1,
            });
        }
        let times: Vec<f32> = (0..self.frames.len())
            .map(|f| (f as f64 / self.rate_hz as f64) as f32)
            .collect();
        let rest = self.skeleton.rest_pose();
        let (mut ts, mut rs, mut ss) = (Vec::new(), Vec::new(), Vec::new());
        for (j, r) in rest.iter().enumerate() {
            let col = |get: &dyn Fn(&Transform) -> [f32; 4]| -> Option<Vec<[f32; 4]>> {
                let values: Vec<[f32; 4]> = self.frames.iter().map(|p| get(&p[j])).collect();
                values.iter().any(|v| *v != get(r)).then_some(values)
            };
            let label = |what: &str| format!("{what} of {}", self.skeleton.names()[j]);
            if let Some(v) = col(&|t| t.translation.extend(0.0).to_array()) {
                let v = v.iter().map(|a| Vec3::new(a[0], a[1], a[2])).collect();
                ts.push(Track::new(
                    j as u16,
                    Interpolation::Linear,
                    times.clone(),
                    v,
                    1,
                    &label("translation"),
                )?);
            }
            if let Some(v) = col(&|t| t.rotation.to_array()) {
                let v = v.iter().map(|a| Quat::from_array(*a)).collect();
                rs.push(Track::new(
                    j as u16,
                    Interpolation::Linear,
                    times.clone(),
                    v,
                    1,
                    &label("rotation"),
                )?);
            }
            if let Some(v) = col(&|t| t.scale.extend(0.0).to_array()) {
                let v = v.iter().map(|a| Vec3::new(a[0], a[1], a[2])).collect();
                ss.push(Track::new(
                    j as u16,
                    Interpolation::Linear,
                    times.clone(),
                    v,
                    1,
                    &label("scale"),
                )?);
            }
        }
        let n = self.skeleton.joint_count();
        let slots = self.skeleton.morph_slots().len();
        Ok(Clip::new(
            name.to_string(),
            ts,
            rs,
            ss,
            Vec::new(),
            n,
            slots,
        )?)
    }

    /// Joint `j`'s rotation in every frame.
    pub fn rotations(&self, j: usize) -> Vec<Quat> {
        self.frames.iter().map(|p| p[j].rotation).collect()
    }

    /// Joint `j`'s translation in every frame.
    pub fn translations(&self, j: usize) -> Vec<Vec3> {
        self.frames.iter().map(|p| p[j].translation).collect()
    }

    /// The index of the joint named `name`, or [`MocapError::UnknownJoint`] naming `parameter`.
    ///
    /// # Errors
    /// [`MocapError::UnknownJoint`].
    pub fn joint(&self, name: &str, parameter: &str) -> Result<usize, MocapError> {
        self.skeleton
            .find(name)
            .ok_or_else(|| MocapError::UnknownJoint {
                parameter: parameter.into(),
                joint: name.into(),
            })
    }
}
