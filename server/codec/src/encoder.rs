//! The encoder of one delta chain: quantises each pose against the *decoded* parent
//! (error compensation) and writes a keyframe or a delta.

use std::sync::Arc;

use rigstream_anim::Transform;
use rigstream_anim::glam::{DQuat, DVec3, DVec4, Quat, Vec3, Vec4};

use crate::CodecError;
use crate::bits::BitWriter;
use crate::bytes::put_varint;
use crate::layout::{Layout, NodeLayout, Profile};
use crate::quant::{
    FINE_BITS, dequantise_linear, dequantise_rotation, grid_position, quantise_linear,
    rotation_index,
};
use crate::state::{
    ChannelMap, FRAME_VERSION, FrameKind, Quantised, State, groups, wire, write_delta,
    write_keyframe,
};

/// One character's pose at one tick, as the simulation produces it.
#[derive(Debug, Clone, Copy)]
pub struct PoseRef<'a> {
    /// The character's world transform.
    pub world: Transform,
    /// Local joint transforms, one per joint of the layout.
    pub local: &'a [Transform],
    /// Morph weights, one per weight of the layout.
    pub morph: &'a [f32],
    /// Ragdoll/physics blend weight (ignored unless the layout codes it).
    pub physics: f32,
}

/// Tolerance for a channel the layout does not code to still count as its default (per
/// component; for rotations about that many radians).
pub(crate) const UNCODED_TOLERANCE: f32 = 1e-6;

/// Largest component difference of two quaternions as rotations (sign aligned).
pub(crate) fn quat_distance(a: Quat, b: Quat) -> f32 {
    let (a, b) = (a.normalize(), b.normalize());
    let b = if a.dot(b) < 0.0 { -b } else { b };
    (Vec4::from(a) - Vec4::from(b)).abs().max_element()
}

/// One frame's quantisation: the original and decoded model-space transforms per node and
/// what is sent (the batched encoder fills `x_new`, `rot_res`, `idx_new` and `escape`).
#[derive(Debug, Clone)]
pub(crate) struct Scratch {
    orig_rot: Vec<Quat>,
    orig_pos: Vec<Vec3>,
    orig_scale: Vec<Vec3>,
    dec_rot: Vec<Quat>,
    dec_pos: Vec<Vec3>,
    dec_scale: Vec<Vec3>,
    pub(crate) x_new: Vec<i32>,
    pub(crate) rot_res: Vec<i32>,
    pub(crate) idx_new: Vec<u8>,
    pub(crate) escape: Vec<bool>,
    refine: Vec<bool>,
    raw_new: Vec<f32>,
    /// Each node's decoded local transform, for the bound check composed in f64.
    dec_local: Vec<Transform>,
    /// Each node's reach: the largest coordinate of its original model-space position and
    /// its ancestors', which sizes the f32 composition's rounding ([`F32_ROUNDING_PER_M`]).
    reach: Vec<f32>,
    /// The original and decoded model-space transforms in f64, where the bound check needs
    /// them ([`Encoder::mark_violations`]).
    wide: Vec<[Wide; 2]>,
}

/// A model-space rotation, position and scale in f64, composed from the f32 local
/// transforms as the error metric composes them ([`crate::ErrorStats`]).
#[derive(Debug, Clone, Copy)]
struct Wide {
    rot: DQuat,
    pos: DVec3,
    scale: DVec3,
}

impl Wide {
    const IDENTITY: Self = Self {
        rot: DQuat::IDENTITY,
        pos: DVec3::ZERO,
        scale: DVec3::ONE,
    };

    /// `local` (its rotation normalised in f64) below `self`.
    fn compose(&self, local: &Transform) -> Self {
        let q = local.rotation;
        let rot = DQuat::from_xyzw(q.x.into(), q.y.into(), q.z.into(), q.w.into()).normalize();
        Self {
            rot: self.rot * rot,
            pos: self.pos + self.rot * (self.scale * local.translation.as_dvec3()),
            scale: self.scale * local.scale.as_dvec3(),
        }
    }
}

/// Encodes a sequence of poses of one character into frames. One encoder per chain
/// (character × profile × rate × joint subset); its output bytes are shared by every
/// subscriber on the chain.
#[derive(Debug, Clone)]
pub struct Encoder {
    layout: Arc<Layout>,
    pub(crate) map: ChannelMap,
    groups: Vec<(u32, u8, Option<u16>)>,
    pub(crate) state: State,
    /// Every channel's prediction for the next frame (version 3,
    /// [`crate::state::predict`]), kept by [`write_delta`] and the keyframe path of
    /// [`Encoder::emit`].
    pub(crate) pred: Vec<i32>,
    tick: Option<u64>,
    pub(crate) scratch: Scratch,
    pub(crate) refinements: u64,
    /// Per node, the range of `kid_nodes` holding its children whose position it sets
    /// (those without a coded translation).
    pub(crate) kids: Vec<(u32, u32)>,
    pub(crate) kid_nodes: Vec<u16>,
    pub(crate) diffusion: bool,
}

