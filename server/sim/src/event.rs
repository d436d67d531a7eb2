//! Controller events, collected per tick as values instead of invoked as callbacks
//! ([`crate::World::events`]), each with the exact tick and the fraction of the tick at which
//! it happened.

/// What happened.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum EventKind {
    /// A clip (or blend space) started playing on a layer.
    ClipStarted,
    /// A `Once` clip reached its end (or its start, playing backwards).
    ClipEnded,
    /// A looping clip wrapped around (or a ping-pong clip turned).
    ClipLooped,
    /// Playback passed a marker.
    MarkerReached,
    /// A fade-in, fade-out or layer weight ramp arrived.
    FadeFinished,
    /// The dominant clip of a blend space changed.
    BlendTransition,
    /// A ragdoll body was pushed past the world's impact threshold (`marker` holds the
    /// body's lead joint).
    Impact,
    /// A ragdoll finished blending back to its animation.
    BlendedBack,
}

impl EventKind {
    /// The scenario name (`clip_started`, `clip_ended`, …).
    pub fn name(self) -> &'static str {
        match self {
            EventKind::ClipStarted => "clip_started",
            EventKind::ClipEnded => "clip_ended",
            EventKind::ClipLooped => "clip_looped",
            EventKind::MarkerReached => "marker",
            EventKind::FadeFinished => "fade_finished",
            EventKind::BlendTransition => "blend_transition",
            EventKind::Impact => "impact",
            EventKind::BlendedBack => "blended_back",
        }
    }

    /// Parses a scenario name.
    pub fn from_name(name: &str) -> Option<Self> {
        [
            EventKind::ClipStarted,
            EventKind::ClipEnded,
            EventKind::ClipLooped,
            EventKind::MarkerReached,
            EventKind::FadeFinished,
            EventKind::BlendTransition,
            EventKind::Impact,
            EventKind::BlendedBack,
        ]
        .into_iter()
        .find(|k| k.name() == name)
    }
}

/// No clip (a layer weight ramp's fade event).
pub const NO_CLIP: u16 = u16::MAX;

/// One event.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Event {
    /// The tick during which it happened.
    pub tick: u64,
    /// When inside the tick: 0 ≤ sub_tick ≤ 1, the time being (tick − 1 + sub_tick) × dt
    /// measured from the start of the tick's step.
    pub sub_tick: f32,
    /// The character.
    pub character: u32,
    /// The controller layer.
    pub layer: u8,
    /// What happened.
    pub kind: EventKind,
    /// The clip (or blend space source clip), or [`NO_CLIP`].
    pub clip: u16,
    /// The marker's name index ([`crate::CharacterAsset::marker_names`]) for
    /// [`EventKind::MarkerReached`]; the morph weight for a morph ramp's fade event; the hit
    /// body's lead joint for [`EventKind::Impact`].
    pub marker: u16,
}
