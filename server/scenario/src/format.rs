//! The scenario file format (TOML), as parsed. `docs/scenarios.md` documents every key.
//! Names that refer to something (assets, clips, joints, layers…) keep their position in the
//! file so a bad one is reported with its line and column.

use serde::Deserialize;
use serde::de::value::{MapAccessDeserializer, StrDeserializer};
use serde::de::{self, DeserializeSeed, Deserializer, MapAccess, Visitor};
use toml::Spanned;

/// A scenario file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioFile {
    /// Seed of every random choice (crowds).
    #[serde(default)]
    pub seed: u64,
    /// Ticks per second.
    #[serde(default = "default_rate")]
    pub tick_rate: u32,
    /// How long `scenario run` runs by default, seconds.
    #[serde(default = "default_duration", deserialize_with = "duration_s")]
    pub duration_s: f32,
    /// Assets.
    #[serde(default, rename = "asset")]
    pub assets: Vec<AssetDef>,
    /// Single characters.
    #[serde(default, rename = "character")]
    pub characters: Vec<CharacterDef>,
    /// Crowds of seeded random characters.
    #[serde(default, rename = "crowd")]
    pub crowds: Vec<CrowdDef>,
    /// Commands at times or ticks.
    #[serde(default)]
    pub timeline: Vec<TimelineEntry>,
    /// Event handlers.
    #[serde(default)]
    pub on: Vec<Handler>,
    /// Camera keyframes.
    #[serde(default)]
    pub camera: Vec<CameraKey>,
    /// Physics settings (before any collider or ragdoll).
    #[serde(default)]
    pub physics: Option<PhysicsSpec>,
    /// Fixed scene colliders for ragdolls.
    #[serde(default, rename = "collider")]
    pub colliders: Vec<ColliderSpec>,
}

/// Physics settings.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PhysicsSpec {
    /// Gravity, m/s² (default [0, -9.81, 0]).
    #[serde(default, deserialize_with = "gravity")]
    pub gravity: Option<[f32; 3]>,
    /// Contact force in newtons over which a ragdoll body raises an `impact` event.
    #[serde(default, deserialize_with = "impact_threshold_n")]
    pub impact_threshold_n: Option<f32>,
    /// Whether different characters' ragdolls collide (default true).
    pub ragdoll_vs_ragdoll: Option<bool>,
}

/// A fixed collider: `ground` (at height `y`), `box` (`center`, `half_extents`, `yaw_deg`)
/// or `sphere` (`center`, `radius`).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ColliderSpec {
    /// `ground`, `box` or `sphere`.
    pub kind: Spanned<String>,
    /// Ground height.
    #[serde(default, deserialize_with = "ground_y")]
    pub y: f32,
    /// Box or sphere centre.
    #[serde(default, deserialize_with = "center")]
    pub center: [f32; 3],
    /// Box half extents.
    #[serde(default, deserialize_with = "half_extents")]
    pub half_extents: Option<[f32; 3]>,
    /// Box heading, degrees.
    #[serde(default, deserialize_with = "yaw_deg")]
    pub yaw_deg: f32,
    /// Sphere radius.
    #[serde(default, deserialize_with = "radius")]
    pub radius: Option<f32>,
}

/// Values made of numbers (one, an array, a list, optional or with a span): read as their
/// `Raw` form and then checked into shape (an array takes a list of exactly its length:
/// serde's array reader alone would take the first three of a longer list), and seen as
/// their numbers for the range checks.
trait Numbers: Sized {
    /// What serde reads.
    type Raw: for<'de> Deserialize<'de>;
    /// The value from what was read; a list of the wrong length names `key`.
    fn shaped(raw: Self::Raw, key: &str) -> Result<Self, String>;
    fn numbers(&self) -> Vec<f32>;
}

impl Numbers for f32 {
    type Raw = f32;
    fn shaped(raw: f32, _: &str) -> Result<Self, String> {
        Ok(raw)
    }
    fn numbers(&self) -> Vec<f32> {
        vec![*self]
    }
}