/// Most quantisation passes per frame before every rotation is sent exactly.
const MAX_PASSES: usize = 3;
/// The encoder's own error check runs against this fraction of the bound, leaving room for
/// f32 rounding between its estimate and an f64 measurement; where the rounding can be
/// larger than that room ([`F32_ROUNDING_PER_M`]), the check settles the joint in f64.
pub(crate) const CHECK_FRACTION: f32 = 0.95;
/// The f32 composition's rounding of a node's original and decoded model-space positions
/// together, per metre of the node's reach: at most 1.15e-6 over the test assets (the 15
/// BVHs, CesiumMan, the Fox at its file's 78 m), with room above that. Where the reach
/// times this passes the check's slack (`1 − CHECK_FRACTION` of the bound: 3.3 m at
/// `exact`, 33 m at 1 mm), the f32 estimate can be off by more than the slack, and a joint
/// it puts near the bound is checked again in f64 ([`Encoder::mark_violations`]).
pub(crate) const F32_ROUNDING_PER_M: f32 = 1.5e-6;

impl Encoder {
    /// A fresh chain on `layout`; its first frame will be a keyframe.
    pub fn new(layout: Arc<Layout>) -> Self {
        let map = ChannelMap::new(&layout);
        let n = layout.nodes.len();
        let scratch = Scratch {
            orig_rot: vec![Quat::IDENTITY; n],
            orig_pos: vec![Vec3::ZERO; n],
            orig_scale: vec![Vec3::ONE; n],
            dec_rot: vec![Quat::IDENTITY; n],
            dec_pos: vec![Vec3::ZERO; n],
            dec_scale: vec![Vec3::ONE; n],
            x_new: vec![0; map.scalars],
            rot_res: vec![0; map.scalars],
            idx_new: vec![0; n],
            escape: vec![false; n],
            refine: vec![false; n],
            raw_new: vec![0.0; map.raw_len],
            dec_local: vec![Transform::IDENTITY; n],
            reach: vec![0.0; n],
            wide: vec![[Wide::IDENTITY; 2]; n],
        };
        let mut kid_nodes = Vec::new();
        let kids = (0..n)
            .map(|k| {
                let from = kid_nodes.len() as u32;
                kid_nodes.extend(
                    (k + 1..n)
                        .filter(|&c| {
                            let node = &layout.nodes[c];
                            node.parent as usize == k && !node.channels.translation
                        })
                        .map(|c| c as u16),
                );
                (from, kid_nodes.len() as u32)
            })
            .collect();
        Self {
            refinements: 0,
            kids,
            kid_nodes,
            diffusion: layout.profile != Profile::Crowd,
            groups: groups(&layout, &map),
            state: State::new(&layout, &map),
            pred: vec![0; map.scalars],
            tick: None,
            layout,
            map,
            scratch,
        }
    }

    /// Turns error diffusion (on by default, off for the crowd profile) on or off: off, every residual is rounded to
    /// the nearest unit, which skips the rounding search but leaves larger errors, so the
    /// encoder refines more often at the profile's precision: the stream grows and less
    /// time is saved than the search costs (`docs/wire-format.md` §3, `docs/benchmarks.md`).
    /// Decoders are not affected either way.
    pub fn set_error_diffusion(&mut self, on: bool) {
        self.diffusion = on;
    }

    /// The chain's layout.
    pub fn layout(&self) -> &Arc<Layout> {
        &self.layout
    }

    /// The tick of the last encoded frame.
    pub fn tick(&self) -> Option<u64> {
        self.tick
    }

    /// How many joint-frames were refined (sent exactly) to keep the error bound.
    pub fn refinements(&self) -> u64 {
        self.refinements
    }

    /// Forgets the chain: the next frame is a keyframe.
    pub fn reset(&mut self) {
        self.tick = None;
    }

    /// Encodes `pose` at `tick`, appending the frame to `out`: a keyframe when the chain is
    /// fresh, else a delta against the last encoded tick (raw frames for the raw profile).
    ///
    /// # Errors
    /// [`CodecError::PoseMismatch`] when the pose does not fit the layout (lengths, an
    /// uncoded channel away from its default, a tick not after the last);
    /// [`CodecError::Unrepresentable`] for non-finite or out-of-range values. On error the
    /// chain is unchanged and nothing is appended.
    pub fn encode(
        &mut self,
        tick: u64,
        pose: &PoseRef<'_>,
        out: &mut Vec<u8>,
    ) -> Result<FrameKind, CodecError> {
        if let Some(last) = self.tick
            && tick <= last
        {
            return Err(CodecError::PoseMismatch(format!(
                "tick {tick} is not after the last encoded tick {last}"
            )));
        }
        self.check_pose(pose)?;
        self.scratch.refine.fill(false);
        // Each pass re-quantises from the first node whose refinement changed: the nodes
        // before it (and so everything they depend on) come out as in the last pass.
        let mut from = 0;
        for pass in 0..=MAX_PASSES {
            if pass == MAX_PASSES {
                self.scratch.refine.fill(true);
                from = 0;
            }
            self.quantise(pose, from)?;
            if self.layout.profile == Profile::Raw {
                break;
            }
            match self.mark_violations(pass, pose) {
                Some(first) => from = first,
                None => break,
            }
        }
        Ok(self.emit(tick, out))
    }

