//! The layout of a stream: which channels of which joints are coded, their defaults and
//! their quantisation precision. Sent once, before the first frame; both ends derive the
//! channel order from it.
//!
//! Node 0 is the character's world transform; nodes `1..=n` are the skeleton's joints in
//! the skeleton's order, skeleton roots having node 0 as parent.

use rigstream_anim::glam::{Quat, Vec3};
use rigstream_anim::{NO_PARENT, Transform};

use crate::CodecError;
use crate::bytes::ByteReader;

/// The layout format version written by this crate: 2 gives each rotation its residual
/// unit as an integer (`rot_unit`); version 1 (still read) gave a power of two as `rot_bits`.
pub const LAYOUT_VERSION: u8 = 2;
/// The coarsest residual unit of a rotation, in fine-grid steps (`2^20`: 4 bits).
pub const MAX_ROT_UNIT: u32 = 1 << 20;
/// Most nodes (world + joints) a layout may have.
pub const MAX_NODES: usize = rigstream_anim::MAX_JOINTS + 1;
/// Most morph weights a layout may have.
pub const MAX_MORPH_WEIGHTS: usize = 1024;
/// Distance of the error metric's virtual vertices from their joint, in metres.
pub const VIRTUAL_VERTEX_M: f32 = 0.03;
/// Fewest and most bits per smallest-three component.
pub const ROT_BITS_RANGE: (u8, u8) = (4, 24);
/// Half the range of a smallest-three component: `1/√2` as f32.
pub const HALF_RANGE: f32 = std::f32::consts::FRAC_1_SQRT_2;
/// Angle error (radians) per unit of grid step assumed for a smallest-three quaternion.
/// The strict worst case is 4 (three components off by step/2, the reconstructed one by
/// up to √3·step, the angle twice the quaternion error); 2 is what the errors reach in
/// practice.
pub const ANGLE_PER_STEP: f32 = 2.0;
/// Fraction of a share given to a coded translation's rounding: translations are cheap
/// (one joint in most rigs) and their error adds to every vertex below them. 0.5 gave the
/// smallest streams over the test BVHs with format version 2 (0.25: 1.931 / 1.220 bytes per
/// joint at 60 Hz, exact / preview; 0.4: 1.927 / 1.214; 0.5: 1.921 / 1.213; 0.7: 1.922 /
/// 1.219; 1.0: 1.941 / 1.233).
pub const TRANSLATION_SHARE: f32 = 0.5;
/// The crowd profile's [`Profile::margin`]: without error diffusion the encoder refines
/// more joints at a given precision, and each refinement (an escape, 122 bits, and a lost
/// velocity) costs more than a finer step. Over the 15 test BVH takes at 60 Hz (bytes per
/// real joint-frame, refined joint-frames): 0.8: 1.242, 0 %; 0.9: 1.206, 0.01 %; 1.0:
/// 1.177, 0.02 %; 1.05: 1.169, 0.06 %; 1.1: 1.166, 0.14 %; 1.2: 1.182, 0.41 %; 1.4: 1.425,
/// 2.2 %; 1.6: 2.110, 6.4 %. 1.05 keeps refinements (which the batched path hands to the
/// lane's own encoder when one joint's escape cannot hold the bound) rare.
pub const CROWD_MARGIN: f32 = 1.05;

/// `√2 / (2^b − 1)` in f32 for b in 1..=24 (index 0 and 25.. unused).
const ROT_STEPS: [f32; 32] = {
    let mut t = [1.0f32; 32];
    let mut b = 1;
    while b <= ROT_BITS_RANGE.1 as usize {
        t[b] = (2.0 * HALF_RANGE) / ((1u32 << b) - 1) as f32;
        b += 1;
    }
    t
};

const INV_ROT_STEPS: [f32; 32] = {
    let mut t = [1.0f32; 32];
    let mut b = 1;
    while b <= ROT_BITS_RANGE.1 as usize {
        t[b] = 1.0 / ROT_STEPS[b];
        b += 1;
    }
    t
};

