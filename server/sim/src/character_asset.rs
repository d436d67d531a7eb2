//! What characters of one kind share: skeleton, clips, markers, layer definitions, blend
//! spaces, IK chains, and per-clip data precomputed once (additive references, root tracks).

use std::sync::Arc;

use rigstream_anim::glam::{Quat, Vec3};
use rigstream_anim::{Clip, JointMask, PoseSoa, SamplingCursor, Skeleton, Transform, sample_clip};

use crate::SimError;
use crate::blend_space::BlendSpace;
use crate::ik::IkChain;
use crate::root_motion::{RootTrack, yaw_of};

/// How a layer combines with the layers below it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LayerKind {
    /// Replaces the pose below, by the layer weight (times the mask per joint).
    #[default]
    Override,
    /// Adds its clips' offsets from their first frame (an authored additive: a limp, a breath).
    Additive,
}

/// A controller layer's fixed definition.
#[derive(Debug, Clone, Default)]
pub struct LayerDef {
    /// Name (scenarios refer to layers by name).
    pub name: String,
    /// Override or additive.
    pub kind: LayerKind,
    /// Joints the layer affects (all when `None`).
    pub mask: Option<Arc<JointMask>>,
    /// Sync group: the layer's clips follow the base layer's normalised phase (so feet and
    /// arms stay in step across clips of different lengths) instead of their own clocks.
    pub sync: bool,
}

/// Everything characters of one kind share.
#[derive(Debug)]
pub struct CharacterAsset {
    /// Name.
    pub name: String,
    /// Skeleton (with morph slots).
    pub skeleton: Skeleton,
    /// Clips.
    pub clips: Vec<Clip>,
    /// Marker names; markers refer to them by index (the same name is the same marker in
    /// every clip, so "queue at marker `left_foot`" works whatever clip is playing).
    pub marker_names: Vec<String>,
    /// Markers per clip: (name index, time), sorted by time.
    pub markers: Vec<Vec<(u16, f32)>>,
    /// Morph target names, one per morph weight (may be empty: then `weight{i}`).
    pub morph_names: Vec<String>,
    /// Controller layers (index 0 is the base layer).
    pub layers: Vec<LayerDef>,
    /// Blend spaces.
    pub blend_spaces: Vec<BlendSpace>,
    /// IK chains (applied after the controller, in order).
    pub ik: Vec<IkChain>,
    /// The root-motion joint, when root motion is extracted.
    pub root_joint: Option<u16>,
    /// The ragdoll, when the asset has one.
    pub ragdoll: Option<Arc<rigstream_physics::RagdollDef>>,
    /// Each clip's first frame: the reference of additive layers.
    pub(crate) references: Vec<Vec<Transform>>,
    /// Each clip's root joint trajectory (when `root_joint` is set).
    pub(crate) root_tracks: Vec<RootTrack>,
    /// The skeleton's rest pose in planes, for the plane jobs (characters share assets behind
    /// an `Arc`, so this cannot go stale).
    pub(crate) rest_planes: PoseSoa,
}

