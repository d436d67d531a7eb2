//! [`Controller::advance`]: one step of every layer's playheads, blend-space phases and
//! ramps, with the events they cross (fades finished, loops, ends, markers, blend
//! transitions, queued clips started) and the base layer's root motion.

use rigstream_anim::{LoopMode, Playhead};

use super::{Controller, Layer, Queued, Source, dominant, start_entry};
use crate::blend_space::BlendSpace;
use crate::character_asset::CharacterAsset;
use crate::event::{Event, EventKind, NO_CLIP};
use crate::ramp::Ramp;
use crate::root_motion::Planar;

impl Controller {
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
        let mut step = Step {
            asset,
            dt,
            tick,
            character,
            events,
            root: Planar::default(),
            root_w: 0.0,
            sync: None,
            weights: std::mem::take(&mut self.scratch_weights),
        };
        for (li, l) in self.layers.iter_mut().enumerate() {
            step.advance_layer(li, l);
        }
        self.scratch_weights = std::mem::take(&mut step.weights);
        step.root_motion()
    }
}

/// What the stages of [`Controller::advance`] share over one step.
struct Step<'a> {
    asset: &'a CharacterAsset,
    dt: f32,
    tick: u64,
    character: u32,
    events: &'a mut Vec<Event>,
    /// The base layer's root motion so far, each entry's weighted by its weight.
    root: Planar,
    /// The weights summed into `root`.
    root_w: f32,
    /// The base layer's phase in cycles over this step, for layers in its sync group.
    sync: Option<(f32, f32)>,
    /// Blend-space weights (the controller's reused buffer).
    weights: Vec<f32>,
}

/// Where an entry sits: its layer, whether that layer follows the base layer's phase,
/// whether it is the layer's newest entry (the one a queue waits on and the base layer's
/// phase comes from), the layer's speed, and the clip queued behind it when it is the
/// newest.
#[derive(Debug, Clone, Copy)]
struct EntryAt {
    layer: usize,
    synced: bool,
    newest: bool,
    speed: f32,
    queued: Option<Queued>,
}

/// A clip's playhead over the step: where it was, where it would be without clamping, where
/// it is, and the clip's duration.
#[derive(Debug, Clone, Copy)]
struct Span {
    from: f32,
    unclamped: f32,
    to: f32,
    duration: f32,
    ended: bool,
}

impl Span {
    /// Signed clip time covered.
    #[inline]
    fn len(&self) -> f32 {
        self.unclamped - self.from
    }

    /// Where in the step (0..1) the playhead passes clip time `x`.
    #[inline]
    fn frac(&self, x: f32) -> f32 {
        let span = self.len();
        if span != 0.0 {
            ((x - self.from) / span).clamp(0.0, 1.0)
        } else {
            0.0
        }
    }
}