impl<const N: usize> Numbers for [f32; N] {
    type Raw = Vec<f32>;
    fn shaped(raw: Vec<f32>, key: &str) -> Result<Self, String> {
        <[f32; N]>::try_from(raw.as_slice()).map_err(|_| {
            format!(
                "`{key}` must be a list of exactly {N} numbers, got {}",
                raw.len()
            )
        })
    }
    fn numbers(&self) -> Vec<f32> {
        self.to_vec()
    }
}

impl Numbers for Vec<f32> {
    type Raw = Vec<f32>;
    fn shaped(raw: Vec<f32>, _: &str) -> Result<Self, String> {
        Ok(raw)
    }
    fn numbers(&self) -> Vec<f32> {
        self.clone()
    }
}

impl<T: Numbers> Numbers for Option<T> {
    type Raw = Option<T::Raw>;
    fn shaped(raw: Option<T::Raw>, key: &str) -> Result<Self, String> {
        raw.map(|r| T::shaped(r, key)).transpose()
    }
    fn numbers(&self) -> Vec<f32> {
        self.as_ref().map_or_else(Vec::new, Numbers::numbers)
    }
}

/// A spanned number or list (read as it is: no shape to check).
impl<T: Numbers<Raw = T> + for<'de> Deserialize<'de>> Numbers for Spanned<T> {
    type Raw = Spanned<T>;
    fn shaped(raw: Spanned<T>, _: &str) -> Result<Self, String> {
        Ok(raw)
    }
    fn numbers(&self) -> Vec<f32> {
        self.get_ref().numbers()
    }
}

/// The range every number of one key must lie in (`docs/scenarios.md`, "Ranges"). Every
/// number must be finite too: nan, inf and numbers beyond f32's range (which TOML's 1e39
/// becomes) are refused where they are written.
struct Range {
    /// The key, as the file spells it.
    key: &'static str,
    /// The least value.
    lo: f32,
    /// The greatest value.
    hi: f32,
    /// `lo` itself is refused (scales, radii, areas: more than 0).
    above_lo: bool,
    /// What the numbers are (`metres`, `seconds`).
    unit: &'static str,
}

impl Range {
    /// The numbers when every one is in range; else the message that names the key.
    fn check(&self, numbers: &[f32]) -> Result<(), String> {
        let ok = |v: f32| {
            v.is_finite() && v <= self.hi && (v > self.lo || (!self.above_lo && v == self.lo))
        };
        if numbers.iter().all(|&v| ok(v)) {
            return Ok(());
        }
        let bad = numbers
            .iter()
            .find(|&&v| !ok(v))
            .copied()
            .unwrap_or(f32::NAN);
        let range = if self.hi == f32::MAX && self.lo == -f32::MAX {
            "a finite number: not nan or inf, and within ±3.4e38".to_owned()
        } else if self.lo == -self.hi {
            format!("finite and within ±{}", self.hi)
        } else if self.above_lo {
            format!("finite, more than {} and at most {}", self.lo, self.hi)
        } else {
            format!("finite and within {}..={}", self.lo, self.hi)
        };
        let unit = if self.unit.is_empty() {
            String::new()
        } else {
            format!(" ({})", self.unit)
        };
        Err(format!("`{}` must be {range}{unit}, got {bad}", self.key))
    }
}

/// The farthest a position may lie from the origin on each axis, metres (the commands'
/// range: `rigstream_api::MAX_POSITION_M`).
pub const MAX_POSITION_M: f32 = 10_000.0;
/// The greatest scale (`scale`, `unit_scale`); every scale is more than 0.
pub const MAX_SCALE: f32 = 1_000.0;
/// The longest fade, ramp or seek, seconds (the commands' range).
pub const MAX_FADE_S: f32 = 3_600.0;
/// The fastest playback speed, either way (the commands' range).
pub const MAX_SPEED: f32 = 100.0;
/// The largest morph weight, either way (the commands' range).
pub const MAX_MORPH_WEIGHT: f32 = 10.0;

