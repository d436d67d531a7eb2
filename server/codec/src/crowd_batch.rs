//! The crowd profile's quantisation of up to sixteen chains on one layout at once, in
//! passes of eight, one character per lane of plain `[f32; 8]` arrays: every stage is a
//! loop over the lanes
//! with no branch on a lane's values (selects instead), which the compiler turns into
//! vector code — 256-bit AVX2 where the CPU has it (the same source compiled a second time
//! with the feature on, chosen at run time), SSE2 otherwise. Both copies do the same f32
//! operations in the same order (no fused multiply-add), and those are the one-chain
//! [`Encoder`]'s (glam's order for a quaternion's product and its rotation of a vector), so
//! a lane's frame is the bytes that encoder writes for the same pose.
//!
//! Per node, in the order the scalar [`Encoder`] runs them: load the lanes' local
//! transforms (checked to be, where uncoded, finite and at the default within that
//! encoder's tolerance, by its own test; a coded value that is not finite fails the bound
//! check below as NaN, or leaves a translation's grid), the original model-space transform from the pose's
//! values, coded or not; the translation quantised against the decoded parent (error
//! compensation); where the node or an ancestor is scaled, the model scales, composed
//! apart as the scalar encoder composes them (a child's position is its parent's plus the
//! parent's rotation of the parent's model scale times its translation; a model scale is
//! the parent's times the local one, a coded one quantised against the decoded parent's);
//! the rotation as smallest-three on the fine grid against the decoded
//! parent, its residual against the prediction rounded to the nearest unit of the joint
//! (no error diffusion: the crowd profile's margin is chosen for that); then the bound
//! check of the node's virtual vertices (`|Δp| + 2·3 cm·|Δq|` ≤ 0.95 of the bound). A
//! joint over the bound is sent exactly (an escape) on the spot, so its children are
//! quantised against the refined parent; a lane whose joint is still over it (the error
//! comes from above), whose estimate the check's own f32 rounding could carry past the
//! bound (a large character, or one far from the origin: the reach times
//! [`F32_ROUNDING_PER_M`]; the one-chain encoder settles those in f64), or whose pose the
//! lanes cannot take, is left to its own encoder, which refines further or returns the
//! error. What the lanes quantise is written to each
//! lane's [`Encoder`] and coded by it ([`Encoder::emit`]), so each lane's stream is an
//! ordinary crowd chain.

#![allow(
    clippy::needless_range_loop,
    reason = "lane loops index parallel per-lane arrays: the shape that vectorises"
)]

use crate::encoder::{
    CHECK_FRACTION, Encoder, F32_ROUNDING_PER_M, PoseRef, near_default_rotation, near_default_vec,
};
use crate::encoder_batch::BATCH;
use crate::layout::{HALF_RANGE, Layout, NodeLayout, VIRTUAL_VERTEX_M};
use crate::quant::{FINE_BITS, quantise_linear};
use rigstream_anim::glam::{Quat, Vec3};
use rigstream_anim::{NO_PARENT, Transform};

/// Lanes per pass: one 256-bit register of f32. A batch of [`BATCH`] runs in two passes,
/// which keeps a pass's planes and chain states within the first-level cache.
const L: usize = 8;
/// One node's original and decoded model-space rotation (xyzw), position (xyz) and scale
/// (xyz), and its reach, a plane of lanes per component.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Planes {
    /// The components, at [`ORIG_ROT`], [`ORIG_POS`], [`ORIG_SCALE`], [`DEC_ROT`],
    /// [`DEC_POS`], [`DEC_SCALE`] and [`REACH`].
    p: [[f32; L]; 21],
    /// Whether the node's model scale may be off one (its own scale coded or off one, or an
    /// ancestor's): only then do its scale planes hold values, and only then do its
    /// children compose their positions with them.
    scaled: bool,
}

impl Planes {
    const ZERO: Planes = Planes {
        p: [[0.0; L]; 21],
        scaled: false,
    };
}
/// One f32 per lane.
type F = [f32; L];
/// The largest fine-grid index.
const GRID_MAX: i32 = (1 << FINE_BITS) - 1;

/// A quaternion per lane.
#[derive(Clone, Copy)]
struct Q {
    x: F,
    y: F,
    z: F,
    w: F,
}

/// A vector per lane.
#[derive(Clone, Copy)]
struct V {
    x: F,
    y: F,
    z: F,
}

impl Q {
    fn splat(q: Quat) -> Q {
        Q {
            x: [q.x; L],
            y: [q.y; L],
            z: [q.z; L],
            w: [q.w; L],
        }
    }