    /// Writes the frame the scratch holds (a keyframe when the chain is fresh, else a
    /// delta; raw frames for the raw profile) and makes it the chain's state at `tick`.
    pub(crate) fn emit(&mut self, tick: u64, out: &mut Vec<u8>) -> FrameKind {
        let layout = &*self.layout;
        if layout.profile == Profile::Raw {
            out.push(FRAME_VERSION << 4 | wire::RAW);
            for v in &self.scratch.raw_new {
                out.extend_from_slice(&v.to_le_bytes());
            }
            self.state.raw.copy_from_slice(&self.scratch.raw_new);
            self.tick = Some(tick);
            return FrameKind::Raw;
        }
        let kind = match self.tick {
            None => {
                let s = &mut self.state;
                s.x.copy_from_slice(&self.scratch.x_new);
                s.v.fill(0);
                s.rice.fill(crate::bits::RiceState::INITIAL);
                s.active.fill(false);
                s.idx.copy_from_slice(&self.scratch.idx_new);
                // v = 0: every prediction is the index itself.
                self.pred.copy_from_slice(&s.x);
                out.push(FRAME_VERSION << 4 | wire::FRESH_KEYFRAME);
                let mut w = BitWriter::new(out);
                write_keyframe(layout, &self.map, &self.state, true, &mut w);
                w.finish();
                FrameKind::Keyframe
            }
            Some(last) => {
                // The crowd profile writes Rice-coded deltas, the others range-coded ones.
                let crowd = layout.profile == Profile::Crowd;
                let (next, gapped) = if crowd {
                    (wire::RICE_DELTA_NEXT, wire::RICE_DELTA)
                } else {
                    (wire::DELTA_NEXT, wire::DELTA)
                };
                if tick - last == 1 {
                    out.push(FRAME_VERSION << 4 | next);
                } else {
                    out.push(FRAME_VERSION << 4 | gapped);
                    put_varint(out, tick - last);
                }
                let q = Quantised {
                    x_new: &self.scratch.x_new,
                    rot_res: &self.scratch.rot_res,
                    idx_new: &self.scratch.idx_new,
                    escape: &self.scratch.escape,
                };
                let write = if crowd {
                    crate::crowd::write_rice_delta
                } else {
                    write_delta
                };
                write(&self.groups, &mut self.state, &q, &mut self.pred, out);
                FrameKind::Delta
            }
        };
        self.tick = Some(tick);
        kind
    }

    /// Appends a keyframe of the chain's state at its last tick: a decoder that starts from
    /// it can apply the chain's following deltas (for subscribers that join or resync).
    ///
    /// # Errors
    /// [`CodecError::PoseMismatch`] before the first frame.
    pub fn keyframe(&self, out: &mut Vec<u8>) -> Result<FrameKind, CodecError> {
        if self.tick.is_none() {
            return Err(CodecError::PoseMismatch("no frame encoded yet".into()));
        }
        if self.layout.profile == Profile::Raw {
            out.push(FRAME_VERSION << 4 | wire::RAW);
            for v in &self.state.raw {
                out.extend_from_slice(&v.to_le_bytes());
            }
            return Ok(FrameKind::Raw);
        }
        out.push(FRAME_VERSION << 4 | wire::KEYFRAME);
        let mut w = BitWriter::new(out);
        write_keyframe(&self.layout, &self.map, &self.state, false, &mut w);
        w.finish();
        Ok(FrameKind::Keyframe)
    }

    /// Marks for refinement (sending exactly) the joints behind a node whose virtual
    /// vertices (estimated as `|Δp| + 2·3 cm·|Δq|`, which bounds them) exceed the bound:
    /// after the first pass only the node's own rotation (which removes its orientation
    /// error, usually enough), after later passes every rotation on the chain above it.
    /// Returns `None` when no node exceeded the bound, else the first node newly marked
    /// (the node count when none was: only the last pass changes anything then).
    ///
    /// The estimate is composed in f32 and checked against [`CHECK_FRACTION`] of the bound.
    /// Where the f32 rounding of the node's positions ([`F32_ROUNDING_PER_M`] times its
    /// reach) could carry an estimate under that limit past the bound (a large character, or
    /// one far from the origin), the frame is composed again in f64 from the same local
    /// transforms, as the error metric composes it, and the node exceeds the bound when its
    /// f64 estimate does.
    fn mark_violations(&mut self, pass: usize, pose: &PoseRef<'_>) -> Option<usize> {
        let depth = if pass == 0 { 1 } else { usize::MAX };
        let layout = &*self.layout;
        let limit = layout.bound_m * CHECK_FRACTION;
        let sc = &mut self.scratch;
        let mut any = false;
        let mut first = layout.nodes.len();
        let mut wide = false;
        for (k, node) in layout.nodes.iter().enumerate() {
            let own = sc.orig_pos[k].abs().max_element();
            sc.reach[k] = match node.parent {
                rigstream_anim::NO_PARENT => own,
                p => sc.reach[p as usize].max(own),
            };
            let dp = (sc.dec_pos[k] - sc.orig_pos[k]).length();
            let (a, b) = (sc.dec_rot[k], sc.orig_rot[k]);
            let b = if a.dot(b) < 0.0 { -b } else { b };
            let dq = (Vec4::from(a) - Vec4::from(b)).length();
            let e = dp + 2.0 * crate::layout::VIRTUAL_VERTEX_M * dq;
            let over = e > limit
                || (e + sc.reach[k] * F32_ROUNDING_PER_M > layout.bound_m && {
                    if !wide {
                        compose_wide(layout, pose, sc);
                        wide = true;
                    }
                    wide_estimate(&sc.wide[k]) > f64::from(layout.bound_m)
                });
            if over {
                any = true;
                let mut j = k;
                let mut marked = 0;
                loop {
                    let node = &layout.nodes[j];
                    if node.channels.rotation && !sc.refine[j] {
                        sc.refine[j] = true;
                        self.refinements += 1;
                        first = first.min(j);
                    }
                    marked += usize::from(node.channels.rotation);
                    if marked >= depth
                        || node.parent == rigstream_anim::NO_PARENT
                        || (node.channels.rotation && node.channels.translation)
                    {
                        break;
                    }
                    j = node.parent as usize;
                }
            }
        }
        any.then_some(first)
    }