/// One `deserialize_with` reader per range: the value is read, then every number of it
/// checked, and a refusal names the key at the value's line and column.
macro_rules! ranges {
    ($($(#[$doc:meta])* $name:ident: $key:literal, $lo:expr, $hi:expr, $above:expr, $unit:literal;)*) => {$(
        $(#[$doc])*
        fn $name<'de, D, T>(d: D) -> Result<T, D::Error>
        where
            D: serde::Deserializer<'de>,
            T: Numbers,
        {
            let v = T::shaped(T::Raw::deserialize(d)?, $key).map_err(de::Error::custom)?;
            let range = Range { key: $key, lo: $lo, hi: $hi, above_lo: $above, unit: $unit };
            range.check(&v.numbers()).map_err(de::Error::custom)?;
            Ok(v)
        }
    )*};
}

const ANY: f32 = f32::MAX;
const P: f32 = MAX_POSITION_M;

ranges! {
    /// `position` (characters, `place`, IK targets, cameras).
    position: "position", -P, P, false, "metres";
    /// A collider's or camera's other points.
    center: "center", -P, P, false, "metres";
    /// A camera's look-at point.
    target: "target", -P, P, false, "metres";
    /// An IK pole.
    pole: "pole", -P, P, false, "metres";
    /// The ground's height.
    ground_y: "y", -P, P, false, "metres";
    /// A box's half extents.
    half_extents: "half_extents", 0.0, P, true, "metres";
    /// A sphere's radius.
    radius: "radius", 0.0, P, true, "metres";
    /// A joint offset's translation.
    translate: "translate", -P, P, false, "metres";
    /// Headings: any finite number of degrees.
    yaw_deg: "yaw_deg", -ANY, ANY, false, "degrees";
    /// A joint offset's rotation: any finite number of degrees.
    rotate_deg: "rotate_deg", -ANY, ANY, false, "degrees";
    /// `unit_scale`.
    unit_scale: "unit_scale", 0.0, MAX_SCALE, true, "metres per file unit";
    /// A fade or ramp.
    duration: "duration", 0.0, MAX_FADE_S, false, "seconds";
    /// How long `scenario run` runs.
    duration_s: "duration_s", 0.0, 86_400.0, false, "seconds";
    /// A marker's time in its clip.
    marker_time: "time", 0.0, MAX_FADE_S, false, "seconds";
    /// A camera key's time.
    camera_t: "t", 0.0, 86_400.0, false, "seconds";
    /// A crowd's extent (x, z).
    area: "area", 0.0, 2.0 * P, true, "metres";
    /// A crowd's speed range.
    crowd_speed: "speed", -MAX_SPEED, MAX_SPEED, false, "";
    /// A blend space point or parameter.
    param: "param", -1e6, 1e6, false, "";
    /// A blend point's position.
    at: "at", -1e6, 1e6, false, "";
    /// A timeline value (its command's range is checked when it is resolved).
    value: "value", -ANY, ANY, false, "";
    /// An impulse.
    impulse: "impulse", -1e6, 1e6, false, "newton-seconds";
    /// Motor stiffness.
    stiffness: "stiffness", 0.0, 1e6, false, "";
    /// Motor damping.
    damping: "damping", 0.0, 1e6, false, "";
    /// Gravity.
    gravity: "gravity", -1e3, 1e3, false, "m/s²";
    /// The impact event's threshold.
    impact_threshold_n: "impact_threshold_n", 0.0, 1e9, false, "newtons";
    /// A two-bone chain's bend range.
    bend_deg: "bend_deg", 0.0, 180.0, false, "degrees";
    /// A look-at forward axis.
    forward: "forward", -1e3, 1e3, false, "";
    /// A look-at's largest turn.
    max_angle_deg: "max_angle_deg", 0.0, 180.0, false, "degrees";
    /// A camera's vertical field of view.
    fov_deg: "fov_deg", 0.0, 179.0, true, "degrees";
}

fn default_rate() -> u32 {
    60
}

fn default_duration() -> f32 {
    10.0
}

/// An asset: a glTF/GLB/BVH file, clips from more files of the same rig, layers, markers,
/// blend spaces, IK chains.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AssetDef {
    /// Name characters refer to.
    pub name: Spanned<String>,
    /// The file, relative to the scenario.
    pub file: Spanned<String>,
    /// Metres per file unit (BVH).
    #[serde(default = "one", deserialize_with = "unit_scale")]
    pub unit_scale: f32,
    /// Metres per file unit for any format, applied after import to the skeleton, skins,
    /// meshes and clips alike (a glTF in centimetres: 0.01; on a BVH it multiplies
    /// `unit_scale`). Must be finite and > 0; 1 when unset.
    pub scale: Option<Spanned<f32>>,
    /// The file's up axis, `y` (glTF's, the default) or `z`; a `z`-up file is turned so +Z
    /// becomes +Y.
    pub up_axis: Option<Spanned<String>>,
    /// Ragdoll overrides (mass, merged/split bones, joint limits, radii, soft limits).
    #[serde(default)]
    pub ragdoll: Option<rigstream_sim::rigstream_physics::Overrides>,
    /// The same overrides in a TOML file next to the scenario (scenarios loaded from disk).
    pub ragdoll_file: Option<Spanned<String>>,
    /// More clips from files with the same joints.
    #[serde(default)]
    pub clips: Vec<ExtraClip>,
    /// Authored pose offsets: one-key clips that add their difference from the rest pose on
    /// an additive layer (a limp, a hunch).
    #[serde(default)]
    pub offsets: Vec<OffsetSpec>,
    /// Controller layers (default: one base layer).
    #[serde(default)]
    pub layers: Vec<LayerSpec>,
    /// Markers.
    #[serde(default)]
    pub markers: Vec<MarkerSpec>,
    /// Blend spaces.
    #[serde(default)]
    pub blend_spaces: Vec<BlendSpaceSpec>,
    /// IK chains.
    #[serde(default)]
    pub ik: Vec<IkSpec>,
    /// Joint whose ground motion moves the character (root motion); off when unset.
    pub root_motion: Option<Spanned<String>>,
}

fn one() -> f32 {
    1.0
}

/// A clip from another file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExtraClip {
    /// The clip's name in this asset.
    pub name: String,
    /// The file (its first clip is taken).
    pub file: Spanned<String>,
}