impl Step<'_> {
    /// Appends an event of layer `layer` at `sub_tick` of this tick.
    #[inline]
    fn event(&mut self, layer: usize, kind: EventKind, sub_tick: f32, clip: u16, marker: u16) {
        self.events.push(Event {
            tick: self.tick,
            sub_tick,
            character: self.character,
            layer: layer as u8,
            kind,
            clip,
            marker,
        });
    }

    /// One layer: its weight ramp, every entry, finished fade-outs dropped, then the queued
    /// clip started if the newest entry reached its end or marker.
    fn advance_layer(&mut self, li: usize, l: &mut Layer) {
        if let Some(f) = l.weight.advance(self.dt) {
            self.event(li, EventKind::FadeFinished, f, NO_CLIP, 0);
        }
        let newest = l.entries.iter().rposition(|e| !e.fading_out);
        let synced = li > 0 && self.asset.layers[li].sync;
        let (speed, queued) = (l.speed, l.queue.front().copied());
        let mut trigger: Option<(f32, f32)> = None;
        for (ei, e) in l.entries.iter_mut().enumerate() {
            let is_newest = Some(ei) == newest;
            let at = EntryAt {
                layer: li,
                synced,
                newest: is_newest,
                speed,
                queued: queued.filter(|_| is_newest),
            };
            let fade_done = e.weight.advance(self.dt);
            let w = e.weight.value();
            match &mut e.source {
                Source::Clip { clip, head } => {
                    if let Some(t) = self.advance_clip(&at, *clip, head, w) {
                        trigger = Some(t);
                    }
                }
                Source::Space {
                    space,
                    param,
                    phase,
                    dominant: dom,
                } => self.advance_space(&at, *space, param, phase, dom, w),
            }
            if let Some(f) = fade_done {
                let clip = match &e.source {
                    Source::Clip { clip, .. } => *clip,
                    Source::Space { dominant, .. } => *dominant,
                };
                self.event(li, EventKind::FadeFinished, f, clip, 0);
            }
        }
        l.entries.retain(|e| !(e.fading_out && e.weight.done()));
        if let Some((f, overshoot)) = trigger {
            self.start_queued(li, l, f, overshoot);
        }
    }

    /// A clip entry: the playhead moved (following the base layer where synced), its loop,
    /// end and marker events, its root motion; returns where in the step the queued clip
    /// starts and by how much clip time the playhead overshot that point.
    fn advance_clip(
        &mut self,
        at: &EntryAt,
        clip: u16,
        head: &mut Playhead,
        w: f32,
    ) -> Option<(f32, f32)> {
        let span = self.move_playhead(at, head);
        let boundary = self.boundary_events(at.layer, clip, head, &span);
        let watch = at.queued.and_then(|q| q.at_marker);
        let marker = self.marker_events(at.layer, clip, head.mode, &span, watch);
        if at.layer == 0 && self.asset.root_joint.is_some() && w > 0.0 {
            let looping = head.mode == LoopMode::Loop;
            let delta = self.asset.root_tracks[clip as usize].delta(
                span.from,
                span.to,
                span.duration,
                looping,
            );
            self.root = add_weighted(self.root, delta, w);
            self.root_w += w;
        }
        let q = at.queued?;
        let x = match q.at_marker {
            Some(_) => marker,
            None => boundary,
        }?;
        Some((span.frac(x), (span.unclamped - x).abs()))
    }

    /// Moves the playhead by the step (at the base layer's pace where synced) and records the
    /// base layer's phase.
    fn move_playhead(&mut self, at: &EntryAt, head: &mut Playhead) -> Span {
        let d = head.duration;
        if at.synced
            && let Some((cf, ct)) = self.sync
        {
            head.time = cf * d;
            head.speed = if self.dt > 0.0 {
                (ct - cf) * d / self.dt
            } else {
                0.0
            };
        }
        let from = head.time;
        let unclamped = from + self.dt * head.speed;
        let step = head.advance(self.dt);
        let to = head.time;
        if at.layer == 0 && at.newest && d > 0.0 {
            self.sync = Some((from / d, unclamped / d));
        }
        if at.synced {
            head.speed = at.speed;
        }
        Span {
            from,
            unclamped,
            to,
            duration: d,
            ended: step.ended,
        }
    }

    /// `ClipLooped` at every loop boundary the playhead crossed and `ClipEnded` where it
    /// stopped at an end; returns the first boundary crossed (the end where it ended).
    fn boundary_events(
        &mut self,
        layer: usize,
        clip: u16,
        head: &Playhead,
        span: &Span,
    ) -> Option<f32> {
        let d = span.duration;
        let mut hit: Option<f32> = None;
        if head.mode != LoopMode::Once && d > 0.0 {
            let (lo, hi) = (span.from.min(span.to), span.from.max(span.to));
            let mut k = (lo / d).floor() + 1.0;
            while k * d <= hi {
                let b = k * d;
                if b > lo {
                    self.event(layer, EventKind::ClipLooped, span.frac(b), clip, 0);
                    hit.get_or_insert(b);
                }
                k += 1.0;
            }
        }
        if span.ended {
            let b = if head.speed >= 0.0 { d } else { 0.0 };
            self.event(layer, EventKind::ClipEnded, span.frac(b), clip, 0);
            hit = Some(b);
        }
        hit
    }

    /// `MarkerReached` for every marker the playhead passed, in marker order and, for a
    /// looping clip, every loop's pass; returns the first pass of marker `watch`.
    fn marker_events(
        &mut self,
        layer: usize,
        clip: u16,
        mode: LoopMode,
        span: &Span,
        watch: Option<u16>,
    ) -> Option<f32> {
        let d = span.duration;
        let mut first: Option<f32> = None;
        let passes = d > 0.0 && mode != LoopMode::PingPong;
        if !passes {
            return first;
        }
        let len = span.len();
        let (lo, hi) = if len >= 0.0 {
            (span.from, span.unclamped)
        } else {
            (span.unclamped, span.from)
        };
        let asset = self.asset;
        for (mi, mt) in asset.markers[clip as usize].iter() {
            let mut reached = |step: &mut Self, x: f32| {
                step.event(layer, EventKind::MarkerReached, span.frac(x), clip, *mi);
                if watch == Some(*mi) {
                    first.get_or_insert(x);
                }
            };
            if mode == LoopMode::Loop {
                let mut k = ((lo - mt) / d).floor();
                while mt + k * d <= hi {
                    let x = mt + k * d;
                    if x > lo || (len < 0.0 && x >= lo && x < hi) {
                        reached(self, x);
                    }
                    k += 1.0;
                }
            } else if *mt > lo && *mt <= hi.min(d) {
                reached(self, *mt);
            }
        }
        first
    }

    /// A blend-space entry: its parameter ramps, its phase moved by the blended period, its
    /// loop and dominant-clip events, and its points' root motion.
    fn advance_space(
        &mut self,
        at: &EntryAt,
        space: u16,
        param: &mut [Ramp; 2],
        phase: &mut f32,
        dom: &mut u16,
        w: f32,
    ) {
        let asset = self.asset;
        let bs = &asset.blend_spaces[space as usize];
        for r in param.iter_mut() {
            r.advance(self.dt);
        }
        self.weights.clear();
        bs.weights([param[0].value(), param[1].value()], &mut self.weights);
        let period: f32 = bs
            .points
            .iter()
            .zip(&self.weights)
            .map(|((c, _), w)| w * asset.clips[*c as usize].duration())
            .sum();
        let from = *phase;
        if period > 0.0 {
            *phase += self.dt * at.speed / period;
        }
        let to = *phase;
        if at.layer == 0 && at.newest {
            self.sync = Some((from, to));
        }
        let new_dom = dominant(bs, &self.weights);
        if to.floor() != from.floor() {
            let b = from.floor().max(to.floor());
            let f = if to != from {
                ((b - from) / (to - from)).clamp(0.0, 1.0)
            } else {
                0.0
            };
            self.event(at.layer, EventKind::ClipLooped, f, new_dom, 0);
        }
        if new_dom != *dom {
            *dom = new_dom;
            self.event(at.layer, EventKind::BlendTransition, 1.0, new_dom, 0);
        }
        if at.layer == 0 && asset.root_joint.is_some() && w > 0.0 {
            self.add_space_root(bs, from, to, w);
            self.root_w += w;
        }
    }

    /// Each blend-space point's root motion over phases `from..to`, at the entry's weight
    /// `w` times the point's.
    fn add_space_root(&mut self, bs: &BlendSpace, from: f32, to: f32, w: f32) {
        let asset = self.asset;
        for ((c, _), pw) in bs.points.iter().zip(&self.weights) {
            let d = asset.clips[*c as usize].duration();
            let delta = asset.root_tracks[*c as usize].delta(from * d, to * d, d, true);
            self.root = add_weighted(self.root, delta, w * pw);
        }
    }

    /// Starts the layer's queued clip at sub-tick `f`, `overshoot` seconds in (the clip time
    /// the newest entry ran past its end or marker).
    fn start_queued(&mut self, li: usize, l: &mut Layer, f: f32, overshoot: f32) {
        let Some(q) = l.queue.pop_front() else {
            return;
        };
        let d = self.asset.clips[q.clip as usize].duration();
        let mut head = Playhead::new(d, q.mode);
        head.speed = l.speed;
        head.seek(overshoot * l.speed.signum());
        start_entry(l, Source::Clip { clip: q.clip, head }, q.fade, q.easing);
        self.event(li, EventKind::ClipStarted, f, q.clip, 0);
    }

    /// The base layer's root motion, normalised by the weights summed into it.
    fn root_motion(&self) -> Planar {
        if self.root_w > 0.0 && self.root_w != 1.0 {
            self.root.scaled(1.0 / self.root_w)
        } else {
            self.root
        }
    }
}

/// `root + delta · k`, component by component.
#[inline]
fn add_weighted(root: Planar, delta: Planar, k: f32) -> Planar {
    Planar {
        x: root.x + delta.x * k,
        z: root.z + delta.z * k,
        yaw: root.yaw + delta.yaw * k,
    }
}