/// An error-bounded (or raw) coding profile.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Profile {
    /// f32 values, no quantisation: for debugging.
    Raw = 0,
    /// Virtual-vertex error ≤ 0.1 mm.
    Exact = 1,
    /// Virtual-vertex error ≤ 1 mm.
    Preview = 2,
    /// Virtual-vertex error ≤ 1 mm, cheap to encode: no error diffusion and Rice-coded
    /// deltas (frame kinds 5 and 6, [`crate::crowd`]), for crowds of many characters.
    Crowd = 3,
}

impl Profile {
    /// Every profile.
    pub const ALL: [Profile; 4] = [
        Profile::Raw,
        Profile::Exact,
        Profile::Preview,
        Profile::Crowd,
    ];

    /// The profile's error bound in metres (0 for raw).
    pub fn bound_m(self) -> f32 {
        match self {
            Profile::Raw => 0.0,
            Profile::Exact => 1e-4,
            Profile::Preview | Profile::Crowd => 1e-3,
        }
    }

    /// How much coarser than the precision model [`Layout::build`] quantises. The encoder
    /// checks every frame and sends joints exactly where the bound would be passed, so this
    /// trades residual bits against those refinements: chosen for the smallest streams over
    /// the 15 test BVH takes at 60 Hz (`docs/wire-format.md`).
    pub fn margin(self) -> f32 {
        match self {
            Profile::Raw => 1.0,
            Profile::Exact => 2.0,
            Profile::Preview => 2.0,
            Profile::Crowd => CROWD_MARGIN,
        }
    }

    /// The quantisation step of morph weights.
    pub fn morph_step(self) -> f32 {
        match self {
            Profile::Raw => 0.0,
            Profile::Exact => 1.0 / 65536.0,
            Profile::Preview | Profile::Crowd => 1.0 / 4096.0,
        }
    }

    /// The profile's name: `raw`, `exact`, `preview`, `crowd`.
    pub fn name(self) -> &'static str {
        match self {
            Profile::Raw => "raw",
            Profile::Exact => "exact",
            Profile::Preview => "preview",
            Profile::Crowd => "crowd",
        }
    }

    /// Parses a profile name.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|p| p.name() == name)
    }

    fn from_byte(b: u8) -> Result<Self, CodecError> {
        Self::ALL
            .into_iter()
            .find(|p| *p as u8 == b)
            .ok_or_else(|| CodecError::Malformed(format!("unknown profile {b}")))
    }
}

/// Which parts of a node's transform are coded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Channels {
    /// Rotation is coded.
    pub rotation: bool,
    /// Translation is coded.
    pub translation: bool,
    /// Scale is coded.
    pub scale: bool,
}

impl Channels {
    /// Every channel.
    pub const ALL: Self = Self {
        rotation: true,
        translation: true,
        scale: true,
    };
    /// No channel.
    pub const NONE: Self = Self {
        rotation: false,
        translation: false,
        scale: false,
    };

    fn bits(self) -> u8 {
        u8::from(self.rotation) | u8::from(self.translation) << 1 | u8::from(self.scale) << 2
    }

    fn from_bits(b: u8) -> Self {
        Self {
            rotation: b & 1 != 0,
            translation: b & 2 != 0,
            scale: b & 4 != 0,
        }
    }

    /// Whether any channel is coded.
    pub fn any(self) -> bool {
        self.rotation || self.translation || self.scale
    }

    /// The number of scalar channels (3 per coded part).
    pub fn scalar_count(self) -> usize {
        3 * (usize::from(self.rotation) + usize::from(self.translation) + usize::from(self.scale))
    }
}

/// One node of a layout.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeLayout {
    /// Parent node, or [`NO_PARENT`] for node 0.
    pub parent: u16,
    /// Coded channels.
    pub channels: Channels,
    /// The value of channels that are not coded, and the origin of coded translations and
    /// scales.
    pub default: Transform,
    /// Precision of the rotation's residuals: a residual unit is `rot_unit` steps of the
    /// 24-bit fine grid, 1..=[`MAX_ROT_UNIT`] (0 when rotation is not coded or the profile is
    /// raw).
    pub rot_unit: u32,
    /// Translation quantisation step in metres (0 when not coded or raw).
    pub trans_step: f32,
    /// Scale quantisation step (0 when not coded or raw).
    pub scale_step: f32,
}