/// An authored offset clip.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OffsetSpec {
    /// The clip's name.
    pub name: String,
    /// Per joint: a rotation (degrees about x, y, z, applied after the rest rotation) and a
    /// translation (metres, added to the rest translation).
    pub joints: Vec<JointOffset>,
}

/// One joint of an offset.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointOffset {
    /// Joint name.
    pub joint: Spanned<String>,
    /// Degrees about x, then y, then z.
    #[serde(default, deserialize_with = "rotate_deg")]
    pub rotate_deg: [f32; 3],
    /// Metres.
    #[serde(default, deserialize_with = "translate")]
    pub translate: [f32; 3],
}

/// A layer.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LayerSpec {
    /// Name.
    pub name: String,
    /// `override` (default) or `additive`.
    #[serde(default)]
    pub kind: Option<Spanned<String>>,
    /// Subtree roots the layer affects (all joints when empty).
    #[serde(default)]
    pub mask: Vec<Spanned<String>>,
    /// Sync group: follow the base layer's normalised phase.
    #[serde(default)]
    pub sync: bool,
}

/// A marker on a clip.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MarkerSpec {
    /// Clip name.
    pub clip: Spanned<String>,
    /// Marker name.
    pub name: String,
    /// Time in the clip, seconds.
    #[serde(deserialize_with = "marker_time")]
    pub time: Spanned<f32>,
}

/// A blend space.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BlendSpaceSpec {
    /// Name.
    pub name: String,
    /// Points.
    pub points: Vec<BlendPoint>,
}

/// A point of a blend space: 1 or 2 coordinates.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BlendPoint {
    /// Clip name.
    pub clip: Spanned<String>,
    /// Position.
    #[serde(deserialize_with = "at")]
    pub at: Spanned<Vec<f32>>,
}