    pub(crate) fn check_pose(&self, pose: &PoseRef<'_>) -> Result<(), CodecError> {
        let layout = &*self.layout;
        let joints = layout.joint_count();
        if pose.local.len() != joints || pose.morph.len() != layout.morph_defaults.len() {
            return Err(CodecError::PoseMismatch(format!(
                "pose has {} joints and {} morph weights; the layout has {} and {}",
                pose.local.len(),
                pose.morph.len(),
                joints,
                layout.morph_defaults.len()
            )));
        }
        Ok(())
    }

    /// Quantises `pose` into the scratch buffers from node `from` on (the nodes before it,
    /// and the morph and physics weights unless `from` is 0, keep the last pass's values),
    /// compensating each joint for the decoded error of its parent; rotations marked in
    /// `refine` are sent exactly. The stages per node, in the order
    /// [`crate::encoder_batch`] runs them on its lanes: load, translation and scale,
    /// rotation (with its error diffusion); the bound check and refinement follow over the
    /// whole frame ([`Encoder::encode`]); then the weights.
    fn quantise(&mut self, pose: &PoseRef<'_>, from: usize) -> Result<(), CodecError> {
        let mut q = Quantiser {
            layout: &self.layout,
            map: &self.map,
            pose,
            fresh: self.tick.is_none(),
            last_idx: &self.state.idx,
            pred: &self.pred,
            kids: &self.kids,
            kid_nodes: &self.kid_nodes,
            diffusion: self.diffusion,
            sc: &mut self.scratch,
        };
        let layout = q.layout;
        for (k, node) in layout.nodes.iter().enumerate().skip(from) {
            if layout.profile == Profile::Raw {
                q.raw_node(k, node)?;
                continue;
            }
            // Load: the parent's transforms and this node's original model-space transform.
            let parent = q.load(k, node)?;
            // Translation and scale first: they do not depend on this node's rotation, and
            // the rotation's rounding is chosen knowing where the node ended up.
            q.translation_and_scale(k, node, &parent)?;
            // Rotation: smallest-three on the fine grid, DPCM against the prediction, its
            // rounding chosen by error diffusion down to the children.
            q.rotation(k, node, &parent)?;
        }
        if from > 0 {
            return Ok(());
        }
        // Weights: morph and physics weights on their linear grids.
        q.weights()
    }
}

/// What the stages of [`Encoder::quantise`] share: the chain's layout, its last frame and
/// predictions, the pose, and the scratch the frame is quantised into.
struct Quantiser<'a, 'p> {
    layout: &'a Layout,
    map: &'a ChannelMap,
    pose: &'a PoseRef<'p>,
    /// The chain is fresh (the frame is a keyframe): every rotation is sent exactly.
    fresh: bool,
    /// Each node's dropped rotation component in the last frame.
    last_idx: &'a [u8],
    pred: &'a [i32],
    kids: &'a [(u32, u32)],
    kid_nodes: &'a [u16],
    diffusion: bool,
    sc: &'a mut Scratch,
}

/// A model-space rotation, position and scale, composed apart as the format codes them.
#[derive(Debug, Clone, Copy)]
struct Model {
    rot: Quat,
    pos: Vec3,
    scale: Vec3,
}

impl Model {
    const IDENTITY: Self = Self {
        rot: Quat::IDENTITY,
        pos: Vec3::ZERO,
        scale: Vec3::ONE,
    };
}

/// A node's parent as [`Quantiser::load`] found it: its original and decoded model-space
/// transforms (the identity for node 0).
#[derive(Debug, Clone, Copy)]
struct Parent {
    orig: Model,
    dec: Model,
}

/// A coded translation or scale of one node, or the default an uncoded one must keep, for
/// [`quantise_vec3`].
struct LinearChannel {
    what: &'static str,
    coded: bool,
    local: Vec3,
    default: Vec3,
    step: f32,
}