/// What a stream codes and how precisely. Built once per (skeleton, channels, profile) and
/// shared by every encoder and decoder of that stream.
#[derive(Debug, Clone, PartialEq)]
pub struct Layout {
    /// The profile the precision was chosen for.
    pub profile: Profile,
    /// The error bound (metres) the precision was chosen for.
    pub bound_m: f32,
    /// Node 0 is the world transform, nodes 1.. the joints.
    pub nodes: Vec<NodeLayout>,
    /// Default morph weights (every morph weight is coded).
    pub morph_defaults: Vec<f32>,
    /// Morph weight step (0 for raw).
    pub morph_step: f32,
    /// Whether the physics blend weight is coded.
    pub physics: bool,
    /// Physics weight step (0 for raw).
    pub physics_step: f32,
}

/// The inputs of [`Layout::build`].
#[derive(Debug, Clone)]
pub struct LayoutSpec<'a> {
    /// Joint parents (parents first, [`NO_PARENT`] for roots).
    pub parents: &'a [u16],
    /// Rest pose: the value of uncoded channels and the precision model's bone lengths.
    pub rest: &'a [Transform],
    /// Coded channels per joint.
    pub channels: &'a [Channels],
    /// Coded channels of the world transform.
    pub world: Channels,
    /// Default morph weights (their count is the number coded).
    pub morph_defaults: &'a [f32],
    /// Whether to code a physics blend weight.
    pub physics: bool,
}

impl Layout {
    /// Chooses per-joint precision so that, in the worst case, every virtual vertex (3 cm
    /// from each joint along its axes) is within the profile's bound after FK of the
    /// decoded pose.
    ///
    /// The model: with error compensation each coded rotation contributes its own angle
    /// error `δ_k` times the distance to the vertices it turns (its reach `R_k`: the longest
    /// bone to a child, extended through children that inherit the orientation because
    /// their rotation is not coded, at least 3 cm; beyond a re-oriented child the error is
    /// only a displacement carried down); each coded translation contributes its own rounding. The
    /// contributions of different joints are independent, so they add in quadrature: each
    /// gets `share = margin · bound / √n_k`, `n_k` the most contributions a vertex below `k`
    /// has, and `δ_k = share / R_k`. A rotation gets `⌈log2(√2 / (δ_k / 2))⌉` bits per
    /// component ([`ANGLE_PER_STEP`]), a translation a step of `share / 4 · 2/√3`.
    ///
    /// # Errors
    /// [`CodecError::PoseMismatch`] when the arrays disagree in length, parents are not
    /// ordered, values are not finite, or the counts pass the layout limits.
    pub fn build(spec: &LayoutSpec<'_>, profile: Profile) -> Result<Layout, CodecError> {
        Self::build_with_margin(spec, profile, profile.margin())
    }

    /// [`Layout::build`] for a character placed at world scale `world_scale`: the world
    /// node's default scale (the origin of a coded world scale) is `world_scale`, so the
    /// precision model measures bones, reaches and translation steps in metres of world
    /// space as a viewer sees them. A world scale `s` multiplies every error below the
    /// world node by `s`, so a layout built at scale 1 holds its bound at scales up to 1
    /// and needs this one above (a chain builds it at its first frame's world scale,
    /// [`crate::CharacterChains`]).
    ///
    /// # Errors
    /// As [`Layout::build`]; [`CodecError::PoseMismatch`] for a world scale that is not
    /// finite or has a component of 0.
    pub fn build_for_world_scale(
        spec: &LayoutSpec<'_>,
        profile: Profile,
        world_scale: Vec3,
    ) -> Result<Layout, CodecError> {
        if !world_scale.is_finite() || world_scale.cmpeq(Vec3::ZERO).any() {
            return Err(CodecError::PoseMismatch(format!(
                "world scale {world_scale} must be finite and non-zero"
            )));
        }
        Self::build_inner(spec, profile, profile.margin(), world_scale)
    }