/// An IK chain.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IkSpec {
    /// Name.
    pub name: String,
    /// `two_bone` or `look_at`.
    pub kind: Spanned<String>,
    /// Two-bone joints.
    pub root: Option<Spanned<String>>,
    /// Two-bone middle joint.
    pub mid: Option<Spanned<String>>,
    /// Two-bone tip.
    pub tip: Option<Spanned<String>>,
    /// Interior angle range at the middle joint, degrees (default 5..180).
    #[serde(default, deserialize_with = "bend_deg")]
    pub bend_deg: Option<[f32; 2]>,
    /// Look-at joint.
    pub joint: Option<Spanned<String>>,
    /// Look-at local forward axis (default +Z).
    #[serde(default, deserialize_with = "forward")]
    pub forward: Option<[f32; 3]>,
    /// Look-at largest turn, degrees (default 70).
    #[serde(default, deserialize_with = "max_angle_deg")]
    pub max_angle_deg: Option<f32>,
}

/// One character.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CharacterDef {
    /// Name (timeline entries and handlers refer to it).
    pub name: Spanned<String>,
    /// Asset name.
    pub asset: Spanned<String>,
    /// Position, metres.
    #[serde(default, deserialize_with = "position")]
    pub position: [f32; 3],
    /// Heading, degrees about +Y.
    #[serde(default, deserialize_with = "yaw_deg")]
    pub yaw_deg: f32,
    /// Clip to start looping on the base layer.
    pub clip: Option<Spanned<String>>,
    /// Attach the ragdoll at spawn (kinematic, so other ragdolls can hit it).
    #[serde(default)]
    pub ragdoll: bool,
}

/// A crowd: `count` characters with seeded random clips, phases and positions.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CrowdDef {
    /// Name (members are `NAME0`, `NAME1`, …; the name matches all of them).
    pub name: Spanned<String>,
    /// Asset name.
    pub asset: Spanned<String>,
    /// How many.
    pub count: Spanned<u32>,
    /// Clips to choose from (uniformly).
    pub clips: Vec<Spanned<String>>,
    /// Extent (x, z) of the area they stand in, centred on the origin, metres.
    #[serde(default = "default_area", deserialize_with = "area")]
    pub area: [f32; 2],
    /// Start each at a random phase of its clip.
    #[serde(default = "yes")]
    pub random_phase: bool,
    /// Playback speed range.
    #[serde(default = "default_speed", deserialize_with = "crowd_speed")]
    pub speed: [f32; 2],
}

fn default_area() -> [f32; 2] {
    [20.0, 20.0]
}

fn yes() -> bool {
    true
}

fn default_speed() -> [f32; 2] {
    [1.0, 1.0]
}

/// A timeline entry: an [`Action`] at a time (seconds) or a tick.
///
/// In the file the entry is one table: `at` or `tick` beside the action's keys. Reading it
/// takes `at` and `tick` out of the table as they come and hands every other key straight
/// to [`Action`]'s derived reader, so every value keeps its span (`#[serde(flatten)]` would
/// buffer the values and lose them) and an unknown key is refused at its position with
/// every key of an entry listed.
#[derive(Debug)]
pub struct TimelineEntry {
    /// Seconds from the start.
    pub at: Option<Spanned<f32>>,
    /// Or a tick number (1 is the first computed tick).
    pub tick: Option<Spanned<u64>>,
    /// The command.
    pub action: Action,
}

/// Every key of a timeline entry: its own, then [`Action`]'s (an unknown key's error lists
/// them; a test checks the list against [`Action`]).
const TIMELINE_KEYS: &[&str] = &[
    "at",
    "tick",
    "do",
    "character",
    "layer",
    "clip",
    "space",
    "duration",
    "easing",
    "mode",
    "at_marker",
    "value",
    "param",
    "target",
    "chain",
    "position",
    "pole",
    "yaw_deg",
    "joint",
    "impulse",
    "stiffness",
    "damping",
    "clip_down",
];

impl<'de> Deserialize<'de> for TimelineEntry {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        deserializer.deserialize_struct("TimelineEntry", TIMELINE_KEYS, EntryVisitor)
    }
}

/// Reads a timeline entry's table: the timing keys aside, the rest as an [`Action`].
struct EntryVisitor;