impl<'a> Quantiser<'a, '_> {
    /// Node `k`'s local transform in the pose (node 0 is the world transform).
    #[inline(always)]
    fn local(&self, k: usize) -> &'a Transform {
        if k == 0 {
            &self.pose.world
        } else {
            &self.pose.local[k - 1]
        }
    }

    /// The raw profile: node `k`'s coded channels as f32.
    #[inline(always)]
    fn raw_node(&mut self, k: usize, node: &NodeLayout) -> Result<(), CodecError> {
        let local = self.local(k);
        raw_node(
            k,
            node,
            local,
            &mut self.sc.raw_new[self.map.raw_first[k] as usize..],
        )
    }

    /// Load: node `k`'s parent transforms, and its own original model-space transform (the
    /// local rotation normalised) into the scratch.
    #[inline(always)]
    fn load(&mut self, k: usize, node: &NodeLayout) -> Result<Parent, CodecError> {
        let local = self.local(k);
        let parent = self.parent(node);
        let sc = &mut *self.sc;
        let Model {
            rot: pr_o,
            pos: pp_o,
            scale: ps_o,
        } = parent.orig;
        if !local.is_finite() {
            return Err(unrepresentable(k, "transform", "not finite"));
        }
        let rotation = if (local.rotation.length_squared() - 1.0).abs() > 1e-5 {
            local.rotation.normalize()
        } else {
            local.rotation
        };
        sc.orig_rot[k] = pr_o * rotation;
        sc.orig_pos[k] = pp_o + pr_o * (ps_o * local.translation);
        sc.orig_scale[k] = ps_o * local.scale;
        Ok(parent)
    }

    /// The parent's original and decoded transforms (the identity for node 0).
    #[inline(always)]
    fn parent(&self, node: &NodeLayout) -> Parent {
        let sc = &*self.sc;
        if node.parent == rigstream_anim::NO_PARENT {
            Parent {
                orig: Model::IDENTITY,
                dec: Model::IDENTITY,
            }
        } else {
            let p = node.parent as usize;
            Parent {
                orig: Model {
                    rot: sc.orig_rot[p],
                    pos: sc.orig_pos[p],
                    scale: sc.orig_scale[p],
                },
                dec: Model {
                    rot: sc.dec_rot[p],
                    pos: sc.dec_pos[p],
                    scale: sc.dec_scale[p],
                },
            }
        }
    }

    /// Translation and scale: each coded one quantised against the decoded parent (error
    /// compensation), each uncoded one checked to be at its default; the node's decoded
    /// position and scale into the scratch.
    #[inline(always)]
    fn translation_and_scale(
        &mut self,
        k: usize,
        node: &NodeLayout,
        parent: &Parent,
    ) -> Result<(), CodecError> {
        let local = self.local(k);
        let sc = &mut *self.sc;
        let Model {
            rot: pr_d,
            pos: pp_d,
            scale: ps_d,
        } = parent.dec;
        let first = self.map.node_first[k] as usize;
        let mut c = first + if node.channels.rotation { 3 } else { 0 };
        let translation = LinearChannel {
            what: "translation",
            coded: node.channels.translation,
            local: local.translation,
            default: node.default.translation,
            step: node.trans_step,
        };
        let orig_pos = sc.orig_pos[k];
        let dec_t = quantise_vec3(
            k,
            &translation,
            || (pr_d.conjugate() * (orig_pos - pp_d)) / ps_d,
            &mut sc.x_new,
            &mut c,
        )?;
        sc.dec_pos[k] = pp_d + pr_d * (ps_d * dec_t);
        let scale = LinearChannel {
            what: "scale",
            coded: node.channels.scale,
            local: local.scale,
            default: node.default.scale,
            step: node.scale_step,
        };
        let orig_scale = sc.orig_scale[k];
        let dec_s = quantise_vec3(k, &scale, || orig_scale / ps_d, &mut sc.x_new, &mut c)?;
        sc.dec_scale[k] = ps_d * dec_s;
        (sc.dec_local[k].translation, sc.dec_local[k].scale) = (dec_t, dec_s);
        Ok(())
    }

    /// Rotation: a coded one quantised ([`Quantiser::coded_rotation`]), an uncoded one
    /// checked to be at its default; the node's decoded rotation into the scratch.
    #[inline(always)]
    fn rotation(&mut self, k: usize, node: &NodeLayout, parent: &Parent) -> Result<(), CodecError> {
        let pr_d = parent.dec.rot;
        let dec_local_rot = if node.channels.rotation {
            self.coded_rotation(k, node, pr_d)
        } else {
            let local = self.local(k);
            self.sc.escape[k] = false;
            if local.rotation != node.default.rotation
                && !near_rotation(local.rotation, node.default.rotation)
            {
                check_default_rotation(k, local.rotation, node.default.rotation)?;
            }
            node.default.rotation
        };
        self.sc.dec_rot[k] = pr_d * dec_local_rot;
        self.sc.dec_local[k].rotation = dec_local_rot;
        Ok(())
    }

    /// A coded rotation against the decoded parent `pr_d`: the smallest-three index (kept
    /// from the last frame where it can be), then either DPCM on the fine grid (the residual
    /// against the prediction in the joint's units, its rounding chosen by
    /// [`choose_rounding`]) or an escape (the grid position itself: a fresh chain, a
    /// refined joint, a new index or a residual off the grid). Returns the decoded local
    /// rotation.
    #[allow(clippy::needless_range_loop)] // parallel per-channel arrays
    #[inline(always)]
    fn coded_rotation(&mut self, k: usize, node: &NodeLayout, pr_d: Quat) -> Quat {
        let sc = &mut *self.sc;
        let c = self.map.node_first[k] as usize;
        let target = pr_d.conjugate() * sc.orig_rot[k];
        let fresh = self.fresh;
        let prev_idx = (!fresh).then(|| self.last_idx[k]);
        let (idx, sign) = rotation_index(target, prev_idx);
        let g = grid_position(target, idx, sign, FINE_BITS);
        let max = (1i32 << FINE_BITS) - 1;
        let mut escape = fresh || sc.refine[k] || prev_idx != Some(idx);
        let unit = node.rot_unit as i32;
        let mut pred = [0i32; 3];
        let mut frac = [0f32; 3];
        if !escape {
            // DPCM on the fine grid: the residual against the prediction, rounded to the
            // joint's unit.
            let inv_m = 1.0 / unit as f32;
            for a in 0..3 {
                pred[a] = self.pred[c + a];
                let d = (g[a] - pred[a] as f32) * inv_m;
                let r = (d + 0.5f32.copysign(d)) as i32;
                let x = pred[a].wrapping_add(r.wrapping_mul(unit));
                if !(0..=max).contains(&x) || d.abs() > (1 << 24) as f32 {
                    escape = true;
                    break;
                }
                frac[a] = d;
                sc.rot_res[c + a] = r;
                sc.x_new[c + a] = x;
            }
        }
        if escape {
            for a in 0..3 {
                sc.x_new[c + a] = ((g[a] + 0.5) as i32).clamp(0, max);
            }
        } else {
            let (from, to) = self.kids[k];
            if to > from && self.diffusion {
                let kids = &self.kid_nodes[from as usize..to as usize];
                let rounding = Rounding {
                    k,
                    c,
                    parent: pr_d,
                    pred,
                    frac,
                    idx,
                    unit,
                };
                choose_rounding(sc, self.pose, kids, &rounding);
            }
        }
        sc.escape[k] = escape;
        sc.idx_new[k] = idx;
        let ints = [sc.x_new[c], sc.x_new[c + 1], sc.x_new[c + 2]];
        dequantise_rotation(idx, ints, FINE_BITS)
    }

    /// Weights: the morph weights and the physics weight (where coded), each on its linear
    /// grid (f32 for the raw profile).
    #[inline(always)]
    fn weights(&mut self) -> Result<(), CodecError> {
        let layout = self.layout;
        let pose = self.pose;
        let raw = layout.profile == Profile::Raw;
        let sc = &mut *self.sc;
        let weights = pose
            .morph
            .iter()
            .zip(&layout.morph_defaults)
            .map(|(w, d)| (*w, *d, layout.morph_step, "morph weight"))
            .chain(layout.physics.then_some((
                pose.physics,
                0.0,
                layout.physics_step,
                "physics weight",
            )));
        let first = if raw {
            self.map.raw_morph_first
        } else {
            self.map.morph_first
        } as usize;
        for (i, (w, d, step, what)) in weights.enumerate() {
            if !w.is_finite() {
                return Err(CodecError::Unrepresentable {
                    what: format!("{what} {i}"),
                    why: "not finite".into(),
                });
            }
            if raw {
                sc.raw_new[first + i] = w;
            } else {
                sc.x_new[first + i] =
                    quantise_linear(w, d, step).ok_or_else(|| CodecError::Unrepresentable {
                        what: format!("{what} {i}"),
                        why: "beyond ±2^30 grid steps".into(),
                    })?;
            }
        }
        Ok(())
    }
}

