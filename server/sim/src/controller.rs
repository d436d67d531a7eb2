//! The animation controller: layers with weights and masks, each playing clips or blend
//! spaces with fades; play, crossfade, queue (at a clip's end or a marker), stop, speed,
//! seek, loop modes, weight ramps; events with sub-tick times; morph weights set or ramped by
//! command; root motion extraction.
//!
//! This file holds the state and the layer operations; the step is in `advance.rs`, the
//! pose in `evaluate.rs`, which shapes of pose the Evaluate stage batches in `shape.rs`.

use std::collections::{HashMap, VecDeque};
use std::hash::{BuildHasherDefault, Hasher};

use rigstream_anim::glam::Vec3;
use rigstream_anim::{LoopMode, Playhead, PoseSoa, SamplingCursor, Transform};

use crate::SimError;
use crate::character_asset::CharacterAsset;
use crate::easing::Easing;
use crate::error::{finite, non_negative};
use crate::event::{Event, EventKind, NO_CLIP};
use crate::ramp::Ramp;

mod advance;
mod evaluate;
mod shape;
mod state_words;

/// A clip waiting on a layer for the current clip to end (or reach a marker).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Queued {
    /// The clip to start.
    pub clip: u16,
    /// Crossfade length in seconds.
    pub fade: f32,
    /// Crossfade curve.
    pub easing: Easing,
    /// Loop mode of the queued clip.
    pub mode: LoopMode,
    /// Start when the current clip reaches this marker (a name index,
    /// [`CharacterAsset::marker_names`]) instead of its end.
    pub at_marker: Option<u16>,
}

/// An operation on one layer.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum LayerOp {
    /// Start `clip`, fading it in over `fade` seconds while everything else on the layer
    /// fades out (0: cut).
    Play {
        /// Clip index.
        clip: u16,
        /// Fade length, seconds.
        fade: f32,
        /// Fade curve.
        easing: Easing,
        /// Loop mode.
        mode: LoopMode,
    },
    /// Start blend space `space` at parameter `param`, fading like `Play`.
    PlaySpace {
        /// Blend space index.
        space: u16,
        /// Fade length, seconds.
        fade: f32,
        /// Fade curve.
        easing: Easing,
        /// Initial parameter.
        param: [f32; 2],
    },
    /// Move the layer's blend-space parameter to `param` over `duration`.
    SetParam {
        /// Target parameter.
        param: [f32; 2],
        /// Ramp length, seconds.
        duration: f32,
        /// Ramp curve.
        easing: Easing,
    },
    /// Start a clip when the current one ends or reaches a marker.
    Queue(Queued),
    /// Fade everything on the layer out.
    Stop {
        /// Fade length, seconds.
        fade: f32,
        /// Fade curve.
        easing: Easing,
    },
    /// Playback speed of the layer (1 = authored, negative = backwards).
    Speed(f32),
    /// Jump the newest clip to a playback time, seconds.
    Seek(f32),
    /// Ramp the layer's weight.
    Weight {
        /// Target weight.
        weight: f32,
        /// Ramp length, seconds.
        duration: f32,
        /// Ramp curve.
        easing: Easing,
    },
}

#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
enum Source {
    Clip {
        clip: u16,
        head: Playhead,
    },
    Space {
        space: u16,
        param: [Ramp; 2],
        phase: f32,
        dominant: u16,
    },
}

#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
struct Entry {
    source: Source,
    weight: Ramp,
    fading_out: bool,
}

/// One controller layer's live state.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Layer {
    /// The layer's weight.
    pub weight: Ramp,
    /// Playback speed of its clips.
    pub speed: f32,
    entries: Vec<Entry>,
    queue: VecDeque<Queued>,
}

/// A character's controller.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Controller {
    /// Layers, as the asset defines them.
    pub layers: Vec<Layer>,
    /// Morph weights set by command (they override the clips' values while set).
    pub morph_override: Vec<Option<Ramp>>,
    /// Reused buffer for blend-space weights (no allocation per tick).
    #[serde(skip)]
    scratch_weights: Vec<f32>,
}