    /// The Hamilton product `a ⊗ b` (glam's order of operations), `a` conjugated when
    /// `conj_a`.
    #[inline(always)]
    fn mul(a: &Q, b: &Q, conj_a: bool) -> Q {
        let s = if conj_a { -1.0 } else { 1.0 };
        let mut o = Q::splat(Quat::IDENTITY);
        for l in 0..L {
            let (ax, ay, az, aw) = (a.x[l] * s, a.y[l] * s, a.z[l] * s, a.w[l]);
            let (bx, by, bz, bw) = (b.x[l], b.y[l], b.z[l], b.w[l]);
            o.x[l] = aw * bx + ax * bw + ay * bz - az * by;
            o.y[l] = aw * by - ax * bz + ay * bw + az * bx;
            o.z[l] = aw * bz + ax * by - ay * bx + az * bw;
            o.w[l] = aw * bw - ax * bx - ay * by - az * bz;
        }
        o
    }

    /// `q` (conjugated when `conj`) applied to `v` as glam's `Quat * Vec3` computes it, so
    /// a lane's positions are the one-chain encoder's to the bit: `v·(w² − u·u) +
    /// u·(2 v·u) + (u × v)·2w`, each dot product summed left to right.
    #[inline(always)]
    fn rotate(q: &Q, v: &V, conj: bool) -> V {
        let s = if conj { -1.0 } else { 1.0 };
        let mut o = V::splat(Vec3::ZERO);
        for l in 0..L {
            let (ux, uy, uz, w) = (q.x[l] * s, q.y[l] * s, q.z[l] * s, q.w[l]);
            let (vx, vy, vz) = (v.x[l], v.y[l], v.z[l]);
            let a = w * w - (ux * ux + uy * uy + uz * uz);
            let d = (vx * ux + vy * uy + vz * uz) * 2.0;
            let w2 = w * 2.0;
            let (cx, cy, cz) = (uy * vz - vy * uz, uz * vx - vz * ux, ux * vy - vx * uy);
            o.x[l] = vx * a + ux * d + cx * w2;
            o.y[l] = vy * a + uy * d + cy * w2;
            o.z[l] = vz * a + uz * d + cz * w2;
        }
        o
    }

    fn load(p: &Planes, at: usize) -> Q {
        Q {
            x: p.p[at],
            y: p.p[at + 1],
            z: p.p[at + 2],
            w: p.p[at + 3],
        }
    }

    fn store(&self, p: &mut Planes, at: usize) {
        p.p[at] = self.x;
        p.p[at + 1] = self.y;
        p.p[at + 2] = self.z;
        p.p[at + 3] = self.w;
    }
}

impl V {
    fn splat(v: Vec3) -> V {
        V {
            x: [v.x; L],
            y: [v.y; L],
            z: [v.z; L],
        }
    }

    #[inline(always)]
    fn add(a: &V, b: &V) -> V {
        let mut o = *a;
        for l in 0..L {
            o.x[l] += b.x[l];
            o.y[l] += b.y[l];
            o.z[l] += b.z[l];
        }
        o
    }

    #[inline(always)]
    fn sub(a: &V, b: &V) -> V {
        let mut o = *a;
        for l in 0..L {
            o.x[l] -= b.x[l];
            o.y[l] -= b.y[l];
            o.z[l] -= b.z[l];
        }
        o
    }

    /// Whether the first `n` lanes are (1, 1, 1): a node whose lanes all are composes no
    /// scale (multiplying by one changes no bit, so either way gives the same bits).
    #[inline(always)]
    fn is_one(&self, n: usize) -> bool {
        (0..n).all(|l| self.x[l] == 1.0 && self.y[l] == 1.0 && self.z[l] == 1.0)
    }

    /// The component-wise product `a · b`.
    #[inline(always)]
    fn mul(a: &V, b: &V) -> V {
        let mut o = *a;
        for l in 0..L {
            o.x[l] *= b.x[l];
            o.y[l] *= b.y[l];
            o.z[l] *= b.z[l];
        }
        o
    }

    /// The component-wise quotient `a / b`.
    #[inline(always)]
    fn div(a: &V, b: &V) -> V {
        let mut o = *a;
        for l in 0..L {
            o.x[l] /= b.x[l];
            o.y[l] /= b.y[l];
            o.z[l] /= b.z[l];
        }
        o
    }

    fn load(p: &Planes, at: usize) -> V {
        V {
            x: p.p[at],
            y: p.p[at + 1],
            z: p.p[at + 2],
        }
    }

    fn store(&self, p: &mut Planes, at: usize) {
        p.p[at] = self.x;
        p.p[at + 1] = self.y;
        p.p[at + 2] = self.z;
    }
}

/// Where a node's transforms live in its [`Planes`]: original rotation and position, then
/// decoded, then the original and decoded scales (only where the node is scaled), then the
/// reach (the largest coordinate of the original position of the node and its ancestors,
/// as the one-chain encoder's bound check sizes its f32 rounding).
const ORIG_ROT: usize = 0;
const ORIG_POS: usize = 4;
const DEC_ROT: usize = 7;
const DEC_POS: usize = 11;
const ORIG_SCALE: usize = 14;
const DEC_SCALE: usize = 17;
const REACH: usize = 20;

/// What one lane reads of its chain and writes for it.
struct Lane<'a> {
    pred: &'a [i32],
    last_idx: &'a [u8],
    x_new: &'a mut [i32],
    rot_res: &'a mut [i32],
    idx_new: &'a mut [u8],
    escape: &'a mut [bool],
}

