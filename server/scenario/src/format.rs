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
    #[serde(default = "default_duration", deserialize_with = "finite")]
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
    #[serde(default, deserialize_with = "finite")]
    pub gravity: Option<[f32; 3]>,
    /// Contact force in newtons over which a ragdoll body raises an `impact` event.
    #[serde(default, deserialize_with = "finite")]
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
    #[serde(default, deserialize_with = "finite")]
    pub y: f32,
    /// Box or sphere centre.
    #[serde(default, deserialize_with = "finite")]
    pub center: [f32; 3],
    /// Box half extents.
    #[serde(default, deserialize_with = "finite")]
    pub half_extents: Option<[f32; 3]>,
    /// Box heading, degrees.
    #[serde(default, deserialize_with = "finite")]
    pub yaw_deg: f32,
    /// Sphere radius.
    #[serde(default, deserialize_with = "finite")]
    pub radius: Option<f32>,
}

/// Values whose every number must be finite (nan, inf and numbers beyond f32's range, which
/// TOML's 1e39 becomes, are refused where they are written).
trait Finite {
    fn all_finite(&self) -> bool;
}

impl Finite for f32 {
    fn all_finite(&self) -> bool {
        self.is_finite()
    }
}

impl<const N: usize> Finite for [f32; N] {
    fn all_finite(&self) -> bool {
        self.iter().all(|v| v.is_finite())
    }
}

impl Finite for Vec<f32> {
    fn all_finite(&self) -> bool {
        self.iter().all(|v| v.is_finite())
    }
}

impl<T: Finite> Finite for Option<T> {
    fn all_finite(&self) -> bool {
        self.as_ref().is_none_or(Finite::all_finite)
    }
}

impl<T: Finite> Finite for Spanned<T> {
    fn all_finite(&self) -> bool {
        self.get_ref().all_finite()
    }
}

/// Reads a number (or numbers) that must be finite (`deserialize_with`).
fn finite<'de, D, T>(d: D) -> Result<T, D::Error>
where
    D: serde::Deserializer<'de>,
    T: Deserialize<'de> + Finite,
{
    let v = T::deserialize(d)?;
    if v.all_finite() {
        Ok(v)
    } else {
        Err(serde::de::Error::custom(
            "must be a finite number: not nan or inf, and within ±3.4e38",
        ))
    }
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
    #[serde(default = "one", deserialize_with = "finite")]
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
    #[serde(default, deserialize_with = "finite")]
    pub rotate_deg: [f32; 3],
    /// Metres.
    #[serde(default, deserialize_with = "finite")]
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
    #[serde(deserialize_with = "finite")]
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
    #[serde(deserialize_with = "finite")]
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
    #[serde(default, deserialize_with = "finite")]
    pub bend_deg: Option<[f32; 2]>,
    /// Look-at joint.
    pub joint: Option<Spanned<String>>,
    /// Look-at local forward axis (default +Z).
    #[serde(default, deserialize_with = "finite")]
    pub forward: Option<[f32; 3]>,
    /// Look-at largest turn, degrees (default 70).
    #[serde(default, deserialize_with = "finite")]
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
    #[serde(default, deserialize_with = "finite")]
    pub position: [f32; 3],
    /// Heading, degrees about +Y.
    #[serde(default, deserialize_with = "finite")]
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
    #[serde(default = "default_area", deserialize_with = "finite")]
    pub area: [f32; 2],
    /// Start each at a random phase of its clip.
    #[serde(default = "yes")]
    pub random_phase: bool,
    /// Playback speed range.
    #[serde(default = "default_speed", deserialize_with = "finite")]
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
    #[serde(default, deserialize_with = "finite")]
    pub duration: f32,
    /// Easing name.
    pub easing: Option<Spanned<String>>,
    /// `loop` (default), `once`, `ping_pong`.
    pub mode: Option<Spanned<String>>,
    /// Queue: start at this marker of the current clip.
    pub at_marker: Option<Spanned<String>>,
    /// Speed, seek time, layer weight, morph weight, IK weight.
    #[serde(default, deserialize_with = "finite")]
    pub value: Option<f32>,
    /// Blend space parameter.
    #[serde(default, deserialize_with = "finite")]
    pub param: Option<Vec<f32>>,
    /// Morph target name or index.
    pub target: Option<Spanned<String>>,
    /// IK chain name.
    pub chain: Option<Spanned<String>>,
    /// IK target / place position.
    #[serde(default, deserialize_with = "finite")]
    pub position: Option<[f32; 3]>,
    /// IK pole position.
    #[serde(default, deserialize_with = "finite")]
    pub pole: Option<[f32; 3]>,
    /// Place heading, degrees.
    #[serde(default, deserialize_with = "finite")]
    pub yaw_deg: Option<f32>,
    /// Ragdoll: the joint hit or made limp.
    pub joint: Option<Spanned<String>>,
    /// Ragdoll: impulse in N·s.
    #[serde(default, deserialize_with = "finite")]
    pub impulse: Option<[f32; 3]>,
    /// Ragdoll: motor stiffness.
    #[serde(default, deserialize_with = "finite")]
    pub stiffness: Option<f32>,
    /// Ragdoll: motor damping.
    #[serde(default, deserialize_with = "finite")]
    pub damping: Option<f32>,
    /// Blend back: the clip when lying face down (`clip` is the face-up one).
    pub clip_down: Option<Spanned<String>>,
}

/// A camera keyframe (the render issue follows the path).
#[derive(Debug, Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub struct CameraKey {
    /// Seconds.
    #[serde(deserialize_with = "finite")]
    pub t: Spanned<f32>,
    /// Eye position.
    #[serde(deserialize_with = "finite")]
    pub position: [f32; 3],
    /// Look-at point.
    #[serde(deserialize_with = "finite")]
    pub target: [f32; 3],
    /// Vertical field of view, degrees.
    #[serde(default = "default_fov", deserialize_with = "finite")]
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
    fn a_number_that_is_not_finite_is_refused_where_it_is_written() {
        let finite = "must be a finite number: not nan or inf, and within ±3.4e38";
        let cases = [
            (
                "[[character]]\nname = \"a\"\nasset = \"x\"\nposition = [nan, 0.0, 0.0]\n",
                "[nan, 0.0, 0.0]",
            ),
            (
                "[[character]]\nname = \"a\"\nasset = \"x\"\nyaw_deg = inf\n",
                "inf",
            ),
            (
                "[[crowd]]\nname = \"c\"\nasset = \"x\"\ncount = 3\narea = [1e39, 1.0]\n",
                "[1e39, 1.0]",
            ),
            (
                "[[timeline]]\nat = 1.0\ndo = \"speed\"\nvalue = nan\n",
                "nan",
            ),
            (
                "[[timeline]]\nat = 1.0\ndo = \"place\"\nposition = [0.0, -inf, 0.0]\n",
                "[0.0, -inf, 0.0]",
            ),
        ];
        for (text, at) in cases {
            assert_eq!(refusal(text), (finite.to_owned(), at.to_owned()), "{text}");
        }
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