/// Per-thread buffers for pose evaluation (not part of any character's state).
#[derive(Debug, Default)]
pub struct EvalScratch {
    poses: Vec<Vec<Transform>>,
    morphs: Vec<Vec<f32>>,
    layer_pose: Vec<Transform>,
    layer_morph: Vec<f32>,
    point_pose: Vec<Transform>,
    point_morph: Vec<f32>,
    blend_scratch: Vec<f32>,
    weights: Vec<f32>,
    space_weights: Vec<f32>,
    cursors: Cursors,
    /// Blend-space points sampled and lerped on planes (see [`Controller::evaluate`]).
    plane_acc: PoseSoa,
    plane_point: PoseSoa,
}

/// Key cursors per (asset address, clip), hashed by [`KeyHasher`].
type Cursors = HashMap<(usize, u16), SamplingCursor, BuildHasherDefault<KeyHasher>>;

/// One multiply per word: the cursor keys are addresses and clip indices the server made,
/// not input an outsider chooses, so SipHash's flooding resistance buys nothing here.
#[derive(Debug, Default, Clone, Copy)]
struct KeyHasher(u64);

impl Hasher for KeyHasher {
    fn write(&mut self, bytes: &[u8]) {
        for b in bytes {
            self.write_u64(u64::from(*b));
        }
    }

    fn write_u64(&mut self, n: u64) {
        self.0 = (self.0.rotate_left(5) ^ n).wrapping_mul(0x517c_c1b7_2722_0a95);
    }

    fn write_usize(&mut self, n: usize) {
        self.write_u64(n as u64);
    }

    fn write_u16(&mut self, n: u16) {
        self.write_u64(u64::from(n));
    }

    fn finish(&self) -> u64 {
        self.0
    }
}

/// The operations of [`LayerOp`] on one layer, each validating its values before it
/// changes anything.
impl Layer {
    /// [`LayerOp::Play`]: `clip` from its start (its end when the layer plays backwards),
    /// fading in over `fade`.
    fn play(
        &mut self,
        asset: &CharacterAsset,
        clip: u16,
        fade: f32,
        easing: Easing,
        mode: LoopMode,
    ) -> Result<(), SimError> {
        clip_ok(asset, clip)?;
        let fade = non_negative("fade", fade)?;
        let d = asset.clips[clip as usize].duration();
        let mut head = Playhead::new(d, mode);
        head.speed = self.speed;
        if self.speed < 0.0 {
            head.seek(d);
        }
        start_entry(self, Source::Clip { clip, head }, fade, easing);
        Ok(())
    }

    /// [`LayerOp::PlaySpace`]: blend space `space` at `param`, fading in over `fade`;
    /// returns its dominant clip there.
    fn play_space(
        &mut self,
        asset: &CharacterAsset,
        space: u16,
        fade: f32,
        easing: Easing,
        param: [f32; 2],
    ) -> Result<u16, SimError> {
        let bs = asset
            .blend_spaces
            .get(space as usize)
            .ok_or_else(|| SimError::Definition(format!("blend space {space} does not exist")))?;
        let fade = non_negative("fade", fade)?;
        let param = blend_param(param)?;
        let mut w = Vec::new();
        bs.weights(param, &mut w);
        let dominant = dominant(bs, &w);
        let src = Source::Space {
            space,
            param: param.map(Ramp::constant),
            phase: 0.0,
            dominant,
        };
        start_entry(self, src, fade, easing);
        Ok(dominant)
    }

    /// [`LayerOp::SetParam`]: every blend space not fading out ramps to `param`.
    fn set_param(
        &mut self,
        param: [f32; 2],
        duration: f32,
        easing: Easing,
    ) -> Result<(), SimError> {
        let duration = non_negative("duration", duration)?;
        let param = blend_param(param)?;
        for e in self.entries.iter_mut().filter(|e| !e.fading_out) {
            if let Source::Space { param: p, .. } = &mut e.source {
                for (r, v) in p.iter_mut().zip(param) {
                    *r = r.retarget(v, duration, easing);
                }
            }
        }
        Ok(())
    }