/// The translation or scale `ch` of node `k`: coded, `target()` (the value against the
/// decoded parent) on the grid of `ch.step` from the default, its three indices written to
/// `x` from `*c` on (which moves past them); uncoded, checked to be at the default. Returns
/// the decoded value.
#[inline(always)]
fn quantise_vec3(
    k: usize,
    ch: &LinearChannel,
    target: impl FnOnce() -> Vec3,
    x: &mut [i32],
    c: &mut usize,
) -> Result<Vec3, CodecError> {
    if ch.coded {
        let target = target();
        let mut d = [0f32; 3];
        for a in 0..3 {
            let (o, s) = (ch.default[a], ch.step);
            let i = quantise_linear(target[a], o, s)
                .ok_or_else(|| unrepresentable(k, ch.what, "beyond ±2^30 grid steps"))?;
            x[*c] = i;
            d[a] = dequantise_linear(i, o, s);
            *c += 1;
        }
        Ok(Vec3::from_array(d))
    } else {
        if ch.local != ch.default {
            check_default_vec(k, ch.what, ch.local, ch.default)?;
        }
        Ok(ch.default)
    }
}

/// Where a rotation's residual was rounded, for [`choose_rounding`].
struct Rounding {
    k: usize,
    c: usize,
    parent: Quat,
    pred: [i32; 3],
    frac: [f32; 3],
    idx: u8,
    unit: i32,
}

/// Most children of one node whose positions [`choose_rounding`] weighs.
pub(crate) const MAX_WEIGHED_KIDS: usize = 8;

/// Error diffusion down the chain: of the eight ways to round the three residuals of node
/// `k`'s rotation (each down or up), keeps the one whose decoded pose leaves the smallest
/// worst error at its own virtual vertices and at its children's positions. The children's
/// positions carry the error of every rotation above them (the format has no translation to
/// re-anchor them), so turning this joint a fraction of a step the right way cancels part
/// of what its ancestors left, instead of adding to it. The nearest rounding wins ties.
///
/// The stages, as the batched encoder's copy runs them on its lanes: the floor point, the
/// turns (orientation errors) of the eight roundings, their costs, the best.
#[inline(always)]
fn choose_rounding(sc: &mut Scratch, pose: &PoseRef<'_>, kids: &[u16], r: &Rounding) {
    let k = r.k;
    let (orig_r, orig_p, orig_s) = (sc.orig_rot[k], sc.orig_pos[k], sc.orig_scale[k]);
    let dp = sc.dec_pos[k] - orig_p;
    let own_p = dp.dot(dp).sqrt();
    let (bones, count) = child_bones(orig_r, orig_s, pose, kids);
    let bones = &bones[..count];
    let c = r.c;
    let Some((floor, q0)) = floor_point(r) else {
        return; // at the edge of the grid: keep the nearest rounding
    };
    let turns = rounding_turns(r, orig_r, q0);
    let cost = rounding_costs(own_p, dp, &turns, bones);
    // The four corner points are on the grid, so every combination is.
    let nearest: usize = (0..3)
        .map(|a| usize::from(sc.rot_res[c + a] != floor[a]) << a)
        .sum();
    let best = best_rounding(&cost, nearest);
    for (a, f) in floor.iter().enumerate() {
        let res = f + ((best as i32 >> a) & 1);
        sc.rot_res[c + a] = res;
        sc.x_new[c + a] = r.pred[a].wrapping_add(res.wrapping_mul(r.unit));
    }
}

