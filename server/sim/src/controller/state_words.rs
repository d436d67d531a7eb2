//! [`Controller::write_state`]: the controller's state as the words of a character's tick
//! digest ([`crate::digest`]): every layer's weight ramp and speed, every entry's source
//! (clip and playhead, or blend space, parameter ramps and phase) and fade, the queues and
//! the commanded morph weights.

use super::{Controller, Entry, Source};
use crate::digest::StateWords;

impl Controller {
    /// Appends the controller's state to `w` (what later ticks of this character follow
    /// from; the evaluation buffers are not state).
    pub(crate) fn write_state(&self, w: &mut StateWords) {
        w.len(self.layers.len());
        for l in &self.layers {
            w.ramp(&l.weight);
            w.f32(l.speed);
            w.len(l.entries.len());
            for e in &l.entries {
                write_entry(e, w);
            }
            w.len(l.queue.len());
            for q in &l.queue {
                w.u32(u32::from(q.clip));
                w.f32(q.fade);
                w.u32(q.easing as u32);
                w.u32(q.mode as u32);
                w.u32(q.at_marker.map_or(u32::MAX, u32::from));
            }
        }
        for (i, r) in self.morph_override.iter().enumerate() {
            if let Some(r) = r {
                w.len(i);
                w.ramp(r);
            }
        }
    }
}

fn write_entry(e: &Entry, w: &mut StateWords) {
    match &e.source {
        Source::Clip { clip, head } => {
            w.u32(u32::from(*clip));
            w.f32(head.time);
            w.f32(head.speed);
            w.u32(head.mode as u32);
        }
        Source::Space {
            space,
            param,
            phase,
            dominant,
        } => {
            w.u32(0x1_0000 | u32::from(*space));
            w.ramp(&param[0]);
            w.ramp(&param[1]);
            w.f32(*phase);
            w.u32(u32::from(*dominant));
        }
    }
    w.ramp(&e.weight);
    w.u32(u32::from(e.fading_out));
}
