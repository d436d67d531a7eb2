//! The animation controller: layers with weights and masks, each playing clips or blend
//! spaces with fades; play, crossfade, queue (at a clip's end or a marker), stop, speed,
//! seek, loop modes, weight ramps; events with sub-tick times; morph weights set or ramped by
//! command; root motion extraction.

use std::collections::{HashMap, VecDeque};
use std::hash::{BuildHasherDefault, Hasher};

use rigstream_anim::glam::Vec3;
use rigstream_anim::{
    BlendLayer, LoopMode, Playhead, PoseSoa, SamplingCursor, Transform, apply_additive,
    blend_poses, lerp_quat, lerp_soa, make_additive, sample_clip_masked, sample_clip_soa,
};

use crate::SimError;
use crate::character_asset::{CharacterAsset, LayerKind, hold_in_place};
use crate::easing::Easing;
use crate::error::{finite, non_negative};
use crate::event::{Event, EventKind, NO_CLIP};
use crate::ramp::Ramp;
use crate::root_motion::Planar;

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
    /// Blend-space points sampled and lerped on planes (see `Controller::evaluate`).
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
        let clip_ok = |c: u16| {
            if (c as usize) < asset.clips.len() {
                Ok(())
            } else {
                Err(SimError::UnknownClip {
                    clip: c as usize,
                    count: asset.clips.len(),
                })
            }
        };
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
                clip_ok(clip)?;
                let fade = non_negative("fade", fade)?;
                let d = asset.clips[clip as usize].duration();
                let mut head = Playhead::new(d, mode);
                head.speed = l.speed;
                if l.speed < 0.0 {
                    head.seek(d);
                }
                start_entry(l, Source::Clip { clip, head }, fade, easing);
                events.push(started(clip));
            }
            LayerOp::PlaySpace {
                space,
                fade,
                easing,
                param,
            } => {
                let bs = asset.blend_spaces.get(space as usize).ok_or_else(|| {
                    SimError::Definition(format!("blend space {space} does not exist"))
                })?;
                let fade = non_negative("fade", fade)?;
                let param = [
                    finite("blend parameter", param[0])?,
                    finite("blend parameter", param[1])?,
                ];
                let mut w = Vec::new();
                bs.weights(param, &mut w);
                let dominant = dominant(bs, &w);
                let src = Source::Space {
                    space,
                    param: param.map(Ramp::constant),
                    phase: 0.0,
                    dominant,
                };
                start_entry(l, src, fade, easing);
                events.push(started(dominant));
            }
            LayerOp::SetParam {
                param,
                duration,
                easing,
            } => {
                let duration = non_negative("duration", duration)?;
                let param = [
                    finite("blend parameter", param[0])?,
                    finite("blend parameter", param[1])?,
                ];
                for e in l.entries.iter_mut().filter(|e| !e.fading_out) {
                    if let Source::Space { param: p, .. } = &mut e.source {
                        for (r, v) in p.iter_mut().zip(param) {
                            *r = r.retarget(v, duration, easing);
                        }
                    }
                }
            }
            LayerOp::Queue(q) => {
                clip_ok(q.clip)?;
                non_negative("fade", q.fade)?;
                l.queue.push_back(q);
            }
            LayerOp::Stop { fade, easing } => {
                let fade = non_negative("fade", fade)?;
                l.queue.clear();
                for e in &mut l.entries {
                    e.weight = e.weight.retarget(0.0, fade, easing);
                    e.fading_out = true;
                }
            }
            LayerOp::Speed(s) => {
                let s = finite("speed", s)?;
                l.speed = s;
                for e in &mut l.entries {
                    if let Source::Clip { head, .. } = &mut e.source {
                        head.speed = s;
                    }
                }
            }
            LayerOp::Seek(t) => {
                let t = finite("seek time", t)?;
                if let Some(e) = l.entries.iter_mut().rev().find(|e| !e.fading_out) {
                    match &mut e.source {
                        Source::Clip { head, .. } => head.seek(t),
                        Source::Space { phase, .. } => *phase = t,
                    }
                }
            }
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

    /// Advances every layer by `dt` seconds of tick `tick`, appending events, and returns the
    /// base layer's root motion over the step (in the root's frame).
    pub fn advance(
        &mut self,
        asset: &CharacterAsset,
        dt: f32,
        tick: u64,
        character: u32,
        events: &mut Vec<Event>,
    ) -> Planar {
        let mut root = Planar::default();
        let mut root_w = 0.0;
        let mut weights = std::mem::take(&mut self.scratch_weights);
        // The base layer's phase in cycles over this step, for layers in its sync group.
        let mut sync: Option<(f32, f32)> = None;
        for (li, l) in self.layers.iter_mut().enumerate() {
            let synced = li > 0 && asset.layers[li].sync;
            let ev = |kind, sub_tick: f32, clip, marker| Event {
                tick,
                sub_tick,
                character,
                layer: li as u8,
                kind,
                clip,
                marker,
            };
            if let Some(f) = l.weight.advance(dt) {
                events.push(ev(EventKind::FadeFinished, f, NO_CLIP, 0));
            }
            let newest = l.entries.iter().rposition(|e| !e.fading_out);
            let mut trigger: Option<(f32, f32)> = None;
            for (ei, e) in l.entries.iter_mut().enumerate() {
                let fade_done = e.weight.advance(dt);
                let w = e.weight.value();
                match &mut e.source {
                    Source::Clip { clip, head } => {
                        let c = *clip;
                        let d = head.duration;
                        if synced && let Some((cf, ct)) = sync {
                            head.time = cf * d;
                            head.speed = if dt > 0.0 { (ct - cf) * d / dt } else { 0.0 };
                        }
                        let from = head.time;
                        let unclamped = from + dt * head.speed;
                        let step = head.advance(dt);
                        let to = head.time;
                        if li == 0 && Some(ei) == newest && d > 0.0 {
                            sync = Some((from / d, unclamped / d));
                        }
                        if synced {
                            head.speed = l.speed;
                        }
                        let span = unclamped - from;
                        let frac = |x: f32| {
                            if span != 0.0 {
                                ((x - from) / span).clamp(0.0, 1.0)
                            } else {
                                0.0
                            }
                        };
                        let mut boundary_hit: Option<f32> = None;
                        if head.mode != LoopMode::Once && d > 0.0 {
                            let (lo, hi) = (from.min(to), from.max(to));
                            let mut k = (lo / d).floor() + 1.0;
                            while k * d <= hi {
                                let b = k * d;
                                if b > lo {
                                    events.push(ev(EventKind::ClipLooped, frac(b), c, 0));
                                    boundary_hit.get_or_insert(b);
                                }
                                k += 1.0;
                            }
                        }
                        if step.ended {
                            let b = if head.speed >= 0.0 { d } else { 0.0 };
                            events.push(ev(EventKind::ClipEnded, frac(b), c, 0));
                            boundary_hit = Some(b);
                        }
                        let mut marker_hit: Vec<(u16, f32)> = Vec::new();
                        if d > 0.0 && head.mode != LoopMode::PingPong {
                            let (lo, hi) = if span >= 0.0 {
                                (from, unclamped)
                            } else {
                                (unclamped, from)
                            };
                            for (mi, mt) in asset.markers[c as usize].iter() {
                                let mi = *mi as usize;
                                let mut hits: Vec<f32> = Vec::new();
                                if head.mode == LoopMode::Loop {
                                    let mut k = ((lo - mt) / d).floor();
                                    while mt + k * d <= hi {
                                        let x = mt + k * d;
                                        if x > lo || (span < 0.0 && x >= lo && x < hi) {
                                            hits.push(x);
                                        }
                                        k += 1.0;
                                    }
                                } else if *mt > lo && *mt <= hi.min(d) {
                                    hits.push(*mt);
                                }
                                for x in hits {
                                    events.push(ev(
                                        EventKind::MarkerReached,
                                        frac(x),
                                        c,
                                        mi as u16,
                                    ));
                                    marker_hit.push((mi as u16, x));
                                }
                            }
                        }
                        if li == 0 && asset.root_joint.is_some() && w > 0.0 {
                            let looping = head.mode == LoopMode::Loop;
                            let delta = asset.root_tracks[c as usize].delta(from, to, d, looping);
                            root = Planar {
                                x: root.x + delta.x * w,
                                z: root.z + delta.z * w,
                                yaw: root.yaw + delta.yaw * w,
                            };
                            root_w += w;
                        }
                        if Some(ei) == newest
                            && let Some(q) = l.queue.front()
                        {
                            let hit = match q.at_marker {
                                Some(m) => {
                                    marker_hit.iter().find(|(mi, _)| *mi == m).map(|(_, x)| *x)
                                }
                                None => boundary_hit,
                            };
                            if let Some(x) = hit {
                                trigger = Some((frac(x), (unclamped - x).abs()));
                            }
                        }
                    }
                    Source::Space {
                        space,
                        param,
                        phase,
                        dominant: dom,
                    } => {
                        let bs = &asset.blend_spaces[*space as usize];
                        for r in param.iter_mut() {
                            r.advance(dt);
                        }
                        weights.clear();
                        bs.weights([param[0].value(), param[1].value()], &mut weights);
                        let period: f32 = bs
                            .points
                            .iter()
                            .zip(&weights)
                            .map(|((c, _), w)| w * asset.clips[*c as usize].duration())
                            .sum();
                        let from = *phase;
                        if period > 0.0 {
                            *phase += dt * l.speed / period;
                        }
                        let to = *phase;
                        if li == 0 && Some(ei) == newest {
                            sync = Some((from, to));
                        }
                        let new_dom = dominant(bs, &weights);
                        if to.floor() != from.floor() {
                            let b = from.floor().max(to.floor());
                            let f = if to != from {
                                ((b - from) / (to - from)).clamp(0.0, 1.0)
                            } else {
                                0.0
                            };
                            events.push(ev(EventKind::ClipLooped, f, new_dom, 0));
                        }
                        if new_dom != *dom {
                            *dom = new_dom;
                            events.push(ev(EventKind::BlendTransition, 1.0, new_dom, 0));
                        }
                        if li == 0 && asset.root_joint.is_some() && w > 0.0 {
                            for ((c, _), pw) in bs.points.iter().zip(&weights) {
                                let d = asset.clips[*c as usize].duration();
                                let delta =
                                    asset.root_tracks[*c as usize].delta(from * d, to * d, d, true);
                                let k = w * pw;
                                root = Planar {
                                    x: root.x + delta.x * k,
                                    z: root.z + delta.z * k,
                                    yaw: root.yaw + delta.yaw * k,
                                };
                            }
                            root_w += w;
                        }
                    }
                }
                if let Some(f) = fade_done {
                    let clip = match &e.source {
                        Source::Clip { clip, .. } => *clip,
                        Source::Space { dominant, .. } => *dominant,
                    };
                    events.push(ev(EventKind::FadeFinished, f, clip, 0));
                }
            }
            l.entries.retain(|e| !(e.fading_out && e.weight.done()));
            if let Some((f, overshoot)) = trigger
                && let Some(q) = l.queue.pop_front()
            {
                let d = asset.clips[q.clip as usize].duration();
                let mut head = Playhead::new(d, q.mode);
                head.speed = l.speed;
                head.seek(overshoot * l.speed.signum());
                start_entry(l, Source::Clip { clip: q.clip, head }, q.fade, q.easing);
                events.push(ev(EventKind::ClipStarted, f, q.clip, 0));
            }
        }
        self.scratch_weights = weights;
        if root_w > 0.0 && root_w != 1.0 {
            root = root.scaled(1.0 / root_w);
        }
        root
    }

    /// Evaluates the pose: every layer's clips sampled and blended, layers combined by weight
    /// and mask (override) or added (additive), morph weights from the clips then the
    /// overrides. Root joints are held in place when the asset extracts root motion.
    ///
    /// # Errors
    /// [`SimError::Anim`] when buffers do not fit the skeleton.
    pub fn evaluate(
        &self,
        asset: &CharacterAsset,
        s: &mut EvalScratch,
        pose: &mut [Transform],
        morph: &mut [f32],
    ) -> Result<(), SimError> {
        let sk = &asset.skeleton;
        let n = sk.joint_count();
        let m = sk.morph_weight_count();
        pose.copy_from_slice(sk.rest_pose());
        for slot in sk.morph_slots() {
            morph[slot.offset..slot.offset + slot.defaults.len()].copy_from_slice(&slot.defaults);
        }
        for buf in [&mut s.layer_pose, &mut s.point_pose] {
            buf.resize(n, Transform::IDENTITY);
        }
        s.layer_morph.resize(m, 0.0);
        s.point_morph.resize(m, 0.0);
        s.blend_scratch.resize(n, 0.0);
        for (li, l) in self.layers.iter().enumerate() {
            let lw = l.weight.value();
            if l.entries.is_empty() || lw <= 0.0 {
                continue;
            }
            let def = &asset.layers[li];
            let additive = def.kind == LayerKind::Additive;
            let mask = def.mask.as_deref().map(|mk| mk.weights());
            while s.poses.len() < l.entries.len() {
                s.poses.push(vec![Transform::IDENTITY; n]);
                s.morphs.push(vec![0.0; m]);
            }
            s.weights.clear();
            for (ei, e) in l.entries.iter().enumerate() {
                s.poses[ei].resize(n, Transform::IDENTITY);
                s.morphs[ei].resize(m, 0.0);
                s.weights.push(e.weight.value());
                match &e.source {
                    Source::Clip { clip, head } => {
                        sample_into(
                            asset,
                            *clip,
                            head.clip_time(),
                            &mut s.cursors,
                            mask,
                            &mut s.poses[ei],
                            &mut s.morphs[ei],
                        )?;
                        if additive {
                            make_additive_in_place(
                                &mut s.poses[ei],
                                &asset.references[*clip as usize],
                                &mut s.point_pose,
                            )?;
                        }
                    }
                    Source::Space {
                        space,
                        param,
                        phase,
                        ..
                    } => {
                        let bs = &asset.blend_spaces[*space as usize];
                        let mut w = std::mem::take(&mut s.space_weights);
                        bs.weights([param[0].value(), param[1].value()], &mut w);
                        // Accumulate the points' poses with the blend weights.
                        let mut total = 0.0;
                        let used = bs.points.iter().zip(&w).filter(|(_, pw)| **pw > 0.0);
                        if mask.is_none() && m == 0 {
                            // On planes (vector loops; the same bits as the per-joint lerp
                            // below): no mask and no morph weights to carry.
                            if s.plane_acc.joint_count() != n {
                                s.plane_acc = PoseSoa::new(n);
                                s.plane_point = PoseSoa::new(n);
                            }
                            let mut any = false;
                            for (k, ((c, _), pw)) in used.enumerate() {
                                let t = phase.fract() * asset.clips[*c as usize].duration();
                                let target = if k == 0 {
                                    &mut s.plane_acc
                                } else {
                                    &mut s.plane_point
                                };
                                sample_planes_into(asset, *c, t, &mut s.cursors, target)?;
                                total += pw;
                                if k > 0 {
                                    lerp_soa(&mut s.plane_acc, &s.plane_point, pw / total)?;
                                }
                                any = true;
                            }
                            if any {
                                s.plane_acc.write_to(&mut s.poses[ei])?;
                            }
                            s.space_weights = w;
                            continue;
                        }
                        for (k, ((c, _), pw)) in used.enumerate() {
                            let c = *c;
                            let d = asset.clips[c as usize].duration();
                            // The first point samples straight into the entry's pose.
                            let (pose, morph) = if k == 0 {
                                (&mut s.poses[ei], &mut s.morphs[ei])
                            } else {
                                (&mut s.point_pose, &mut s.point_morph)
                            };
                            sample_into(
                                asset,
                                c,
                                phase.fract() * d,
                                &mut s.cursors,
                                mask,
                                pose,
                                morph,
                            )?;
                            total += pw;
                            if k > 0 {
                                let a = pw / total;
                                lerp_pose(&mut s.poses[ei], &s.point_pose, a, None);
                                for (o, v) in s.morphs[ei].iter_mut().zip(&s.point_morph) {
                                    *o += (v - *o) * a;
                                }
                            }
                        }
                        s.space_weights = w;
                    }
                }
            }
            // The layer's own pose: its entries blended by their fade weights.
            if l.entries.len() == 1 {
                // Every sample overwrites the whole pose, so swapping is as good as copying.
                std::mem::swap(&mut s.layer_pose, &mut s.poses[0]);
                std::mem::swap(&mut s.layer_morph, &mut s.morphs[0]);
            } else {
                let layers: Vec<BlendLayer<'_>> = s
                    .weights
                    .iter()
                    .enumerate()
                    .map(|(i, w)| BlendLayer {
                        pose: &s.poses[i],
                        weight: *w,
                        mask: None,
                    })
                    .collect();
                let rest: &[Transform] = if additive {
                    &vec![Transform::IDENTITY; n]
                } else {
                    sk.rest_pose()
                };
                blend_poses(&layers, rest, &mut s.blend_scratch, &mut s.layer_pose)?;
                let total: f32 = s.weights.iter().sum();
                s.layer_morph.fill(0.0);
                if total > 0.0 {
                    for (i, w) in s.weights.iter().enumerate() {
                        for (o, v) in s.layer_morph.iter_mut().zip(&s.morphs[i]) {
                            *o += v * w / total;
                        }
                    }
                }
            }
            if additive {
                apply_additive(pose, &s.layer_pose, lw, mask)?;
            } else if li == 0 && lw >= 1.0 && mask.is_none() {
                pose.copy_from_slice(&s.layer_pose);
                morph.copy_from_slice(&s.layer_morph);
            } else {
                lerp_pose(pose, &s.layer_pose, lw.min(1.0), mask);
                for (o, v) in morph.iter_mut().zip(&s.layer_morph) {
                    *o += (v - *o) * lw.min(1.0);
                }
            }
        }
        for (o, r) in morph.iter_mut().zip(&self.morph_override) {
            if let Some(r) = r {
                *o = r.value();
            }
        }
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

fn sample_into(
    asset: &CharacterAsset,
    clip: u16,
    time: f32,
    cursors: &mut Cursors,
    mask: Option<&[f32]>,
    pose: &mut [Transform],
    morph: &mut [f32],
) -> Result<(), SimError> {
    let c = &asset.clips[clip as usize];
    let key = (asset as *const CharacterAsset as usize, clip);
    // Keyed by the asset's address: an asset dropped and another allocated at the same
    // address could leave a cursor of another clip; one that does not fit is replaced (one
    // that fits is only a hint, so results never depend on it).
    let cursor = cursors.entry(key).or_insert_with(|| SamplingCursor::new(c));
    if !cursor.fits(c) {
        *cursor = SamplingCursor::new(c);
    }
    sample_clip_masked(c, &asset.skeleton, time, cursor, mask, pose, morph)?;
    if let Some(r) = asset.root_joint {
        hold_in_place(&mut pose[r as usize], asset.root_start(clip as usize));
    }
    Ok(())
}

/// [`sample_into`] on planes (no mask, no morph weights).
fn sample_planes_into(
    asset: &CharacterAsset,
    clip: u16,
    time: f32,
    cursors: &mut Cursors,
    pose: &mut PoseSoa,
) -> Result<(), SimError> {
    let c = &asset.clips[clip as usize];
    let key = (asset as *const CharacterAsset as usize, clip);
    let cursor = cursors.entry(key).or_insert_with(|| SamplingCursor::new(c));
    if !cursor.fits(c) {
        *cursor = SamplingCursor::new(c);
    }
    sample_clip_soa(c, &asset.skeleton, time, cursor, &asset.rest_planes, pose)?;
    if let Some(r) = asset.root_joint {
        let mut t = pose.get(r as usize);
        hold_in_place(&mut t, asset.root_start(clip as usize));
        pose.set(r as usize, &t);
    }
    Ok(())
}

fn make_additive_in_place(
    pose: &mut [Transform],
    reference: &[Transform],
    tmp: &mut Vec<Transform>,
) -> Result<(), SimError> {
    tmp.resize(pose.len(), Transform::IDENTITY);
    make_additive(pose, reference, tmp)?;
    pose.copy_from_slice(tmp);
    Ok(())
}

/// Per joint: `out = lerp(out, other, a · mask_j)` (rotations by normalised lerp on the
/// shortest arc).
fn lerp_pose(out: &mut [Transform], other: &[Transform], a: f32, mask: Option<&[f32]>) {
    for (j, (o, p)) in out.iter_mut().zip(other).enumerate() {
        let w = a * mask.map_or(1.0, |m| m[j]);
        if w <= 0.0 {
            continue;
        }
        if w >= 1.0 {
            *o = *p;
            continue;
        }
        // Shortest arc: `lerp_quat` flips `p` onto `o`'s hemisphere.
        o.rotation = lerp_quat(o.rotation, p.rotation, w);
        o.translation = o.translation.lerp(p.translation, w);
        o.scale = o.scale.lerp(p.scale, w);
    }
}

/// World-space position helper for tests and IK targets.
pub fn world_point(world: &Transform, p: Vec3) -> Vec3 {
    world.translation + world.rotation * (world.scale * p)
}