/// The children's bones in model space (the first [`MAX_WEIGHED_KIDS`] children, their
/// count second): a small turn ε of this node's orientation moves child i by ε × bone_i on
/// top of the displacement this node already has.
#[inline]
fn child_bones(
    orig_r: Quat,
    orig_s: Vec3,
    pose: &PoseRef<'_>,
    kids: &[u16],
) -> ([Vec3; MAX_WEIGHED_KIDS], usize) {
    let kids = &kids[..kids.len().min(MAX_WEIGHED_KIDS)];
    let mut bones = [Vec3::ZERO; MAX_WEIGHED_KIDS];
    for (b, &ch) in bones.iter_mut().zip(kids) {
        *b = orig_r * (orig_s * pose.local[ch as usize - 1].translation);
    }
    (bones, kids.len())
}

/// The floor point: every residual rounded down, as residuals and as the decoded rotation
/// there. `None` (keep the nearest rounding) when that point or one a unit up from it on any
/// component is off the grid, or when its dropped component is too small to divide by.
#[inline]
fn floor_point(r: &Rounding) -> Option<([i32; 3], [f32; 4])> {
    // `floor` without a library call: truncate, then step down for negative fractions.
    // (`from_fn` rather than `map`: the array `map` was left out of line here.)
    let floor: [i32; 3] = std::array::from_fn(|a| {
        let (d, t) = (r.frac[a], r.frac[a] as i32);
        t - i32::from((t as f32) > d)
    });
    let max = (1i32 << FINE_BITS) - 1;
    let grid = |res: [i32; 3]| -> Option<[i32; 3]> {
        let x: [i32; 3] =
            std::array::from_fn(|a| r.pred[a].wrapping_add(res[a].wrapping_mul(r.unit)));
        ((0..=max).contains(&x[0]) && (0..=max).contains(&x[1]) && (0..=max).contains(&x[2]))
            .then_some(x)
    };
    let points: [i32; 3] = grid(floor)?;
    if (0..3).any(|a| grid(std::array::from_fn(|b| floor[b] + i32::from(a == b))).is_none()) {
        return None;
    }
    let q0 = dequantise_rotation(r.idx, points, FINE_BITS).to_array();
    let idx = r.idx as usize;
    if q0[idx] < 1e-3 {
        return None;
    }
    Some((floor, q0))
}

/// The turns: the orientation error of each rounding as a rotation vector (model space),
/// bit a of the index meaning residual a rounded up.
///
/// The error is 2·vec(parent ⊗ q ⊗ orig⁻¹), linear in q. At the floor point `q0` it is
/// exact; rounding residual a up adds one unit of component a (and the matching change of
/// the reconstructed one, ∂w/∂c = −c/w): one unit is a tiny turn, so the other combinations
/// follow by superposition to within f32 rounding.
#[inline]
fn rounding_turns(r: &Rounding, orig_r: Quat, q0: [f32; 4]) -> [Vec3; 8] {
    let idx = r.idx as usize;
    let oc = orig_r.conjugate();
    // parent ⊗ (unit basis quaternion i) is parent's components permuted with signs.
    let [px, py, pz, pw] = r.parent.to_array();
    let basis = [
        Quat::from_xyzw(pw, pz, -py, -px),
        Quat::from_xyzw(-pz, pw, px, -py),
        Quat::from_xyzw(py, -px, pw, -pz),
        r.parent,
    ];
    let cols: [Vec4; 4] = std::array::from_fn(|i| Vec4::from(basis[i] * oc));
    let full = cols
        .iter()
        .zip(q0)
        .fold(Vec4::ZERO, |acc, (c, v)| acc + *c * v);
    let sign = if full.w < 0.0 { -2.0 } else { 2.0 };
    let e0 = full.truncate() * sign;
    let kept: [usize; 3] = {
        let mut k = [0usize; 3];
        for (o, i) in (0..4).filter(|&i| i != idx).enumerate() {
            k[o] = i;
        }
        k
    };
    let dc = r.unit as f32 * Layout::rot_step(FINE_BITS);
    let steps: [Vec3; 3] = std::array::from_fn(|a| {
        let i = kept[a];
        (cols[i] - cols[idx] * (q0[i] / q0[idx])).truncate() * (sign * dc)
    });
    // Every combination built by doubling, with no branches.
    let mut turns = [e0; 8];
    for (a, step) in steps.iter().enumerate() {
        let b = 1 << a;
        for m in 0..b {
            turns[m + b] = turns[m] + *step;
        }
    }
    turns
}

/// The costs: each rounding's squared worst error, at the node's own virtual vertices
/// (`own_p` away already, plus the turn) and at each child (`dp` plus the turn of its
/// bone). The square is monotone, so the order is that of the errors.
#[inline]
fn rounding_costs(own_p: f32, dp: Vec3, turns: &[Vec3; 8], bones: &[Vec3]) -> [f32; 8] {
    let mut cost: [f32; 8] = std::array::from_fn(|m| {
        let own = own_p + crate::layout::VIRTUAL_VERTEX_M * turns[m].dot(turns[m]).sqrt();
        own * own
    });
    for b in bones {
        for (w, e) in cost.iter_mut().zip(turns) {
            let d = dp + e.cross(*b);
            *w = w.max(d.dot(d));
        }
    }
    cost
}