impl<'de> Visitor<'de> for EntryVisitor {
    type Value = TimelineEntry;

    fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("struct TimelineEntry")
    }

    fn visit_map<A: MapAccess<'de>>(self, map: A) -> Result<TimelineEntry, A::Error> {
        let mut keys = TimingKeys {
            map,
            at: None,
            tick: None,
        };
        let action = Action::deserialize(MapAccessDeserializer::new(&mut keys))?;
        Ok(TimelineEntry {
            at: keys.at,
            tick: keys.tick,
            action,
        })
    }
}

/// A timeline entry's table as [`Action`] sees it: `at` and `tick` are read into their
/// slots as the keys go by, and never reach the action.
struct TimingKeys<A> {
    map: A,
    at: Option<Spanned<f32>>,
    tick: Option<Spanned<u64>>,
}

impl<'de, A: MapAccess<'de>> MapAccess<'de> for TimingKeys<A> {
    type Error = A::Error;

    fn next_key_seed<K: DeserializeSeed<'de>>(
        &mut self,
        mut seed: K,
    ) -> Result<Option<K::Value>, A::Error> {
        loop {
            match self.map.next_key_seed(KeySplit(seed))? {
                None => return Ok(None),
                Some(Key::Action(key)) => return Ok(Some(key)),
                Some(Key::At(back)) => {
                    self.at = Some(self.map.next_value()?);
                    seed = back;
                }
                Some(Key::Tick(back)) => {
                    self.tick = Some(self.map.next_value()?);
                    seed = back;
                }
            }
        }
    }

    fn next_value_seed<V: DeserializeSeed<'de>>(&mut self, seed: V) -> Result<V::Value, A::Error> {
        self.map.next_value_seed(seed)
    }
}

/// One key of a timeline entry: a timing key (with the action's key reader handed back for
/// the next key) or one of the action's keys, as the action's reader read it.
enum Key<K, V> {
    At(K),
    Tick(K),
    Action(V),
}

/// Reads one key of a timeline entry: `at` and `tick` are kept aside, any other goes to the
/// action's key reader `K`; a key neither knows is refused with every entry key listed.
struct KeySplit<K>(K);

impl<'de, K: DeserializeSeed<'de>> DeserializeSeed<'de> for KeySplit<K> {
    type Value = Key<K, K::Value>;

    fn deserialize<D: Deserializer<'de>>(self, deserializer: D) -> Result<Self::Value, D::Error> {
        deserializer.deserialize_identifier(self)
    }
}

impl<'de, K: DeserializeSeed<'de>> Visitor<'de> for KeySplit<K> {
    type Value = Key<K, K::Value>;

    fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("field identifier")
    }

    fn visit_str<E: de::Error>(self, key: &str) -> Result<Self::Value, E> {
        match key {
            "at" => Ok(Key::At(self.0)),
            "tick" => Ok(Key::Tick(self.0)),
            _ => self
                .0
                .deserialize(StrDeserializer::<E>::new(key))
                .map(Key::Action)
                .map_err(|_| E::unknown_field(key, TIMELINE_KEYS)),
        }
    }
}

/// An event handler: when `event` happens (optionally for a character, clip, marker), do the
/// actions on the next tick.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Handler {
    /// Event name (`clip_ended`, `clip_looped`, `marker`, …).
    pub event: Spanned<String>,
    /// Only for this character (or crowd).
    pub character: Option<Spanned<String>>,
    /// Only for this clip.
    pub clip: Option<Spanned<String>>,
    /// Only for this marker.
    pub marker: Option<Spanned<String>>,
    /// What to do; `character` defaults to the event's.
    pub then: Vec<Action>,
}