    /// [`LayerOp::Stop`]: the queue cleared and every entry fading out over `fade`.
    fn stop(&mut self, fade: f32, easing: Easing) -> Result<(), SimError> {
        let fade = non_negative("fade", fade)?;
        self.queue.clear();
        for e in &mut self.entries {
            e.weight = e.weight.retarget(0.0, fade, easing);
            e.fading_out = true;
        }
        Ok(())
    }

    /// [`LayerOp::Speed`]: the layer's speed, and every clip's playhead with it.
    fn set_speed(&mut self, s: f32) -> Result<(), SimError> {
        let s = finite("speed", s)?;
        self.speed = s;
        for e in &mut self.entries {
            if let Source::Clip { head, .. } = &mut e.source {
                head.speed = s;
            }
        }
        Ok(())
    }

    /// [`LayerOp::Seek`]: the newest entry not fading out to clip time `t` (a blend space's
    /// phase to `t`).
    fn seek(&mut self, t: f32) -> Result<(), SimError> {
        let t = finite("seek time", t)?;
        if let Some(e) = self.entries.iter_mut().rev().find(|e| !e.fading_out) {
            match &mut e.source {
                Source::Clip { head, .. } => head.seek(t),
                Source::Space { phase, .. } => *phase = t,
            }
        }
        Ok(())
    }
}

/// [`SimError::UnknownClip`] unless the asset has clip `c`.
fn clip_ok(asset: &CharacterAsset, c: u16) -> Result<(), SimError> {
    if (c as usize) < asset.clips.len() {
        Ok(())
    } else {
        Err(SimError::UnknownClip {
            clip: c as usize,
            count: asset.clips.len(),
        })
    }
}

/// A blend-space parameter, both coordinates finite.
fn blend_param(param: [f32; 2]) -> Result<[f32; 2], SimError> {
    Ok([
        finite("blend parameter", param[0])?,
        finite("blend parameter", param[1])?,
    ])
}

impl Controller {
    /// A controller with the asset's layers, all empty and at weight 1.
    pub fn new(asset: &CharacterAsset) -> Self {
        Self {
            layers: asset
                .layers
                .iter()
                .map(|_| Layer {
                    weight: Ramp::constant(1.0),
                    speed: 1.0,
                    entries: Vec::new(),
                    queue: VecDeque::new(),
                })
                .collect(),
            morph_override: vec![None; asset.skeleton.morph_weight_count()],
            scratch_weights: Vec::new(),
        }
    }

    /// Heap bytes of the controller's live state (entries and queues).
    pub fn live_bytes(&self) -> usize {
        self.layers
            .iter()
            .map(|l| {
                l.entries.capacity() * std::mem::size_of::<Entry>()
                    + l.queue.capacity() * std::mem::size_of::<Queued>()
            })
            .sum()
    }

    /// Whether a layer has anything playing.
    pub fn is_playing(&self, layer: usize) -> bool {
        self.layers
            .get(layer)
            .is_some_and(|l| !l.entries.is_empty())
    }

    /// The newest clip of a layer and its clip time.
    pub fn current_clip(&self, asset: &CharacterAsset, layer: usize) -> Option<(u16, f32)> {
        let l = self.layers.get(layer)?;
        l.entries
            .iter()
            .rev()
            .find(|e| !e.fading_out)
            .map(|e| match &e.source {
                Source::Clip { clip, head } => (*clip, head.clip_time()),
                Source::Space { space, phase, .. } => {
                    let bs = &asset.blend_spaces[*space as usize];
                    let c = bs.points.first().map_or(0, |p| p.0);
                    (c, phase.fract() * asset.clips[c as usize].duration())
                }
            })
    }