/// What the stages share: the layout, the lanes' poses and chains, which lanes are still
/// on the vector path, and the per-node planes.
struct Lanes<'a, 'p> {
    layout: &'a Layout,
    node_first: &'a [u32],
    poses: &'a [PoseRef<'p>],
    lanes: Vec<Lane<'a>>,
    ok: [bool; L],
    planes: &'a mut [Planes],
    limit: f32,
    /// The bound itself, metres.
    bound: f32,
    /// Joints refined (sent exactly) per lane.
    refined: [u64; L],
}

/// Whether the lanes can take `layout` at all: a crowd layout (with or without scales).
pub(crate) fn fits(layout: &Layout) -> bool {
    layout.profile == crate::layout::Profile::Crowd
}

/// Quantises `poses[l]` on `encoders[l]` for the lanes marked `ready` (a delta of a pose of
/// the layout's sizes) into each encoder's scratch; returns the lanes done, whose encoder
/// only has to [`Encoder::emit`] the frame (the others must encode it themselves).
pub(crate) fn quantise(
    layout: &Layout,
    encoders: &mut [&mut Encoder],
    planes: &mut Vec<Planes>,
    poses: &[PoseRef<'_>],
    ready: [bool; BATCH],
) -> [bool; BATCH] {
    if planes.len() < layout.nodes.len() {
        planes.resize(layout.nodes.len(), Planes::ZERO);
    }
    let avx2 = {
        #[cfg(target_arch = "x86_64")]
        {
            std::arch::is_x86_feature_detected!("avx2")
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            false
        }
    };
    let mut done = [false; BATCH];
    for (pass, (encoders, poses)) in encoders.chunks_mut(L).zip(poses.chunks(L)).enumerate() {
        let mut r = [false; L];
        r[..encoders.len()].copy_from_slice(&ready[pass * L..pass * L + encoders.len()]);
        if !r.iter().any(|&x| x) {
            continue;
        }
        let d = if avx2 {
            // SAFETY: the CPU has AVX2, the only feature `quantise_avx2` is compiled with.
            #[cfg(target_arch = "x86_64")]
            #[allow(unsafe_code)]
            unsafe {
                quantise_avx2(layout, encoders, planes, poses, r)
            }
            #[cfg(not(target_arch = "x86_64"))]
            quantise_portable(layout, encoders, planes, poses, r)
        } else {
            quantise_portable(layout, encoders, planes, poses, r)
        };
        done[pass * L..pass * L + L].copy_from_slice(&d);
    }
    done
}

/// [`quantise`] compiled for the CPU's baseline features.
pub(crate) fn quantise_portable(
    layout: &Layout,
    encoders: &mut [&mut Encoder],
    planes: &mut [Planes],
    poses: &[PoseRef<'_>],
    ready: [bool; L],
) -> [bool; L] {
    run(layout, encoders, planes, poses, ready)
}

/// [`quantise`] compiled with AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn quantise_avx2(
    layout: &Layout,
    encoders: &mut [&mut Encoder],
    planes: &mut [Planes],
    poses: &[PoseRef<'_>],
    ready: [bool; L],
) -> [bool; L] {
    run(layout, encoders, planes, poses, ready)
}

/// The stages over every node, then the weights.
#[inline(always)]
fn run(
    layout: &Layout,
    encoders: &mut [&mut Encoder],
    planes: &mut [Planes],
    poses: &[PoseRef<'_>],
    ready: [bool; L],
) -> [bool; L] {
    let mut node_first: &[u32] = &[];
    let mut lanes = Vec::with_capacity(L);
    for e in encoders.iter_mut() {
        let (lane, first) = e.crowd_lane();
        lanes.push(lane);
        node_first = first;
    }
    let mut s = Lanes {
        layout,
        node_first,
        poses,
        lanes,
        ok: ready,
        planes,
        limit: layout.bound_m * CHECK_FRACTION,
        bound: layout.bound_m,
        refined: [0; L],
    };
    for (k, node) in layout.nodes.iter().enumerate() {
        // Load: the lanes' local transforms and the node's original model-space transform
        // (the local translation scaled by the parent's model scale where it has one).
        let (local_rot, local_pos, local_scale) = s.load(k, node);
        let (parent_rot, parent_pos) = s.parent(node, DEC_ROT, DEC_POS);
        let (orig_parent_rot, orig_parent_pos) = s.parent(node, ORIG_ROT, ORIG_POS);
        let parent_scale = s.parent_scale(node);
        let orig_rot = Q::mul(&orig_parent_rot, &local_rot, false);
        let local_pos = match &parent_scale {
            Some((orig_parent_scale, _)) => V::mul(orig_parent_scale, &local_pos),
            None => local_pos,
        };
        let orig_pos = V::add(
            &orig_parent_pos,
            &Q::rotate(&orig_parent_rot, &local_pos, false),
        );
        // Translation: quantised against the decoded parent.
        let parent_dec = (
            &parent_rot,
            &parent_pos,
            parent_scale.as_ref().map(|s| &s.1),
        );
        let dec_pos = s.translation(k, node, parent_dec, &orig_pos);
        // Scale: where the node is scaled (its scale coded, its default or a lane's pose
        // off one), the model scales, a coded one quantised against the decoded parent's.
        let scaled = node.channels.scale
            || node.default.scale != Vec3::ONE
            || !local_scale.is_one(s.poses.len());
        if scaled || parent_scale.is_some() {
            let (orig_scale, dec_scale) = s.scale(k, node, parent_scale.as_ref(), &local_scale);
            orig_scale.store(&mut s.planes[k], ORIG_SCALE);
            dec_scale.store(&mut s.planes[k], DEC_SCALE);
        }
        // Rotation: smallest-three on the fine grid against the decoded parent, DPCM to the
        // nearest unit, refined on the spot where the bound check fails.
        let reach = s.reach(node, &orig_pos);
        let model = (&orig_rot, &orig_pos, &dec_pos, &reach);
        let dec_rot = s.rotation(k, node, &parent_rot, model);
        let p = &mut s.planes[k];
        p.p[REACH] = reach;
        orig_rot.store(p, ORIG_ROT);
        orig_pos.store(p, ORIG_POS);
        dec_rot.store(p, DEC_ROT);
        dec_pos.store(p, DEC_POS);
        p.scaled = scaled || parent_scale.is_some();
    }
    // Weights: morph and physics weights on their linear grids, lane by lane.
    s.weights();
    let Lanes { ok, refined, .. } = s;
    for (e, r) in encoders.iter_mut().zip(refined) {
        e.refinements += r;
    }
    ok
}

impl Lanes<'_, '_> {
    /// Node `k`'s local rotation (normalised where it is off unit length, across the lanes),
    /// translation and scale per lane, as the pose holds them; lanes whose uncoded channels
    /// are off their defaults by more than the one-chain encoder's tolerance
    /// ([`near_default_vec`], [`near_default_rotation`]) leave the vector path, and so do
    /// uncoded values that are not finite. Coded ones are not checked here: they reach the
    /// bound check as NaN, which fails it, or a translation or scale off its grid.
    #[inline(always)]
    fn load(&mut self, k: usize, node: &NodeLayout) -> (Q, V, V) {
        let mut rot = Q::splat(node.default.rotation);
        let mut pos = V::splat(node.default.translation);
        let mut scale = V::splat(node.default.scale);
        let d = &node.default;
        let (coded_rot, coded_pos) = (node.channels.rotation, node.channels.translation);
        let coded_scale = node.channels.scale;
        for (l, p) in self.poses.iter().enumerate() {
            let t: &Transform = if k == 0 { &p.world } else { &p.local[k - 1] };
            let (q, v) = (t.rotation, t.translation);
            (rot.x[l], rot.y[l], rot.z[l], rot.w[l]) = (q.x, q.y, q.z, q.w);
            (pos.x[l], pos.y[l], pos.z[l]) = (v.x, v.y, v.z);
            // The original model transform is the pose's, coded or not, as the one-chain
            // encoder composes it (an uncoded channel decodes as the default all the same).
            (scale.x[l], scale.y[l], scale.z[l]) = (t.scale.x, t.scale.y, t.scale.z);
            // An uncoded channel counts as its default by the one-chain encoder's own test
            // (within its tolerance), so the lanes take every pose that encoder takes.
            self.ok[l] &= (coded_scale || near_default_vec(t.scale, d.scale))
                && (coded_rot || near_default_rotation(q, d.rotation))
                && (coded_pos || near_default_vec(v, d.translation));
        }
        for l in 0..L {
            let q = (rot.x[l], rot.y[l], rot.z[l], rot.w[l]);
            let len2 = q.0 * q.0 + q.1 * q.1 + q.2 * q.2 + q.3 * q.3;
            let s = if (len2 - 1.0).abs() > 1e-5 {
                1.0 / len2.sqrt()
            } else {
                1.0
            };
            (rot.x[l], rot.y[l], rot.z[l], rot.w[l]) = (q.0 * s, q.1 * s, q.2 * s, q.3 * s);
        }
        (rot, pos, scale)
    }

    /// The parent's rotation and position planes at `rot` and `pos` (the identity for node 0).
    #[inline(always)]
    fn parent(&self, node: &NodeLayout, rot: usize, pos: usize) -> (Q, V) {
        if node.parent == NO_PARENT {
            (Q::splat(Quat::IDENTITY), V::splat(Vec3::ZERO))
        } else {
            let p = &self.planes[node.parent as usize];
            (Q::load(p, rot), V::load(p, pos))
        }
    }

    /// The node's reach per lane: the larger of its parent's and its own original
    /// position's largest coordinate.
    #[inline(always)]
    fn reach(&self, node: &NodeLayout, orig_pos: &V) -> F {
        let mut r = [0f32; L];
        for l in 0..L {
            let own = orig_pos.x[l]
                .abs()
                .max(orig_pos.y[l].abs().max(orig_pos.z[l].abs()));
            r[l] = if node.parent == NO_PARENT {
                own
            } else {
                self.planes[node.parent as usize].p[REACH][l].max(own)
            };
        }
        r
    }

    /// The parent's original and decoded model scales where it is scaled (`None` for node 0
    /// and under unscaled parents, whose scale is one).
    #[inline(always)]
    fn parent_scale(&self, node: &NodeLayout) -> Option<(V, V)> {
        if node.parent == NO_PARENT {
            return None;
        }
        let p = &self.planes[node.parent as usize];
        p.scaled
            .then(|| (V::load(p, ORIG_SCALE), V::load(p, DEC_SCALE)))
    }

    /// The lanes' `target` on the grid of `step` from `origin`, its indices written from
    /// channel `c` on (lanes beyond ±2^30 steps leave the vector path). Returns the decoded
    /// values.
    #[inline(always)]
    fn quantise_vec3(&mut self, target: &V, origin: Vec3, step: f32, c: usize) -> V {
        let o = origin;
        let mut dec = V::splat(o);
        for (a, (tv, dv, ov)) in [
            (&target.x, &mut dec.x, o.x),
            (&target.y, &mut dec.y, o.y),
            (&target.z, &mut dec.z, o.z),
        ]
        .into_iter()
        .enumerate()
        {
            for l in 0..self.lanes.len() {
                match quantise_linear(tv[l], ov, step) {
                    Some(i) if self.ok[l] => {
                        self.lanes[l].x_new[c + a] = i;
                        dv[l] = ov + i as f32 * step;
                    }
                    _ => self.ok[l] = false,
                }
            }
        }
        dec
    }

    /// Translation: a coded one on its grid against the decoded parent `(rotation,
    /// position, scale)` (the scale `None` where it is one), an uncoded one at its default.
    /// Returns the node's decoded position, the translation scaled by the decoded parent's
    /// scale.
    #[inline(always)]
    fn translation(
        &mut self,
        k: usize,
        node: &NodeLayout,
        (pr, pp, ps): (&Q, &V, Option<&V>),
        orig_pos: &V,
    ) -> V {
        let t = if node.channels.translation {
            let target = Q::rotate(pr, &V::sub(orig_pos, pp), true);
            let target = match ps {
                Some(ps) => V::div(&target, ps),
                None => target,
            };
            let c = self.node_first[k] as usize + if node.channels.rotation { 3 } else { 0 };
            self.quantise_vec3(&target, node.default.translation, node.trans_step, c)
        } else {
            V::splat(node.default.translation)
        };
        let t = match ps {
            Some(ps) => V::mul(ps, &t),
            None => t,
        };
        V::add(pp, &Q::rotate(pr, &t, false))
    }

    /// Scale: the original model scale (the parent's times the local one) and the decoded
    /// one (the decoded parent's times the local one: a coded one on its grid against the
    /// decoded parent's, an uncoded one at its default), the parents' `(original, decoded)`
    /// `None` where they are one.
    #[inline(always)]
    fn scale(&mut self, k: usize, node: &NodeLayout, parent: Option<&(V, V)>, local: &V) -> (V, V) {
        let orig = match parent {
            Some((ps_o, _)) => V::mul(ps_o, local),
            None => *local,
        };
        let dec = if node.channels.scale {
            let target = match parent {
                Some((_, ps_d)) => V::div(&orig, ps_d),
                None => orig,
            };
            let c = self.node_first[k] as usize
                + 3 * (usize::from(node.channels.rotation)
                    + usize::from(node.channels.translation));
            self.quantise_vec3(&target, node.default.scale, node.scale_step, c)
        } else {
            V::splat(node.default.scale)
        };
        let dec = match parent {
            Some((_, ps_d)) => V::mul(ps_d, &dec),
            None => dec,
        };
        (orig, dec)
    }
}

impl Lanes<'_, '_> {
    /// Rotation: a coded one as smallest-three against the decoded parent, its residuals
    /// rounded to the nearest unit, escaped (sent exactly) where its dropped component
    /// changed, its residual leaves the grid or the bound check fails; an uncoded one at its
    /// default. Lanes that still fail the bound leave the vector path, and so do lanes the
    /// f32 check cannot settle (the one-chain encoder checks those in f64). `model` is the
    /// node's original rotation and position, decoded position and reach. Returns the
    /// node's decoded model-space rotation.
    #[inline(always)]
    fn rotation(&mut self, k: usize, node: &NodeLayout, pr: &Q, model: (&Q, &V, &V, &F)) -> Q {
        let n = self.lanes.len();
        if !node.channels.rotation {
            let dec_rot = Q::mul(pr, &Q::splat(node.default.rotation), false);
            let (viol, unsure) = self.violations(&dec_rot, model);
            for l in 0..n {
                self.lanes[l].escape[k] = false;
                self.ok[l] &= !viol[l] && !unsure[l];
            }
            return dec_rot;
        }
        let orig_rot = model.0;
        let c = self.node_first[k] as usize;
        let target = Q::mul(pr, orig_rot, true);
        let mut prev = [0u32; L];
        let mut pred = [[0i32; L]; 3];
        for (l, lane) in self.lanes.iter().enumerate() {
            prev[l] = u32::from(lane.last_idx[k]);
            for (a, p) in pred.iter_mut().enumerate() {
                p[l] = lane.pred[c + a];
            }
        }
        let (idx, g) = grid(&target, &prev);
        let mut q = Quantised::dpcm(&g, &pred, node.rot_unit as i32);
        for l in 0..L {
            q.escape[l] |= idx[l] != prev[l];
        }
        q.apply_exact(&g, q.escape);
        let mut dec_rot = Q::mul(pr, &dequantise(&idx, &q.x), false);
        let (mut viol, mut unsure) = self.violations(&dec_rot, model);
        let mut refine = [false; L];
        for l in 0..L {
            refine[l] = viol[l] && !q.escape[l] && self.ok[l];
        }
        if refine.iter().any(|&r| r) {
            q.apply_exact(&g, refine);
            dec_rot = Q::mul(pr, &dequantise(&idx, &q.x), false);
            (viol, unsure) = self.violations(&dec_rot, model);
        }
        for (l, lane) in self.lanes.iter_mut().enumerate() {
            self.ok[l] &= !viol[l] && !unsure[l];
            self.refined[l] += u64::from(refine[l]);
            for a in 0..3 {
                lane.x_new[c + a] = q.x[a][l];
                lane.rot_res[c + a] = q.res[a][l];
            }
            lane.idx_new[k] = idx[l] as u8;
            lane.escape[k] = q.escape[l];
        }
        dec_rot
    }

    /// The bound check of a node per lane: `|Δp| + 2·3 cm·|Δq|` over the limit (or NaN),
    /// `Δq` the four-component difference of the sign-aligned rotations; and the lanes
    /// where the check's f32 rounding (the reach times [`F32_ROUNDING_PER_M`]) could carry
    /// the estimate past the bound, which the one-chain encoder settles in f64.
    #[inline(always)]
    fn violations(&self, dec_rot: &Q, model: (&Q, &V, &V, &F)) -> ([bool; L], [bool; L]) {
        let (orig_rot, orig_pos, dec_pos, reach) = model;
        let mut out = [false; L];
        let mut unsure = [false; L];
        for l in 0..L {
            let (dx, dy, dz) = (
                dec_pos.x[l] - orig_pos.x[l],
                dec_pos.y[l] - orig_pos.y[l],
                dec_pos.z[l] - orig_pos.z[l],
            );
            let dp = (dx * dx + dy * dy + dz * dz).sqrt();
            let (a, b) = (dec_rot, orig_rot);
            let dot = a.x[l] * b.x[l] + a.y[l] * b.y[l] + a.z[l] * b.z[l] + a.w[l] * b.w[l];
            let s = if dot < 0.0 { -1.0 } else { 1.0 };
            let (qx, qy, qz, qw) = (
                a.x[l] - s * b.x[l],
                a.y[l] - s * b.y[l],
                a.z[l] - s * b.z[l],
                a.w[l] - s * b.w[l],
            );
            let dq = (qx * qx + qy * qy + qz * qz + qw * qw).sqrt();
            // Written so that NaN (a pose that is not finite) fails the check.
            let e = dp + 2.0 * VIRTUAL_VERTEX_M * dq;
            out[l] = e > self.limit || e.is_nan();
            unsure[l] = e + reach[l] * F32_ROUNDING_PER_M > self.bound;
        }
        (out, unsure)
    }

    /// Weights: each lane's morph and physics weights on their linear grids; a lane with a
    /// weight that is not finite or off the grid leaves the vector path.
    fn weights(&mut self) {
        let layout = self.layout;
        let first = self.node_first.last().map_or(0, |&f| {
            let last = layout.nodes.last().expect("a layout has node 0");
            f as usize + last.channels.scalar_count()
        });
        for (l, lane) in self.lanes.iter_mut().enumerate() {
            if !self.ok[l] {
                continue;
            }
            let pose = &self.poses[l];
            let weights = pose
                .morph
                .iter()
                .zip(&layout.morph_defaults)
                .map(|(w, d)| (*w, *d, layout.morph_step))
                .chain(
                    layout
                        .physics
                        .then_some((pose.physics, 0.0, layout.physics_step)),
                );
            for (i, (w, d, step)) in weights.enumerate() {
                match quantise_linear(w, d, step) {
                    Some(x) if w.is_finite() => lane.x_new[first + i] = x,
                    _ => self.ok[l] = false,
                }
            }
        }
    }
}

/// One rotation's three components per lane: grid indices, residuals in units, escapes.
struct Quantised {
    x: [[i32; L]; 3],
    res: [[i32; L]; 3],
    escape: [bool; L],
}

impl Quantised {
    /// DPCM on the fine grid: each component's residual against its prediction rounded to
    /// the nearest `unit` (half away from zero); a lane escapes where the result leaves the
    /// grid.
    #[inline(always)]
    fn dpcm(g: &[F; 3], pred: &[[i32; L]; 3], unit: i32) -> Quantised {
        let inv_m = 1.0 / unit as f32;
        let mut q = Quantised {
            x: [[0; L]; 3],
            res: [[0; L]; 3],
            escape: [false; L],
        };
        for a in 0..3 {
            for l in 0..L {
                let d = (g[a][l] - pred[a][l] as f32) * inv_m;
                let r = (d + 0.5f32.copysign(d)) as i32;
                let x = pred[a][l].wrapping_add(r.wrapping_mul(unit));
                let off = !(0..=GRID_MAX).contains(&x) || d.abs() > (1 << 24) as f32;
                q.escape[l] |= off;
                q.res[a][l] = r;
                q.x[a][l] = x;
            }
        }
        q
    }

    /// Sends the lanes in `mask` exactly: the grid position rounded (residuals 0, escape).
    #[inline(always)]
    fn apply_exact(&mut self, g: &[F; 3], mask: [bool; L]) {
        for a in 0..3 {
            for l in 0..L {
                let exact = ((g[a][l] + 0.5) as i32).clamp(0, GRID_MAX);
                if mask[l] {
                    self.x[a][l] = exact;
                    self.res[a][l] = 0;
                }
            }
        }
        for l in 0..L {
            self.escape[l] |= mask[l];
        }
    }
}

/// Smallest-three per lane ([`crate::quant::rotation_index`] with the last frame's dropped
/// component `prev`, then [`crate::quant::grid_position`] on the fine grid): the dropped
/// component and the kept ones as unrounded fine-grid positions.
#[inline(always)]
fn grid(q: &Q, prev: &[u32; L]) -> ([u32; L], [F; 3]) {
    let inv_step = Layout::inv_rot_step(FINE_BITS);
    let mut idx = [0u32; L];
    let mut g = [[0f32; L]; 3];
    for l in 0..L {
        let c = [q.x[l], q.y[l], q.z[l], q.w[l]];
        let m = c.map(f32::abs);
        // The first largest magnitude, as selects (strictly greater keeps the earlier one).
        let (mut best, mut bm) = (0u32, m[0]);
        (best, bm) = if m[1] > bm { (1, m[1]) } else { (best, bm) };
        (best, bm) = if m[2] > bm { (2, m[2]) } else { (best, bm) };
        best = if m[3] > bm { 3 } else { best };
        let p = prev[l];
        let mp = pick(&m, p);
        let fits = (p == 0 || m[0] <= HALF_RANGE)
            && (p == 1 || m[1] <= HALF_RANGE)
            && (p == 2 || m[2] <= HALF_RANGE)
            && (p == 3 || m[3] <= HALF_RANGE);
        let i = if mp >= 0.5 && fits { p } else { best };
        idx[l] = i;
        let sign = if pick(&c, i) < 0.0 { -1.0 } else { 1.0 };
        let kept = [
            if i == 0 { c[1] } else { c[0] },
            if i <= 1 { c[2] } else { c[1] },
            if i <= 2 { c[3] } else { c[2] },
        ];
        for a in 0..3 {
            g[a][l] = (kept[a] * sign + HALF_RANGE) * inv_step;
        }
    }
    (idx, g)
}

/// `c[i]` as selects (no indexed load, so the lane loop vectorises).
#[inline(always)]
fn pick(c: &[f32; 4], i: u32) -> f32 {
    let lo = if i == 0 { c[0] } else { c[1] };
    let hi = if i == 2 { c[2] } else { c[3] };
    if i <= 1 { lo } else { hi }
}

/// The decoded local rotation per lane: [`crate::quant::dequantise_rotation`] on the fine
/// grid, the same f32 operations in the same order as every decoder.
#[inline(always)]
fn dequantise(idx: &[u32; L], x: &[[i32; L]; 3]) -> Q {
    let step = Layout::rot_step(FINE_BITS);
    let mut q = Q::splat(Quat::IDENTITY);
    for l in 0..L {
        let c0 = x[0][l] as f32 * step - HALF_RANGE;
        let c1 = x[1][l] as f32 * step - HALF_RANGE;
        let c2 = x[2][l] as f32 * step - HALF_RANGE;
        let w = (1.0 - ((c0 * c0 + c1 * c1) + c2 * c2)).max(0.0).sqrt();
        let i = idx[l];
        q.x[l] = if i == 0 { w } else { c0 };
        q.y[l] = if i == 0 {
            c0
        } else if i == 1 {
            w
        } else {
            c1
        };
        q.z[l] = if i <= 1 {
            c1
        } else if i == 2 {
            w
        } else {
            c2
        };
        q.w[l] = if i == 3 { w } else { c2 };
    }
    q
}

impl Encoder {
    /// The parts of this chain the lanes read (predictions, last dropped components) and
    /// write (the frame's quantisation), and its channel map's node offsets.
    fn crowd_lane(&mut self) -> (Lane<'_>, &[u32]) {
        let sc = &mut self.scratch;
        (
            Lane {
                pred: &self.pred,
                last_idx: &self.state.idx,
                x_new: &mut sc.x_new,
                rot_res: &mut sc.rot_res,
                idx_new: &mut sc.idx_new,
                escape: &mut sc.escape,
            },
            &self.map.node_first,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::layout::{Channels, LayoutSpec, Profile};
    use std::sync::Arc;

    /// A four-joint chain on the crowd profile, and lane `l`'s pose at time `t`; `scaled`:
    /// joint 1's scale animated and joint 3's at 0.5 (uncoded).
    fn rig(scaled: bool) -> (Arc<Layout>, impl Fn(usize, f32) -> Vec<Transform>) {
        let parents = [NO_PARENT, 0, 1, 2];
        let rest_scale = move |j: usize| {
            if scaled && j == 3 {
                Vec3::splat(0.5)
            } else {
                Vec3::ONE
            }
        };
        let rest: Vec<Transform> = (0..4)
            .map(|j| Transform {
                translation: Vec3::new(0.0, if j == 0 { 1.0 } else { 0.3 }, 0.0),
                scale: rest_scale(j),
                ..Transform::IDENTITY
            })
            .collect();
        let mut channels = [Channels {
            rotation: true,
            ..Channels::NONE
        }; 4];
        channels[0].translation = true;
        channels[1].scale = scaled;
        let spec = LayoutSpec {
            parents: &parents,
            rest: &rest,
            channels: &channels,
            world: Channels::NONE,
            morph_defaults: &[],
            physics: false,
        };
        let layout = Arc::new(Layout::build(&spec, Profile::Crowd).unwrap());
        let pose = move |l: usize, t: f32| -> Vec<Transform> {
            (0..4)
                .map(|j| Transform {
                    translation: if j == 0 {
                        Vec3::new(0.1 * t, 1.0, 0.02 * l as f32)
                    } else {
                        rest[j].translation
                    },
                    rotation: Quat::from_euler(
                        rigstream_anim::glam::EulerRot::XYZ,
                        0.3 * (t + l as f32).sin(),
                        1.7 * t + 0.2 * j as f32,
                        0.1 * l as f32,
                    ),
                    scale: if scaled && j == 1 {
                        Vec3::new(1.0 + 0.2 * t.sin(), 0.9, 1.1 + 0.01 * l as f32)
                    } else {
                        rest_scale(j)
                    },
                })
                .collect()
        };
        (layout, pose)
    }

    #[test]
    fn the_avx2_and_portable_copies_quantise_to_the_same_bits() {
        for scaled in [false, true] {
            same_bits_on_both_copies(scaled);
        }
    }

    fn same_bits_on_both_copies(scaled: bool) {
        let (layout, pose) = rig(scaled);
        let mut encoders: Vec<Encoder> = (0..L).map(|_| Encoder::new(layout.clone())).collect();
        let mut planes: Vec<Planes> = vec![Planes::ZERO; layout.nodes.len()];
        let mut vector = 0;
        for frame in 0..40 {
            let t = frame as f32 / 60.0;
            let locals: Vec<Vec<Transform>> = (0..L).map(|l| pose(l, t)).collect();
            let poses: Vec<PoseRef<'_>> = locals
                .iter()
                .map(|local| PoseRef {
                    world: Transform::IDENTITY,
                    local,
                    morph: &[],
                    physics: 0.0,
                })
                .collect();
            if frame == 0 {
                for (e, p) in encoders.iter_mut().zip(&poses) {
                    e.encode(0, p, &mut Vec::new()).unwrap();
                }
                continue;
            }
            let mut a = encoders.clone();
            let mut b = encoders.clone();
            let mut ra: Vec<&mut Encoder> = a.iter_mut().collect();
            let mut rb: Vec<&mut Encoder> = b.iter_mut().collect();
            let done_a = quantise(&layout, &mut ra, &mut planes, &poses, [true; BATCH]);
            let done_b = quantise_portable(&layout, &mut rb, &mut planes, &poses, [true; L]);
            let done_a: [bool; L] = std::array::from_fn(|l| done_a[l]);
            assert_eq!(done_a, done_b, "frame {frame}, scaled {scaled}");
            vector += done_a.iter().filter(|&&d| d).count();
            for (ea, eb) in a.iter().zip(&b) {
                assert_eq!(ea.scratch.x_new, eb.scratch.x_new, "frame {frame}");
                assert_eq!(ea.scratch.idx_new, eb.scratch.idx_new, "frame {frame}");
                assert_eq!(ea.scratch.escape, eb.scratch.escape, "frame {frame}");
            }
            for (l, (e, ea)) in encoders.iter_mut().zip(a.iter_mut()).enumerate() {
                if done_a[l] {
                    ea.emit(frame, &mut Vec::new());
                } else {
                    ea.encode(frame, &poses[l], &mut Vec::new()).unwrap();
                }
                *e = ea.clone();
            }
        }
        assert!(
            vector >= 39 * L * 9 / 10,
            "scaled {scaled}: {vector} lane-frames on the vector path"
        );
    }
}