/// One command.
#[derive(Debug, Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub struct Action {
    /// The command: `play`, `crossfade`, `queue`, `stop`, `speed`, `seek`, `weight`,
    /// `play_space`, `param`, `morph`, `ik`, `place`.
    #[serde(rename = "do")]
    pub op: Spanned<String>,
    /// Target character or crowd (handlers: default the event's character).
    pub character: Option<Spanned<String>>,
    /// Layer name (default the base layer).
    pub layer: Option<Spanned<String>>,
    /// Clip name.
    pub clip: Option<Spanned<String>>,
    /// Blend space name.
    pub space: Option<Spanned<String>>,
    /// Fade or ramp duration, seconds.
    #[serde(default, deserialize_with = "duration")]
    pub duration: f32,
    /// Easing name.
    pub easing: Option<Spanned<String>>,
    /// `loop` (default), `once`, `ping_pong`.
    pub mode: Option<Spanned<String>>,
    /// Queue: start at this marker of the current clip.
    pub at_marker: Option<Spanned<String>>,
    /// Speed, seek time, layer weight, morph weight, IK weight.
    #[serde(default, deserialize_with = "value")]
    pub value: Option<f32>,
    /// Blend space parameter.
    #[serde(default, deserialize_with = "param")]
    pub param: Option<Vec<f32>>,
    /// Morph target name or index.
    pub target: Option<Spanned<String>>,
    /// IK chain name.
    pub chain: Option<Spanned<String>>,
    /// IK target / place position.
    #[serde(default, deserialize_with = "position")]
    pub position: Option<[f32; 3]>,
    /// IK pole position.
    #[serde(default, deserialize_with = "pole")]
    pub pole: Option<[f32; 3]>,
    /// Place heading, degrees.
    #[serde(default, deserialize_with = "yaw_deg")]
    pub yaw_deg: Option<f32>,
    /// Ragdoll: the joint hit or made limp.
    pub joint: Option<Spanned<String>>,
    /// Ragdoll: impulse in N·s.
    #[serde(default, deserialize_with = "impulse")]
    pub impulse: Option<[f32; 3]>,
    /// Ragdoll: motor stiffness.
    #[serde(default, deserialize_with = "stiffness")]
    pub stiffness: Option<f32>,
    /// Ragdoll: motor damping.
    #[serde(default, deserialize_with = "damping")]
    pub damping: Option<f32>,
    /// Blend back: the clip when lying face down (`clip` is the face-up one).
    pub clip_down: Option<Spanned<String>>,
}

/// A camera keyframe (the render issue follows the path).
#[derive(Debug, Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub struct CameraKey {
    /// Seconds.
    #[serde(deserialize_with = "camera_t")]
    pub t: Spanned<f32>,
    /// Eye position.
    #[serde(deserialize_with = "position")]
    pub position: [f32; 3],
    /// Look-at point.
    #[serde(deserialize_with = "target")]
    pub target: [f32; 3],
    /// Vertical field of view, degrees.
    #[serde(default = "default_fov", deserialize_with = "fov_deg")]
    pub fov_deg: f32,
}