    /// Applies an operation to `layer` at the start of `tick`.
    ///
    /// # Errors
    /// [`SimError::UnknownLayer`], [`SimError::UnknownClip`], [`SimError::BadValue`] or
    /// [`SimError::Definition`] (an unknown blend space or marker); nothing changes then.
    pub fn apply(
        &mut self,
        asset: &CharacterAsset,
        layer: usize,
        op: LayerOp,
        tick: u64,
        character: u32,
        events: &mut Vec<Event>,
    ) -> Result<(), SimError> {
        let count = self.layers.len();
        let l = self
            .layers
            .get_mut(layer)
            .ok_or(SimError::UnknownLayer { layer, count })?;
        let started = |clip: u16| Event {
            tick,
            sub_tick: 0.0,
            character,
            layer: layer as u8,
            kind: EventKind::ClipStarted,
            clip,
            marker: 0,
        };
        match op {
            LayerOp::Play {
                clip,
                fade,
                easing,
                mode,
            } => {
                l.play(asset, clip, fade, easing, mode)?;
                events.push(started(clip));
            }
            LayerOp::PlaySpace {
                space,
                fade,
                easing,
                param,
            } => {
                let dominant = l.play_space(asset, space, fade, easing, param)?;
                events.push(started(dominant));
            }
            LayerOp::SetParam {
                param,
                duration,
                easing,
            } => l.set_param(param, duration, easing)?,
            LayerOp::Queue(q) => {
                clip_ok(asset, q.clip)?;
                non_negative("fade", q.fade)?;
                l.queue.push_back(q);
            }
            LayerOp::Stop { fade, easing } => l.stop(fade, easing)?,
            LayerOp::Speed(s) => l.set_speed(s)?,
            LayerOp::Seek(t) => l.seek(t)?,
            LayerOp::Weight {
                weight,
                duration,
                easing,
            } => {
                let weight = finite("layer weight", weight)?;
                let duration = non_negative("duration", duration)?;
                l.weight = l.weight.retarget(weight, duration, easing);
            }
        }
        Ok(())
    }

    /// Sets (or with `None`, releases) a morph weight, ramping from its current value.
    ///
    /// # Errors
    /// [`SimError::UnknownMorph`] or [`SimError::BadValue`].
    pub fn set_morph(
        &mut self,
        index: usize,
        target: Option<(f32, f32, Easing)>,
        current: f32,
    ) -> Result<(), SimError> {
        let count = self.morph_override.len();
        let slot = self
            .morph_override
            .get_mut(index)
            .ok_or(SimError::UnknownMorph { index, count })?;
        *slot = match target {
            None => None,
            Some((w, duration, easing)) => {
                let w = finite("morph weight", w)?;
                let duration = non_negative("duration", duration)?;
                let from = slot.map_or(current, |r| r.value());
                Some(Ramp::constant(from).retarget(w, duration, easing))
            }
        };
        Ok(())
    }

    /// Advances morph ramps (part of [`Controller::advance`]'s tick).
    pub fn advance_morphs(&mut self, dt: f32, tick: u64, character: u32, events: &mut Vec<Event>) {
        for (i, r) in self.morph_override.iter_mut().enumerate() {
            if let Some(r) = r
                && let Some(f) = r.advance(dt)
            {
                events.push(Event {
                    tick,
                    sub_tick: f,
                    character,
                    layer: u8::MAX,
                    kind: EventKind::FadeFinished,
                    clip: NO_CLIP,
                    marker: i as u16,
                });
            }
        }
    }
}

fn dominant(bs: &crate::blend_space::BlendSpace, w: &[f32]) -> u16 {
    let mut best = 0;
    for (i, v) in w.iter().enumerate() {
        if *v > w[best] {
            best = i;
        }
    }
    bs.points.get(best).map_or(NO_CLIP, |p| p.0)
}

fn start_entry(l: &mut Layer, source: Source, fade: f32, easing: Easing) {
    for e in &mut l.entries {
        if !e.fading_out {
            e.weight = e.weight.retarget(0.0, fade, easing);
            e.fading_out = true;
        }
    }
    let weight = if fade > 0.0 {
        Ramp::constant(0.0).retarget(1.0, fade, easing)
    } else {
        Ramp::constant(1.0)
    };
    l.entries.push(Entry {
        source,
        weight,
        fading_out: false,
    });
    if fade <= 0.0 {
        l.entries.retain(|e| !e.fading_out);
    }
}

/// World-space position helper for tests and IK targets.
pub fn world_point(world: &Transform, p: Vec3) -> Vec3 {
    world.translation + world.rotation * (world.scale * p)
}