    /// [`Layout::build`] with the worst-case precision model scaled by `margin` (1 = the
    /// strict worst case; larger is coarser).
    ///
    /// # Errors
    /// As [`Layout::build`].
    pub fn build_with_margin(
        spec: &LayoutSpec<'_>,
        profile: Profile,
        margin: f32,
    ) -> Result<Layout, CodecError> {
        Self::build_inner(spec, profile, margin, Vec3::ONE)
    }

    fn build_inner(
        spec: &LayoutSpec<'_>,
        profile: Profile,
        margin: f32,
        world_scale: Vec3,
    ) -> Result<Layout, CodecError> {
        let n = spec.parents.len();
        if spec.rest.len() != n || spec.channels.len() != n {
            return Err(CodecError::PoseMismatch(format!(
                "{} parents, {} rest transforms, {} channel sets: they must be equal",
                n,
                spec.rest.len(),
                spec.channels.len()
            )));
        }
        if n + 1 > MAX_NODES {
            return Err(CodecError::LimitExceeded {
                what: "joint count",
                got: n as u64,
                max: (MAX_NODES - 1) as u64,
            });
        }
        if spec.morph_defaults.len() > MAX_MORPH_WEIGHTS {
            return Err(CodecError::LimitExceeded {
                what: "morph weight count",
                got: spec.morph_defaults.len() as u64,
                max: MAX_MORPH_WEIGHTS as u64,
            });
        }
        let mut nodes = Vec::with_capacity(n + 1);
        nodes.push(NodeLayout {
            parent: NO_PARENT,
            channels: spec.world,
            default: Transform {
                scale: world_scale,
                ..Transform::IDENTITY
            },
            rot_unit: 0,
            trans_step: 0.0,
            scale_step: 0.0,
        });
        for j in 0..n {
            let p = spec.parents[j];
            if p != NO_PARENT && p as usize >= j {
                return Err(CodecError::PoseMismatch(format!(
                    "joint {j} has parent {p}: parents must come first"
                )));
            }
            if !spec.rest[j].is_finite() {
                return Err(CodecError::PoseMismatch(format!(
                    "rest transform of joint {j} is not finite"
                )));
            }
            let mut rest = spec.rest[j];
            rest.rotation = rest.rotation.normalize();
            nodes.push(NodeLayout {
                parent: if p == NO_PARENT { 0 } else { p + 1 },
                channels: spec.channels[j],
                default: rest,
                rot_unit: 0,
                trans_step: 0.0,
                scale_step: 0.0,
            });
        }
        if spec.morph_defaults.iter().any(|w| !w.is_finite()) {
            return Err(CodecError::PoseMismatch(
                "default morph weight is not finite".into(),
            ));
        }
        let mut layout = Layout {
            profile,
            bound_m: profile.bound_m(),
            nodes,
            morph_defaults: spec.morph_defaults.to_vec(),
            morph_step: profile.morph_step(),
            physics: spec.physics,
            physics_step: if profile == Profile::Raw {
                0.0
            } else {
                1.0 / 4096.0
            },
        };
        if profile != Profile::Raw {
            layout.allocate_precision(margin);
        }
        Ok(layout)
    }