fn default_fov() -> f32 {
    45.0
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The message `text` is refused with, and the text its span covers.
    fn refusal(text: &str) -> (String, String) {
        let e = toml::from_str::<ScenarioFile>(text).expect_err(text);
        let at = e.span().map_or_else(String::new, |s| text[s].to_owned());
        (e.message().to_owned(), at)
    }

    /// serde's list of expected keys: `a`, `b`, `c`.
    fn listed(keys: &[&str]) -> String {
        let quoted: Vec<String> = keys.iter().map(|k| format!("`{k}`")).collect();
        quoted.join(", ")
    }

    const ENTRY: &str = "[[timeline]]\nat = 1.5\ncharacter = \"a\"\ndo = \"stop\"\n";

    #[test]
    fn a_timeline_entry_keeps_the_spans_of_its_timing_and_its_action() {
        let file: ScenarioFile = toml::from_str(ENTRY).unwrap();
        let entry = &file.timeline[0];
        let at = entry.at.as_ref().unwrap();
        assert_eq!((*at.get_ref(), &ENTRY[at.span()]), (1.5, "1.5"));
        assert!(entry.tick.is_none());
        let op = &entry.action.op;
        assert_eq!(
            (op.get_ref().as_str(), &ENTRY[op.span()]),
            ("stop", "\"stop\"")
        );
        let who = entry.action.character.as_ref().unwrap();
        assert_eq!(&ENTRY[who.span()], "\"a\"");
    }

    #[test]
    fn an_unknown_timeline_key_is_refused_at_the_key_with_every_entry_key_listed() {
        let (message, at) = refusal(&format!("{ENTRY}sped = 2.0\n"));
        assert_eq!(at, "sped");
        assert_eq!(
            message,
            format!(
                "unknown field `sped`, expected one of {}",
                listed(TIMELINE_KEYS)
            )
        );
    }

    #[test]
    fn the_entry_keys_are_the_timing_keys_then_every_action_key() {
        let e = toml::from_str::<Action>("nope = 1\n").unwrap_err();
        let action_keys = e.message().split("expected one of ").nth(1).unwrap();
        assert_eq!(TIMELINE_KEYS[..2], ["at", "tick"]);
        assert_eq!(action_keys, listed(&TIMELINE_KEYS[2..]));
    }

    #[test]
    fn a_bad_timeline_value_is_refused_at_the_value() {
        let cases = [
            (
                "at = \"soon\"\ndo = \"stop\"\n",
                "invalid type: string \"soon\", expected f32",
                "\"soon\"",
            ),
            (
                "tick = -1\ndo = \"stop\"\n",
                "invalid value: integer `-1`, expected u64",
                "-1",
            ),
            (
                "at = 1.0\ndo = \"speed\"\nvalue = \"fast\"\n",
                "invalid type: string \"fast\", expected f32",
                "\"fast\"",
            ),
            (
                "at = 1.0\ncharacter = \"a\"\n",
                "missing field `do`",
                "[[timeline]]",
            ),
        ];
        for (entry, message, at) in cases {
            let refused = refusal(&format!("[[timeline]]\n{entry}"));
            assert_eq!(refused, (message.to_owned(), at.to_owned()), "{entry}");
        }
    }

    #[test]
    fn a_number_that_is_not_finite_is_refused_where_it_is_written_naming_its_key() {
        let cases = [
            (
                "[[character]]\nname = \"a\"\nasset = \"x\"\nposition = [nan, 0.0, 0.0]\n",
                "[nan, 0.0, 0.0]",
                "`position` must be finite and within ±10000 (metres), got NaN",
            ),
            (
                "[[character]]\nname = \"a\"\nasset = \"x\"\nyaw_deg = inf\n",
                "inf",
                "`yaw_deg` must be a finite number: not nan or inf, and within ±3.4e38 (degrees), got inf",
            ),
            (
                "[[crowd]]\nname = \"c\"\nasset = \"x\"\ncount = 3\narea = [1e39, 1.0]\n",
                "[1e39, 1.0]",
                "`area` must be finite, more than 0 and at most 20000 (metres), got inf",
            ),
            (
                "[[timeline]]\nat = 1.0\ndo = \"speed\"\nvalue = nan\n",
                "nan",
                "`value` must be a finite number: not nan or inf, and within ±3.4e38, got NaN",
            ),
            (
                "[[timeline]]\nat = 1.0\ndo = \"place\"\nposition = [0.0, -inf, 0.0]\n",
                "[0.0, -inf, 0.0]",
                "`position` must be finite and within ±10000 (metres), got -inf",
            ),
        ];
        for (text, at, message) in cases {
            assert_eq!(refusal(text), (message.to_owned(), at.to_owned()), "{text}");
        }
    }

    #[test]
    fn a_vector_is_read_with_exactly_its_length() {
        let (message, at) = refusal(
            "[[character]]\nname = \"a\"\nasset = \"x\"\nposition = [1.0, 2.0, 3.0, 4.0]\n",
        );
        assert_eq!(at, "[1.0, 2.0, 3.0, 4.0]");
        assert_eq!(
            message,
            "`position` must be a list of exactly 3 numbers, got 4"
        );
    }

    #[test]
    fn a_handler_action_has_no_timing_keys() {
        let text = "[[on]]\nevent = \"clip_ended\"\nthen = [{ do = \"stop\", at = 1.0 }]\n";
        let (message, at) = refusal(text);
        assert_eq!(at, "at");
        assert!(
            message.starts_with("unknown field `at`, expected one of `do`,"),
            "{message}"
        );
    }
}