/// The best: the rounding of the smallest cost, `nearest` on ties.
#[inline]
fn best_rounding(cost: &[f32; 8], nearest: usize) -> usize {
    let mut best = nearest;
    for (m, &e) in cost.iter().enumerate() {
        if e < cost[best] {
            best = m;
        }
    }
    best
}

/// Every node's original (from `pose`) and decoded (from the scratch's decoded local
/// transforms) model-space transform in f64, into `sc.wide`.
fn compose_wide(layout: &Layout, pose: &PoseRef<'_>, sc: &mut Scratch) {
    for (k, node) in layout.nodes.iter().enumerate() {
        let parent = match node.parent {
            rigstream_anim::NO_PARENT => [Wide::IDENTITY; 2],
            p => sc.wide[p as usize],
        };
        let orig = if k == 0 {
            &pose.world
        } else {
            &pose.local[k - 1]
        };
        sc.wide[k] = [parent[0].compose(orig), parent[1].compose(&sc.dec_local[k])];
    }
}

/// The bound check's estimate `|Δp| + 2·3 cm·|Δq|` of one node in f64, from its original
/// and decoded model-space transforms.
fn wide_estimate([orig, dec]: &[Wide; 2]) -> f64 {
    let dp = (dec.pos - orig.pos).length();
    let b = if dec.rot.dot(orig.rot) < 0.0 {
        -orig.rot
    } else {
        orig.rot
    };
    let dq = (DVec4::from(dec.rot) - DVec4::from(b)).length();
    dp + 2.0 * f64::from(crate::layout::VIRTUAL_VERTEX_M) * dq
}

fn raw_node(k: usize, node: &NodeLayout, t: &Transform, out: &mut [f32]) -> Result<(), CodecError> {
    if !t.is_finite() {
        return Err(unrepresentable(k, "transform", "not finite"));
    }
    let mut o = 0;
    if node.channels.rotation {
        out[..4].copy_from_slice(&t.rotation.to_array());
        o = 4;
    } else {
        check_default_rotation(k, t.rotation, node.default.rotation)?;
    }
    if node.channels.translation {
        out[o..o + 3].copy_from_slice(&t.translation.to_array());
        o += 3;
    } else {
        check_default_vec(k, "translation", t.translation, node.default.translation)?;
    }
    if node.channels.scale {
        out[o..o + 3].copy_from_slice(&t.scale.to_array());
    } else {
        check_default_vec(k, "scale", t.scale, node.default.scale)?;
    }
    Ok(())
}

fn node_name(k: usize) -> String {
    if k == 0 {
        "world transform".into()
    } else {
        format!("joint {}", k - 1)
    }
}

fn unrepresentable(k: usize, what: &str, why: &str) -> CodecError {
    CodecError::Unrepresentable {
        what: format!("{what} of {}", node_name(k)),
        why: why.into(),
    }
}

/// The common case of [`check_default_rotation`] without its normalisations: both unit
/// quaternions to within f32 rounding and every component (sign aligned) within half the
/// tolerance.
#[inline]
fn near_rotation(q: Quat, d: Quat) -> bool {
    let unit = |q: Quat| (q.length_squared() - 1.0).abs() <= 1e-6;
    let d = if q.dot(d) < 0.0 { -d } else { d };
    unit(q)
        && unit(d)
        && (Vec4::from(q) - Vec4::from(d)).abs().max_element() <= UNCODED_TOLERANCE * 0.5
}

/// Whether an uncoded rotation `q` counts as its default `d`: equal, or within
/// [`UNCODED_TOLERANCE`] of it as rotations ([`near_rotation`] first, the normalised
/// [`quat_distance`] where that fails). The crowd lanes take a pose by the same test.
#[inline]
pub(crate) fn near_default_rotation(q: Quat, d: Quat) -> bool {
    q == d || near_rotation(q, d) || quat_distance(q, d) <= UNCODED_TOLERANCE
}

#[cold]
fn check_default_rotation(k: usize, q: Quat, d: Quat) -> Result<(), CodecError> {
    if near_default_rotation(q, d) {
        Ok(())
    } else {
        Err(CodecError::PoseMismatch(format!(
            "rotation of {} moved but the layout does not code it; build the layout with that channel",
            node_name(k)
        )))
    }
}

/// Whether an uncoded translation or scale `v` counts as its default `d`: equal, or finite
/// with every component within [`UNCODED_TOLERANCE`] of it (relative where `d` is over 1).
/// The crowd lanes take a pose by the same test; finiteness matters only to them (the
/// one-chain encoder refuses a value that is not finite before it asks), since
/// `max_element` passes over a NaN component.
#[inline]
pub(crate) fn near_default_vec(v: Vec3, d: Vec3) -> bool {
    v == d
        || (v.is_finite()
            && (v - d).abs().max_element() <= UNCODED_TOLERANCE * d.abs().max_element().max(1.0))
}

#[cold]
fn check_default_vec(k: usize, what: &str, v: Vec3, d: Vec3) -> Result<(), CodecError> {
    if near_default_vec(v, d) {
        Ok(())
    } else {
        Err(CodecError::PoseMismatch(format!(
            "{what} of {} moved but the layout does not code it; build the layout with that channel",
            node_name(k)
        )))
    }
}