    fn allocate_precision(&mut self, margin: f32) {
        let count = self.nodes.len();
        let bound = self.bound_m * margin;
        // A node whose rotation and translation are both coded is re-anchored: with error
        // compensation, errors above it move neither its position nor its orientation.
        // (A coded rotation alone still leaves the position displaced, a coded translation
        // alone leaves the orientation turned, so errors keep flowing through those.)
        let anchored: Vec<bool> = self
            .nodes
            .iter()
            .map(|n| n.channels.translation && n.channels.rotation)
            .collect();
        // Contributions to the error of a vertex of node j, counted top-down along the
        // chain since the last anchor.
        let mut terms = vec![0u32; count];
        for j in 0..count {
            let node = &self.nodes[j];
            let inherited = if node.parent == NO_PARENT || anchored[j] {
                0
            } else {
                terms[node.parent as usize]
            };
            let own = u32::from(node.channels.rotation)
                + u32::from(node.channels.scale)
                + u32::from(node.channels.translation);
            terms[j] = inherited + own;
        }
        // Rest pose in model space: bone lengths and each node's accumulated scale, so the
        // precision is in metres whatever the units and scales of the rig.
        let mut model = vec![rigstream_anim::glam::Affine3A::IDENTITY; count];
        for j in 0..count {
            let local = self.nodes[j].default.to_affine();
            model[j] = match self.nodes[j].parent {
                NO_PARENT => local,
                p => model[p as usize] * local,
            };
        }
        let max_scale = |j: usize| -> f32 {
            let m = model[j].matrix3;
            m.x_axis
                .length()
                .max(m.y_axis.length())
                .max(m.z_axis.length())
                .max(1e-12)
        };
        // Bottom-up: the most terms below each node, and its reach: how far from the node
        // lie the vertices its orientation error turns. A child whose translation is coded
        // is re-positioned against the decoded parent, so the bone to it does not count; a
        // child whose rotation is coded is re-oriented, so what lies beyond it is only
        // displaced by the bone's error (one vector carried down), not turned further. Only
        // children that inherit the orientation extend the reach.
        let mut most = terms.clone();
        let mut reach = vec![VIRTUAL_VERTEX_M; count];
        for j in (1..count).rev() {
            let node = &self.nodes[j];
            let p = node.parent as usize;
            if !anchored[j] {
                most[p] = most[p].max(most[j]);
            }
            let bone =
                (Vec3::from(model[j].translation) - Vec3::from(model[p].translation)).length();
            let carried = if node.channels.translation { 0.0 } else { bone }
                + if node.channels.rotation {
                    0.0
                } else {
                    reach[j]
                };
            reach[p] = reach[p].max(carried);
        }
        let extent = rest_extent(&model);
        for j in 0..count {
            let share = bound / (most[j].max(1) as f32).sqrt();
            let node = &mut self.nodes[j];
            let delta = share / reach[j];
            if node.channels.rotation {
                let step = delta / ANGLE_PER_STEP;
                let unit = (step / Self::rot_step(crate::quant::FINE_BITS)).floor();
                node.rot_unit = unit.clamp(1.0, MAX_ROT_UNIT as f32) as u32;
            }
            // Steps are in the parent's units: divide by its accumulated scale.
            let parent_scale = match node.parent {
                NO_PARENT => 1.0,
                p => max_scale(p as usize),
            };
            if node.channels.translation {
                // Per-axis rounding ≤ step/2, so the vector error ≤ step·√3/2.
                node.trans_step = 2.0 * share / 3f32.sqrt() * TRANSLATION_SHARE / parent_scale;
            }
            if node.channels.scale {
                let own = node.default.scale.abs().min_element().max(1e-6);
                node.scale_step = if j == 0 {
                    own * world_scale_step(self.bound_m, extent)
                } else {
                    2.0 * delta / 3f32.sqrt() * own
                };
            }
        }
    }

    /// The number of skeleton joints (nodes minus the world node).
    pub fn joint_count(&self) -> usize {
        self.nodes.len() - 1
    }

    /// The number of scalar channels, in coding order: per node its rotation (3
    /// smallest-three components), translation (3), scale (3); then morph weights; then the
    /// physics weight.
    pub fn scalar_count(&self) -> usize {
        self.nodes
            .iter()
            .map(|n| n.channels.scalar_count())
            .sum::<usize>()
            + self.morph_defaults.len()
            + usize::from(self.physics)
    }

    /// The f32 grid step of a rotation component with `bits` bits: `√2 / (2^bits − 1)`,
    /// computed in f32.
    #[inline]
    pub fn rot_step(bits: u8) -> f32 {
        ROT_STEPS[bits as usize & 31]
    }