impl CharacterAsset {
    /// Builds the shared data. `root_joint` (if any) is the joint whose horizontal motion and
    /// yaw move the character (root motion).
    ///
    /// # Errors
    /// [`SimError::Definition`] when a layer list is empty, a marker is outside its clip, or
    /// the root joint does not exist; [`SimError::Anim`] when a clip does not fit.
    pub fn new(
        name: String,
        skeleton: Skeleton,
        clips: Vec<Clip>,
        layers: Vec<LayerDef>,
        root_joint: Option<u16>,
    ) -> Result<Self, SimError> {
        if layers.is_empty() {
            return Err(SimError::Definition(format!(
                "{name}: a character needs at least one layer"
            )));
        }
        if let Some(r) = root_joint
            && r as usize >= skeleton.joint_count()
        {
            return Err(SimError::Definition(format!(
                "{name}: root joint {r} does not exist"
            )));
        }
        let mut references = Vec::with_capacity(clips.len());
        let mut root_tracks = Vec::with_capacity(clips.len());
        let mut pose = vec![Transform::IDENTITY; skeleton.joint_count()];
        let mut morph = vec![0.0; skeleton.morph_weight_count()];
        for clip in &clips {
            let mut cursor = SamplingCursor::new(clip);
            sample_clip(clip, &skeleton, 0.0, &mut cursor, &mut pose, &mut morph)?;
            references.push(pose.clone());
            root_tracks.push(match root_joint {
                Some(r) => RootTrack::sample(clip, &skeleton, r as usize)?,
                None => RootTrack::default(),
            });
        }
        let rest_planes = PoseSoa::from_pose(skeleton.rest_pose());
        let mut asset = Self {
            name,
            skeleton,
            marker_names: Vec::new(),
            morph_names: Vec::new(),
            markers: vec![Vec::new(); clips.len()],
            clips,
            layers,
            blend_spaces: Vec::new(),
            ik: Vec::new(),
            root_joint,
            ragdoll: None,
            references,
            root_tracks,
            rest_planes,
        };
        for c in 0..asset.clips.len() {
            for (n, t) in asset.clips[c].markers.clone() {
                asset.add_marker(c, &n, t)?;
            }
        }
        Ok(asset)
    }

    /// Adds a marker to a clip.
    ///
    /// # Errors
    /// [`SimError::UnknownClip`] or [`SimError::Definition`] for a time outside the clip.
    pub fn add_marker(&mut self, clip: usize, name: &str, time: f32) -> Result<(), SimError> {
        let c = self.clips.get(clip).ok_or(SimError::UnknownClip {
            clip,
            count: self.clips.len(),
        })?;
        if !(time.is_finite() && (0.0..=c.duration()).contains(&time)) {
            return Err(SimError::Definition(format!(
                "marker {name} at {time} s is outside clip {} (0..{} s)",
                c.name,
                c.duration()
            )));
        }
        let id = match self.marker_names.iter().position(|n| n == name) {
            Some(i) => i,
            None => {
                self.marker_names.push(name.to_owned());
                self.marker_names.len() - 1
            }
        };
        let m = &mut self.markers[clip];
        m.push((id as u16, time));
        m.sort_by(|a, b| a.1.total_cmp(&b.1));
        Ok(())
    }

    /// Makes the rest pose the reference of `clip` when it plays on an additive layer (for
    /// authored offsets: a one-key clip then adds exactly its difference from the rest pose).
    ///
    /// # Errors
    /// [`SimError::UnknownClip`].
    pub fn use_rest_as_reference(&mut self, clip: usize) -> Result<(), SimError> {
        let count = self.clips.len();
        let r = self
            .references
            .get_mut(clip)
            .ok_or(SimError::UnknownClip { clip, count })?;
        r.copy_from_slice(self.skeleton.rest_pose());
        Ok(())
    }

    /// A clip's index by name (or decimal index).
    pub fn find_clip(&self, key: &str) -> Option<usize> {
        self.clips
            .iter()
            .position(|c| c.name == key)
            .or_else(|| key.parse::<usize>().ok().filter(|&i| i < self.clips.len()))
    }

    /// A layer's index by name.
    pub fn find_layer(&self, name: &str) -> Option<usize> {
        self.layers.iter().position(|l| l.name == name)
    }

    /// A marker's name index.
    pub fn find_marker(&self, name: &str) -> Option<usize> {
        self.marker_names.iter().position(|n| n == name)
    }

    /// The in-place root of a clip at its start: translation (x, z) and yaw to hold the root at.
    pub(crate) fn root_start(&self, clip: usize) -> (Vec3, f32) {
        let r = &self.references[clip][self.root_joint.unwrap_or(0) as usize];
        (r.translation, yaw_of(r.rotation))
    }
}

/// Replaces the horizontal translation and yaw of `t` with the clip start's (in-place).
pub(crate) fn hold_in_place(t: &mut Transform, start: (Vec3, f32)) {
    let yaw = yaw_of(t.rotation);
    t.rotation = (Quat::from_rotation_y(start.1 - yaw) * t.rotation).normalize();
    t.translation.x = start.0.x;
    t.translation.z = start.0.z;
}