    /// `1 / rot_step(bits)` (used by the encoder only; not part of the format).
    #[inline]
    pub fn inv_rot_step(bits: u8) -> f32 {
        INV_ROT_STEPS[bits as usize & 31]
    }

    /// Serialises the layout.
    pub fn write(&self, out: &mut Vec<u8>) {
        out.push(LAYOUT_VERSION);
        out.push(self.profile as u8);
        out.extend_from_slice(&self.bound_m.to_le_bytes());
        out.extend_from_slice(&(self.nodes.len() as u16).to_le_bytes());
        for n in &self.nodes {
            out.extend_from_slice(&n.parent.to_le_bytes());
            out.push(n.channels.bits());
            let d = &n.default;
            for v in d.translation.to_array() {
                out.extend_from_slice(&v.to_le_bytes());
            }
            for v in d.rotation.to_array() {
                out.extend_from_slice(&v.to_le_bytes());
            }
            for v in d.scale.to_array() {
                out.extend_from_slice(&v.to_le_bytes());
            }
            out.extend_from_slice(&n.rot_unit.to_le_bytes());
            out.extend_from_slice(&n.trans_step.to_le_bytes());
            out.extend_from_slice(&n.scale_step.to_le_bytes());
        }
        out.extend_from_slice(&(self.morph_defaults.len() as u16).to_le_bytes());
        out.extend_from_slice(&self.morph_step.to_le_bytes());
        for w in &self.morph_defaults {
            out.extend_from_slice(&w.to_le_bytes());
        }
        out.push(u8::from(self.physics));
        out.extend_from_slice(&self.physics_step.to_le_bytes());
    }

    /// Parses and validates a layout from the front of `r`.
    ///
    /// # Errors
    /// [`CodecError::Truncated`], [`CodecError::UnsupportedVersion`],
    /// [`CodecError::LimitExceeded`] or [`CodecError::Malformed`] naming the bad field.
    pub fn read(r: &mut ByteReader<'_>) -> Result<Layout, CodecError> {
        let version = r.u8("layout version")?;
        if version == 0 || version > LAYOUT_VERSION {
            return Err(CodecError::UnsupportedVersion {
                what: "layout",
                got: version,
                supported: LAYOUT_VERSION,
            });
        }
        let profile = Profile::from_byte(r.u8("layout profile")?)?;
        let bound_m = r.f32("layout bound")?;
        let count = r.u16("node count")? as usize;
        if count == 0 || count > MAX_NODES {
            return Err(CodecError::LimitExceeded {
                what: "node count",
                got: count as u64,
                max: MAX_NODES as u64,
            });
        }
        let raw = profile == Profile::Raw;
        let mut nodes = Vec::with_capacity(count);
        for i in 0..count {
            nodes.push(read_node(r, i, version, raw)?);
        }
        let weights = read_weights(r, raw)?;
        Ok(Layout {
            profile,
            bound_m,
            nodes,
            morph_defaults: weights.morph_defaults,
            morph_step: weights.morph_step,
            physics: weights.physics,
            physics_step: weights.physics_step,
        })
    }
}

/// The character's rest extent: the farthest virtual vertex from the world node, in world
/// metres (`model`: each node's rest transform in model space, the world node's first).
/// The world's scale multiplies every offset below the world node, and neither error
/// compensation (a coded translation re-positions a joint, not the bones below it) nor a
/// refinement (which re-sends rotations) takes its error back, so its step needs the whole
/// extent, not a reach.
fn rest_extent(model: &[rigstream_anim::glam::Affine3A]) -> f32 {
    let origin = Vec3::from(model[0].translation);
    model[1..]
        .iter()
        .map(|m| (Vec3::from(m.translation) - origin).length())
        .fold(0f32, f32::max)
        + VIRTUAL_VERTEX_M
}

/// The relative step of a coded world scale: its rounding (half a step, times the scale)
/// moves a vertex by that fraction of the vertex's distance from the world node, so the
/// step is a sixteenth of the bound over the character's rest `extent` (metres in world
/// space), which leaves room for poses that reach several times farther than the rest pose
/// (root motion). No refinement can repair a scale, so the bound is taken without the
/// profile's margin. The step is at least 2^-20, which keeps scales up to 1024 times the
/// default within the ±2^30 steps of a linear grid. A constant scale costs nothing per
/// delta (its residual is 0) however fine the step.
fn world_scale_step(bound: f32, extent: f32) -> f32 {
    (bound / (16.0 * extent.max(VIRTUAL_VERTEX_M))).max(1.0 / (1u32 << 20) as f32)
}

/// Node `i` of a layout of format `version`: its parent (before it, none for node 0), its
/// channels, its default transform and its precision, checked against the channels and
/// the profile (`raw`).
fn read_node(
    r: &mut ByteReader<'_>,
    i: usize,
    version: u8,
    raw: bool,
) -> Result<NodeLayout, CodecError> {
    let parent = r.u16("node parent")?;
    let ok = if i == 0 {
        parent == NO_PARENT
    } else {
        (parent as usize) < i
    };
    if !ok {
        return Err(CodecError::Malformed(format!(
            "node {i} has parent {parent}: node 0 must be the root and parents must come first"
        )));
    }
    let flags = r.u8("node channels")?;
    if flags > 7 {
        return Err(CodecError::Malformed(format!(
            "node {i}: channel flags {flags}"
        )));
    }
    let channels = Channels::from_bits(flags);
    let default = read_default(r, i)?;
    // Version 1: a power of two as `rot_bits` (4..=24, or 0).
    let rot_unit = if version == 1 {
        match r.u8("rotation bits")? {
            0 => 0,
            b if (ROT_BITS_RANGE.0..=ROT_BITS_RANGE.1).contains(&b) => {
                1u32 << (crate::quant::FINE_BITS - b)
            }
            _ => u32::MAX,
        }
    } else {
        r.u32("rotation unit")?
    };
    let trans_step = r.f32("translation step")?;
    let scale_step = r.f32("scale step")?;
    let bits_ok = if channels.rotation && !raw {
        (1..=MAX_ROT_UNIT).contains(&rot_unit)
    } else {
        rot_unit == 0
    };
    let step_ok = |on: bool, s: f32| {
        if on && !raw {
            s.is_finite() && s > 0.0
        } else {
            s == 0.0
        }
    };
    if !bits_ok
        || !step_ok(channels.translation, trans_step)
        || !step_ok(channels.scale, scale_step)
    {
        return Err(CodecError::Malformed(format!(
            "node {i}: precision fields do not match its channels and profile"
        )));
    }
    Ok(NodeLayout {
        parent,
        channels,
        default,
        rot_unit,
        trans_step,
        scale_step,
    })
}

/// Node `i`'s default transform: translation, rotation (a unit quaternion to within 1e-3)
/// and scale, all finite.
fn read_default(r: &mut ByteReader<'_>, i: usize) -> Result<Transform, CodecError> {
    let mut f = [0f32; 10];
    for v in &mut f {
        *v = r.f32("node default")?;
    }
    if f.iter().any(|v| !v.is_finite()) {
        return Err(CodecError::Malformed(format!(
            "node {i}: non-finite default"
        )));
    }
    let rotation = Quat::from_xyzw(f[3], f[4], f[5], f[6]);
    if (rotation.length() - 1.0).abs() > 1e-3 {
        return Err(CodecError::Malformed(format!(
            "node {i}: default rotation is not a unit quaternion"
        )));
    }
    Ok(Transform {
        translation: Vec3::new(f[0], f[1], f[2]),
        rotation,
        scale: Vec3::new(f[7], f[8], f[9]),
    })
}

/// The weights section of a layout, as [`read_weights`] reads it.
struct Weights {
    morph_defaults: Vec<f32>,
    morph_step: f32,
    physics: bool,
    physics_step: f32,
}

/// The weights section: the morph weights' count, step and defaults, the physics flag and
/// step, the steps checked against the profile (`raw`: zero).
fn read_weights(r: &mut ByteReader<'_>, raw: bool) -> Result<Weights, CodecError> {
    let morph_count = r.u16("morph count")? as usize;
    if morph_count > MAX_MORPH_WEIGHTS {
        return Err(CodecError::LimitExceeded {
            what: "morph weight count",
            got: morph_count as u64,
            max: MAX_MORPH_WEIGHTS as u64,
        });
    }
    let morph_step = r.f32("morph step")?;
    let mut morph_defaults = Vec::with_capacity(morph_count);
    for _ in 0..morph_count {
        let w = r.f32("morph default")?;
        if !w.is_finite() {
            return Err(CodecError::Malformed("non-finite morph default".into()));
        }
        morph_defaults.push(w);
    }
    let physics = match r.u8("physics flag")? {
        0 => false,
        1 => true,
        b => return Err(CodecError::Malformed(format!("physics flag {b}"))),
    };
    let physics_step = r.f32("physics step")?;
    let steps_ok = if raw {
        morph_step == 0.0 && physics_step == 0.0
    } else {
        morph_step.is_finite() && morph_step > 0.0 && physics_step.is_finite() && physics_step > 0.0
    };
    if !steps_ok {
        return Err(CodecError::Malformed(
            "morph or physics step does not fit the profile".into(),
        ));
    }
    Ok(Weights {
        morph_defaults,
        morph_step,
        physics,
        physics_step,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chain(n: usize, bone: f32) -> (Vec<u16>, Vec<Transform>) {
        let parents = (0..n)
            .map(|j| if j == 0 { NO_PARENT } else { j as u16 - 1 })
            .collect();
        let rest = (0..n)
            .map(|j| Transform {
                translation: if j == 0 {
                    Vec3::ZERO
                } else {
                    Vec3::new(0.0, bone, 0.0)
                },
                ..Transform::IDENTITY
            })
            .collect();
        (parents, rest)
    }

    #[test]
    fn joints_near_the_root_get_more_bits_and_tighter_profiles_more_bits() {
        let (parents, rest) = chain(8, 0.2);
        let mut channels = vec![
            Channels {
                rotation: true,
                ..Channels::NONE
            };
            8
        ];
        channels[0].translation = true;
        let spec = LayoutSpec {
            parents: &parents,
            rest: &rest,
            channels: &channels,
            world: Channels::NONE,
            morph_defaults: &[],
            physics: false,
        };
        let exact = Layout::build(&spec, Profile::Exact).unwrap();
        let preview = Layout::build(&spec, Profile::Preview).unwrap();
        // A finer unit is a smaller one.
        let units: Vec<u32> = exact.nodes[1..].iter().map(|n| n.rot_unit).collect();
        assert!(units.windows(2).all(|w| w[0] <= w[1]), "{units:?}");
        assert!(units[0] < units[7]);
        for (e, p) in exact.nodes.iter().zip(&preview.nodes).skip(1) {
            assert!(e.rot_unit < p.rot_unit);
        }
        // Roundtrip.
        let mut buf = Vec::new();
        exact.write(&mut buf);
        let back = Layout::read(&mut ByteReader::new(&buf)).unwrap();
        assert_eq!(back, exact);
    }

    #[test]
    fn malformed_layouts_are_rejected() {
        let (parents, rest) = chain(3, 0.2);
        let channels = vec![Channels::ALL; 3];
        let spec = LayoutSpec {
            parents: &parents,
            rest: &rest,
            channels: &channels,
            world: Channels::NONE,
            morph_defaults: &[0.0],
            physics: true,
        };
        let layout = Layout::build(&spec, Profile::Exact).unwrap();
        let mut buf = Vec::new();
        layout.write(&mut buf);
        for cut in 0..buf.len() {
            assert!(
                Layout::read(&mut ByteReader::new(&buf[..cut])).is_err(),
                "cut {cut}"
            );
        }
        let mut bad = buf.clone();
        bad[0] = 9;
        assert_eq!(
            Layout::read(&mut ByteReader::new(&bad)).unwrap_err().code(),
            "unsupported_version"
        );
    }
}
