//! Chains on one layout encoded together, one character per vector lane: the quantisation
//! (error compensation, error diffusion, the bound check and the first refinement, the
//! offending joint sent exactly) runs on AVX-512 registers for up to sixteen, then each
//! lane's frame is written by its own [`Encoder`]. [`EncoderBatch`] owns sixteen chains;
//! [`encode_batch`] borrows any number of encoders and batches runs with equal layouts.
//!
//! Each lane is an ordinary [`Encoder`] and its stream an ordinary chain: any decoder reads
//! it, and [`EncoderBatch::lane`] gives the encoder for keyframes and joiners. What does
//! not fit the vector path is left to the lane's own encoder, for that lane and frame only:
//! a chain's first frame, a frame whose bound needs more than the first refinement (the
//! scalar encoder refines further), and poses it would refuse (it returns the error). On a
//! CPU without AVX-512F, or for layouts with coded scales or the raw profile, every lane
//! runs its encoder.
//!
//! The lanes compute in another order of f32 operations than [`Encoder`] does, so a lane's
//! bytes can differ from the scalar encoder's by a rounding chosen the other way; both keep
//! the bound, which the vector path checks per joint as the scalar one does.

use std::sync::Arc;

use crate::CodecError;
use crate::encoder::{Encoder, PoseRef};
use crate::layout::{Layout, Profile};
use crate::state::FrameKind;

/// Characters per batch: one per lane of a 512-bit register.
pub const BATCH: usize = 16;

/// Sixteen chains on one layout, encoded together ([module docs](self)).
#[derive(Debug, Clone)]
pub struct EncoderBatch {
    lanes: Vec<Encoder>,
    scratch: BatchScratch,
    vector_frames: u64,
}

/// One node's original and decoded model-space transforms, a plane of 16 lanes per
/// component: rotation xyzw, position xyz, scale xyz; original then decoded.
type Planes = [[f32; BATCH]; 20];

impl EncoderBatch {
    /// Sixteen fresh chains on `layout`; the first frame of each will be a keyframe.
    pub fn new(layout: Arc<Layout>) -> Self {
        Self {
            lanes: (0..BATCH).map(|_| Encoder::new(layout.clone())).collect(),
            scratch: BatchScratch::default(),
            vector_frames: 0,
        }
    }

    /// The chain of lane `l` (`l < BATCH`): its keyframes, tick and refinements.
    ///
    /// # Panics
    /// When `l ≥ BATCH`.
    pub fn lane(&self, l: usize) -> &Encoder {
        &self.lanes[l]
    }

    /// The chain of lane `l`, to reset it or encode it on its own.
    ///
    /// # Panics
    /// When `l ≥ BATCH`.
    pub fn lane_mut(&mut self, l: usize) -> &mut Encoder {
        &mut self.lanes[l]
    }

    /// [`Encoder::set_error_diffusion`] for every lane.
    pub fn set_error_diffusion(&mut self, on: bool) {
        for e in &mut self.lanes {
            e.set_error_diffusion(on);
        }
    }

    /// How many lane-frames the vector path has encoded (the others went to the lanes' own
    /// encoders).
    pub fn vector_frames(&self) -> u64 {
        self.vector_frames
    }

    /// Encodes `poses[l]` at `tick` on lane `l`, appending its frame to `outs[l]`, for every
    /// lane; each result is what [`Encoder::encode`] returns for that lane (a lane's error
    /// leaves that chain unchanged and the others encoded).
    pub fn encode(
        &mut self,
        tick: u64,
        poses: &[PoseRef<'_>; BATCH],
        outs: &mut [Vec<u8>; BATCH],
    ) -> [Result<FrameKind, CodecError>; BATCH] {
        let mut lanes: Vec<&mut Encoder> = self.lanes.iter_mut().collect();
        let mut results = Vec::with_capacity(BATCH);
        let vector = encode_lanes(
            &mut lanes,
            &mut self.scratch,
            tick,
            poses,
            outs,
            &mut results,
        );
        self.vector_frames += vector as u64;
        let mut results = results.into_iter();
        std::array::from_fn(|_| results.next().expect("one result per lane"))
    }
}

/// What the batched encoder keeps between calls (per-node lane planes), so that encoding
/// allocates nothing once warm. One may serve any layouts, one call at a time.
#[derive(Debug, Clone, Default)]
pub struct BatchScratch {
    planes: Vec<Planes>,
}

/// Encodes `poses[i]` at `tick` on `encoders[i]` for every `i`, appending each frame to
/// `outs[i]` and each result ([`Encoder::encode`]'s) to `results`, in order: runs of up to
/// [`BATCH`] consecutive encoders on equal layouts go through the vector path together
/// (sort encoders by layout to batch them). Returns how many frames the vector path encoded.
///
/// # Panics
/// When the three slices differ in length.
pub fn encode_batch(
    encoders: &mut [&mut Encoder],
    scratch: &mut BatchScratch,
    tick: u64,
    poses: &[PoseRef<'_>],
    outs: &mut [Vec<u8>],
    results: &mut Vec<Result<FrameKind, CodecError>>,
) -> usize {
    assert!(encoders.len() == poses.len() && poses.len() == outs.len());
    let mut vector = 0;
    let mut i = 0;
    while i < encoders.len() {
        let layout = encoders[i].layout().clone();
        let mut end = i + 1;
        while end < encoders.len()
            && end - i < BATCH
            && (Arc::ptr_eq(encoders[end].layout(), &layout) || **encoders[end].layout() == *layout)
        {
            end += 1;
        }
        vector += encode_lanes(
            &mut encoders[i..end],
            scratch,
            tick,
            &poses[i..end],
            &mut outs[i..end],
            results,
        );
        i = end;
    }
    vector
}

/// One run of 1..=[`BATCH`] encoders on equal layouts; pushes a result per encoder.
fn encode_lanes(
    lanes: &mut [&mut Encoder],
    scratch: &mut BatchScratch,
    tick: u64,
    poses: &[PoseRef<'_>],
    outs: &mut [Vec<u8>],
    results: &mut Vec<Result<FrameKind, CodecError>>,
) -> usize {
    let n = lanes.len();
    let layout = lanes[0].layout().clone();
    let fits = layout.profile != Profile::Raw && !layout.nodes.iter().any(|n| n.channels.scale);
    // Lanes the vector path may take: a delta after an earlier tick, of a pose that fits
    // the layout.
    let mut ready = [false; BATCH];
    for (l, e) in lanes.iter().enumerate() {
        ready[l] =
            fits && e.tick().is_some_and(|last| tick > last) && e.check_pose(&poses[l]).is_ok();
    }
    let mut done = [false; BATCH];
    #[cfg(target_arch = "x86_64")]
    if ready.iter().any(|&r| r)
        && let Some(token) = avx512::Token::detect()
    {
        if scratch.planes.len() < layout.nodes.len() {
            scratch
                .planes
                .resize(layout.nodes.len(), [[0.0; BATCH]; 20]);
        }
        done = avx512::quantise(token, &layout, lanes, &mut scratch.planes, poses, ready);
    }
    let mut vector = 0;
    for l in 0..n {
        results.push(if done[l] {
            vector += 1;
            Ok(lanes[l].emit(tick, &mut outs[l]))
        } else {
            lanes[l].encode(tick, &poses[l], &mut outs[l])
        });
    }
    vector
}

#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
mod avx512 {
    //! The vector path: [`quantise`] and the 16-lane types it computes with.

    use std::arch::x86_64::*;
    use std::ops::{Add, Mul, Neg, Sub};

    use super::{BATCH, Planes};
    use crate::encoder::{Encoder, PoseRef};
    use crate::layout::{HALF_RANGE, Layout, VIRTUAL_VERTEX_M};
    use crate::quant::{FINE_BITS, quantise_linear};
    use rigstream_anim::NO_PARENT;

    /// Proof that the CPU has AVX-512F: only [`Token::detect`] makes one, after checking.
    #[derive(Clone, Copy)]
    pub(super) struct Token(());

    impl Token {
        pub(super) fn detect() -> Option<Self> {
            std::arch::is_x86_feature_detected!("avx512f").then_some(Self(()))
        }
    }

    // SAFETY (every `unsafe` block in this module): the intrinsics need AVX-512F. Values of
    // `F` and `I` are only made inside `quantise_avx512`, which runs only with a `Token`
    // (the CPU has AVX-512F); their loads and stores go through references to whole
    // 16-element arrays.

    /// 16 f32 lanes.
    #[derive(Clone, Copy)]
    struct F(__m512);
    /// 16 i32 lanes.
    #[derive(Clone, Copy)]
    struct I(__m512i);
    /// A flag per lane.
    type M = __mmask16;

    impl F {
        #[inline(always)]
        fn splat(x: f32) -> F {
            F(unsafe { _mm512_set1_ps(x) })
        }
        #[inline(always)]
        fn load(a: &[f32; BATCH]) -> F {
            F(unsafe { _mm512_loadu_ps(a.as_ptr()) })
        }
        #[inline(always)]
        fn store(self, out: &mut [f32; BATCH]) {
            unsafe { _mm512_storeu_ps(out.as_mut_ptr(), self.0) }
        }
        #[inline(always)]
        fn sqrt(self) -> F {
            F(unsafe { _mm512_sqrt_ps(self.0) })
        }
        #[inline(always)]
        fn abs(self) -> F {
            F(unsafe { _mm512_abs_ps(self.0) })
        }
        #[inline(always)]
        fn max(self, o: F) -> F {
            F(unsafe { _mm512_max_ps(self.0, o.0) })
        }
        #[inline(always)]
        fn div(self, o: F) -> F {
            F(unsafe { _mm512_div_ps(self.0, o.0) })
        }
        #[inline(always)]
        fn lt(self, o: F) -> M {
            unsafe { _mm512_cmp_ps_mask::<_CMP_LT_OQ>(self.0, o.0) }
        }
        #[inline(always)]
        fn le(self, o: F) -> M {
            unsafe { _mm512_cmp_ps_mask::<_CMP_LE_OQ>(self.0, o.0) }
        }
        #[inline(always)]
        fn ge(self, o: F) -> M {
            unsafe { _mm512_cmp_ps_mask::<_CMP_GE_OQ>(self.0, o.0) }
        }
        #[inline(always)]
        fn gt(self, o: F) -> M {
            unsafe { _mm512_cmp_ps_mask::<_CMP_GT_OQ>(self.0, o.0) }
        }
        /// `m ? t : f` per lane.
        #[inline(always)]
        fn select(m: M, t: F, f: F) -> F {
            F(unsafe { _mm512_mask_blend_ps(m, f.0, t.0) })
        }
        /// Truncated toward zero (valid for |x| < 2^31).
        #[inline(always)]
        fn trunc(self) -> I {
            I(unsafe { _mm512_cvttps_epi32(self.0) })
        }
        /// `x + copysign(0.5, x)` truncated: rounds half away from zero.
        #[inline(always)]
        fn round(self) -> I {
            let half = F::select(self.lt(F::splat(0.0)), F::splat(-0.5), F::splat(0.5));
            (self + half).trunc()
        }
    }

    impl Add for F {
        type Output = F;
        #[inline(always)]
        fn add(self, o: F) -> F {
            F(unsafe { _mm512_add_ps(self.0, o.0) })
        }
    }
    impl Sub for F {
        type Output = F;
        #[inline(always)]
        fn sub(self, o: F) -> F {
            F(unsafe { _mm512_sub_ps(self.0, o.0) })
        }
    }
    impl Mul for F {
        type Output = F;
        #[inline(always)]
        fn mul(self, o: F) -> F {
            F(unsafe { _mm512_mul_ps(self.0, o.0) })
        }
    }
    impl Neg for F {
        type Output = F;
        #[inline(always)]
        fn neg(self) -> F {
            F::splat(0.0) - self
        }
    }

    impl I {
        #[inline(always)]
        fn splat(x: i32) -> I {
            I(unsafe { _mm512_set1_epi32(x) })
        }
        #[inline(always)]
        fn load(a: &[i32; BATCH]) -> I {
            I(unsafe { _mm512_loadu_epi32(a.as_ptr()) })
        }
        #[inline(always)]
        fn store(self, out: &mut [i32; BATCH]) {
            unsafe { _mm512_storeu_epi32(out.as_mut_ptr(), self.0) }
        }
        #[inline(always)]
        fn add(self, o: I) -> I {
            I(unsafe { _mm512_add_epi32(self.0, o.0) })
        }
        #[inline(always)]
        fn sub(self, o: I) -> I {
            I(unsafe { _mm512_sub_epi32(self.0, o.0) })
        }
        #[inline(always)]
        fn mul(self, o: I) -> I {
            I(unsafe { _mm512_mullo_epi32(self.0, o.0) })
        }
        #[inline(always)]
        fn and(self, o: I) -> I {
            I(unsafe { _mm512_and_si512(self.0, o.0) })
        }
        #[inline(always)]
        fn shr(self, n: I) -> I {
            I(unsafe { _mm512_srav_epi32(self.0, n.0) })
        }
        #[inline(always)]
        fn eq(self, o: I) -> M {
            unsafe { _mm512_cmpeq_epi32_mask(self.0, o.0) }
        }
        #[inline(always)]
        fn ne(self, o: I) -> M {
            unsafe { _mm512_cmpneq_epi32_mask(self.0, o.0) }
        }
        #[inline(always)]
        fn lt(self, o: I) -> M {
            unsafe { _mm512_cmplt_epi32_mask(self.0, o.0) }
        }
        #[inline(always)]
        fn gt(self, o: I) -> M {
            unsafe { _mm512_cmpgt_epi32_mask(self.0, o.0) }
        }
        #[inline(always)]
        fn select(m: M, t: I, f: I) -> I {
            I(unsafe { _mm512_mask_blend_epi32(m, f.0, t.0) })
        }
        #[inline(always)]
        fn clamp(self, lo: i32, hi: i32) -> I {
            I(unsafe {
                _mm512_min_epi32(
                    _mm512_max_epi32(self.0, _mm512_set1_epi32(lo)),
                    _mm512_set1_epi32(hi),
                )
            })
        }
        #[inline(always)]
        fn to_f(self) -> F {
            F(unsafe { _mm512_cvtepi32_ps(self.0) })
        }
    }

    type Q = [F; 4];
    type V3 = [F; 3];

    #[inline(always)]
    fn qmul(a: Q, b: Q) -> Q {
        let [ax, ay, az, aw] = a;
        let [bx, by, bz, bw] = b;
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ]
    }

    #[inline(always)]
    fn conj(q: Q) -> Q {
        [-q[0], -q[1], -q[2], q[3]]
    }

    #[inline(always)]
    fn cross(a: V3, b: V3) -> V3 {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    }

    #[inline(always)]
    fn dot3(a: V3, b: V3) -> F {
        a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    }

    #[inline(always)]
    fn add3(a: V3, b: V3) -> V3 {
        [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
    }

    #[inline(always)]
    fn sub3(a: V3, b: V3) -> V3 {
        [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
    }

    #[inline(always)]
    fn mul3(a: V3, b: V3) -> V3 {
        [a[0] * b[0], a[1] * b[1], a[2] * b[2]]
    }

    #[inline(always)]
    fn scale3(a: V3, s: F) -> V3 {
        [a[0] * s, a[1] * s, a[2] * s]
    }

    /// `q` applied to `v` (`v + 2w(u × v) + 2u × (u × v)`).
    #[inline(always)]
    fn qrot(q: Q, v: V3) -> V3 {
        let u = [q[0], q[1], q[2]];
        let two = F::splat(2.0);
        let t = scale3(cross(u, v), two);
        add3(add3(v, scale3(t, q[3])), cross(u, t))
    }

    /// Component `i` (0..4, per lane) of `q`.
    #[inline(always)]
    fn pick(q: Q, i: I) -> F {
        let a = F::select(i.eq(I::splat(1)), q[1], q[0]);
        let b = F::select(i.eq(I::splat(3)), q[3], q[2]);
        F::select(i.gt(I::splat(1)), b, a)
    }

    /// The smallest-three kept indices for dropped index `idx`, in increasing order.
    #[inline(always)]
    fn kept(idx: I) -> [I; 3] {
        let one = I::splat(1);
        let zero = I::splat(0);
        // kept[a] = a + (idx <= a). (Loops rather than `from_fn` and `map` here and below:
        // a std helper has no AVX-512, so the intrinsics would not inline into it.)
        let mut k = [zero; 3];
        for (a, k) in k.iter_mut().enumerate() {
            let a_i = I::splat(a as i32);
            *k = a_i.add(I::select(idx.gt(a_i), zero, one));
        }
        k
    }

    /// `dequantise_rotation` per lane.
    #[inline(always)]
    fn dequantise(idx: I, x: [I; 3]) -> Q {
        let step = F::splat(Layout::rot_step(FINE_BITS));
        let h = F::splat(HALF_RANGE);
        let c = [
            x[0].to_f() * step - h,
            x[1].to_f() * step - h,
            x[2].to_f() * step - h,
        ];
        let w = (F::splat(1.0) - ((c[0] * c[0] + c[1] * c[1]) + c[2] * c[2]))
            .max(F::splat(0.0))
            .sqrt();
        let is = |n: i32| idx.eq(I::splat(n));
        [
            F::select(is(0), w, c[0]),
            F::select(is(0), c[0], F::select(is(1), w, c[1])),
            F::select(idx.lt(I::splat(2)), c[1], F::select(is(2), w, c[2])),
            F::select(is(3), w, c[2]),
        ]
    }

    /// Planes `i..i + 3` of `p`.
    #[inline(always)]
    fn ld3(p: &Planes, i: usize) -> V3 {
        [F::load(&p[i]), F::load(&p[i + 1]), F::load(&p[i + 2])]
    }

    /// Planes `i..i + 4` of `p`.
    #[inline(always)]
    fn ld4(p: &Planes, i: usize) -> Q {
        [
            F::load(&p[i]),
            F::load(&p[i + 1]),
            F::load(&p[i + 2]),
            F::load(&p[i + 3]),
        ]
    }

    #[inline(always)]
    fn splat3(v: [f32; 3]) -> V3 {
        [F::splat(v[0]), F::splat(v[1]), F::splat(v[2])]
    }

    /// Quantises one frame of every `ready` lane into its encoder's scratch; returns the
    /// lanes it finished (the others must be encoded by their own encoder).
    pub(super) fn quantise(
        token: Token,
        layout: &Layout,
        lanes: &mut [&mut Encoder],
        planes: &mut [Planes],
        poses: &[PoseRef<'_>],
        ready: [bool; BATCH],
    ) -> [bool; BATCH] {
        // SAFETY: `token` proves the CPU has AVX-512F.
        unsafe { quantise_avx512(token, layout, lanes, planes, poses, ready) }
    }

    #[target_feature(enable = "avx512f")]
    #[allow(clippy::needless_range_loop)] // lanes and components index parallel arrays
    fn quantise_avx512(
        _token: Token,
        layout: &Layout,
        lanes: &mut [&mut Encoder],
        planes: &mut [Planes],
        poses: &[PoseRef<'_>],
        ready: [bool; BATCH],
    ) -> [bool; BATCH] {
        // Lanes that are not ready (a pose that does not fit, or past the last encoder)
        // compute on a ready lane's pose, whose arrays have the layout's lengths.
        let n = lanes.len();
        assert!((1..=BATCH).contains(&n) && poses.len() == n);
        let Some(first_ready) = ready.iter().position(|&r| r) else {
            return [false; BATCH];
        };
        let src = |l: usize| if ready[l] { l } else { first_ready };
        let mut ok: M = 0;
        for (l, &r) in ready.iter().enumerate() {
            ok |= u16::from(r) << l;
        }
        let limit = F::splat(layout.bound_m * crate::encoder::CHECK_FRACTION);
        let max = (1i32 << FINE_BITS) - 1;
        let inv_step = F::splat(Layout::inv_rot_step(FINE_BITS));
        let h = F::splat(HALF_RANGE);
        let zero = F::splat(0.0);
        let one = F::splat(1.0);
        let diffusion = lanes[0].diffusion;
        let mut buf = [[0f32; BATCH]; 10];
        let mut ibuf = [[0i32; BATCH]; 7];
        for (k, node) in layout.nodes.iter().enumerate() {
            // This node's local transform per lane.
            for l in 0..BATCH {
                let t = if k == 0 {
                    &poses[src(l)].world
                } else {
                    &poses[src(l)].local[k - 1]
                };
                let v = [
                    t.translation.x,
                    t.translation.y,
                    t.translation.z,
                    t.rotation.x,
                    t.rotation.y,
                    t.rotation.z,
                    t.rotation.w,
                    t.scale.x,
                    t.scale.y,
                    t.scale.z,
                ];
                for (b, x) in buf.iter_mut().zip(v) {
                    b[l] = x;
                }
            }
            let lt: V3 = [F::load(&buf[0]), F::load(&buf[1]), F::load(&buf[2])];
            let lr: Q = [
                F::load(&buf[3]),
                F::load(&buf[4]),
                F::load(&buf[5]),
                F::load(&buf[6]),
            ];
            let ls: V3 = [F::load(&buf[7]), F::load(&buf[8]), F::load(&buf[9])];
            // Not finite: the lane's own encoder returns the error.
            let inf = F::splat(f32::INFINITY);
            for v in lt.iter().chain(&lr).chain(&ls) {
                ok &= v.abs().lt(inf);
            }
            let (pr_o, pp_o, ps_o, pr_d, pp_d, ps_d): (Q, V3, V3, Q, V3, V3) =
                if node.parent == NO_PARENT {
                    (
                        [zero, zero, zero, one],
                        [zero; 3],
                        [one; 3],
                        [zero, zero, zero, one],
                        [zero; 3],
                        [one; 3],
                    )
                } else {
                    let p = &planes[node.parent as usize];
                    (
                        ld4(p, 0),
                        ld3(p, 4),
                        ld3(p, 7),
                        ld4(p, 10),
                        ld3(p, 14),
                        ld3(p, 17),
                    )
                };
            let len2 = lr[0] * lr[0] + lr[1] * lr[1] + lr[2] * lr[2] + lr[3] * lr[3];
            let off_unit = (len2 - one).abs().gt(F::splat(1e-5));
            let inv_len = one.div(len2.sqrt());
            let mut rot: Q = lr;
            for c in &mut rot {
                *c = F::select(off_unit, *c * inv_len, *c);
            }
            let orig_rot = qmul(pr_o, rot);
            let orig_pos = add3(pp_o, qrot(pr_o, mul3(ps_o, lt)));
            let orig_scale = mul3(ps_o, ls);
            let d = &node.default;
            let first = lanes[0].map.node_first[k] as usize;
            let mut c = first + if node.channels.rotation { 3 } else { 0 };
            let dec_t: V3 = if node.channels.translation {
                let target = qrot(conj(pr_d), sub3(orig_pos, pp_d));
                let step = F::splat(node.trans_step);
                let mut out = [zero; 3];
                for a in 0..3 {
                    let o = F::splat(d.translation[a]);
                    let x = (target[a].div(ps_d[a]) - o).div(step);
                    ok &= x.abs().le(F::splat(crate::quant::MAX_LINEAR_INDEX as f32));
                    let i = x.round();
                    i.store(&mut ibuf[a]);
                    out[a] = o + i.to_f() * step;
                    for l in 0..n {
                        lanes[l].scratch.x_new[c] = ibuf[a][l];
                    }
                    c += 1;
                }
                out
            } else {
                ok &= near_default(lt, d.translation.to_array());
                splat3(d.translation.to_array())
            };
            let dec_pos = add3(pp_d, qrot(pr_d, mul3(ps_d, dec_t)));
            ok &= near_default(ls, d.scale.to_array());
            let dec_scale = mul3(ps_d, splat3(d.scale.to_array()));
            // A lane whose bound breaks at this node is re-quantised with this rotation
            // sent exactly (the escape), as the scalar encoder's first refinement does;
            // if that is not enough, its own encoder refines the frame.
            let mut force: M = 0;
            let dec_rot = loop {
                let local_rot: Q = if node.channels.rotation {
                    let c = first;
                    let target = qmul(conj(pr_d), orig_rot);
                    for l in 0..BATCH {
                        ibuf[0][l] = i32::from(lanes[src(l)].state.idx[k]);
                        for a in 0..3 {
                            ibuf[1 + a][l] = lanes[src(l)].pred[c + a];
                        }
                    }
                    let prev = I::load(&ibuf[0]);
                    let pred: [I; 3] = [I::load(&ibuf[1]), I::load(&ibuf[2]), I::load(&ibuf[3])];
                    // The dropped component: the largest, kept from the last frame while it is
                    // at least 0.5 and the others fit the grid.
                    let mag = [
                        target[0].abs(),
                        target[1].abs(),
                        target[2].abs(),
                        target[3].abs(),
                    ];
                    let mut idx = I::splat(0);
                    let mut best = mag[0];
                    for i in 1..4 {
                        let m = mag[i].gt(best);
                        idx = I::select(m, I::splat(i as i32), idx);
                        best = F::select(m, mag[i], best);
                    }
                    let mut fits: M = 0xFFFF;
                    for i in 0..4 {
                        fits &= prev.eq(I::splat(i as i32)) | mag[i].le(h);
                    }
                    let keep = pick(mag, prev).ge(F::splat(0.5)) & fits;
                    let idx = I::select(keep, prev, idx);
                    let sign = F::select(pick(target, idx).lt(zero), F::splat(-1.0), one);
                    let kept_i = kept(idx);
                    let mut g = [zero; 3];
                    for a in 0..3 {
                        g[a] = (pick(target, kept_i[a]) * sign + h) * inv_step;
                    }
                    let unit = node.rot_unit as i32;
                    let unit_v = I::splat(unit);
                    let inv_m = F::splat(1.0 / unit as f32);
                    let mut escape = idx.ne(prev) | force;
                    let mut frac = [zero; 3];
                    let mut res = [I::splat(0); 3];
                    let mut x = [I::splat(0); 3];
                    for a in 0..3 {
                        let dd = (g[a] - pred[a].to_f()) * inv_m;
                        let r = dd.round();
                        let xa = pred[a].add(r.mul(unit_v));
                        escape |= xa.lt(I::splat(0))
                            | xa.gt(I::splat(max))
                            | dd.abs().gt(F::splat((1 << 24) as f32));
                        frac[a] = dd;
                        res[a] = r;
                        x[a] = xa;
                    }
                    let (from, to) = lanes[0].kids[k];
                    if to > from && diffusion {
                        let kids = &lanes[0].kid_nodes[from as usize..to as usize];
                        let kids = &kids[..kids.len().min(crate::encoder::MAX_WEIGHED_KIDS)];
                        let mut bones = [[zero; 3]; crate::encoder::MAX_WEIGHED_KIDS];
                        for (b, &ch) in bones.iter_mut().zip(kids) {
                            for l in 0..BATCH {
                                let t = poses[src(l)].local[ch as usize - 1].translation;
                                buf[0][l] = t.x;
                                buf[1][l] = t.y;
                                buf[2][l] = t.z;
                            }
                            let t: V3 = [F::load(&buf[0]), F::load(&buf[1]), F::load(&buf[2])];
                            *b = qrot(orig_rot, mul3(orig_scale, t));
                        }
                        diffuse(
                            &bones[..kids.len()],
                            sub3(dec_pos, orig_pos),
                            orig_rot,
                            pr_d,
                            Rounding {
                                pred,
                                frac,
                                idx,
                                unit,
                                max,
                                live: !escape,
                            },
                            &mut res,
                            &mut x,
                        );
                    }
                    // Escapes: the target itself on the grid.
                    for a in 0..3 {
                        let exact = (g[a] + F::splat(0.5)).trunc().clamp(0, max);
                        x[a] = I::select(escape, exact, x[a]);
                    }
                    idx.store(&mut ibuf[0]);
                    for a in 0..3 {
                        x[a].store(&mut ibuf[1 + a]);
                        res[a].store(&mut ibuf[4 + a]);
                    }
                    for l in 0..n {
                        let sc = &mut lanes[l].scratch;
                        sc.escape[k] = escape >> l & 1 == 1;
                        sc.idx_new[k] = ibuf[0][l] as u8;
                        for a in 0..3 {
                            sc.x_new[c + a] = ibuf[1 + a][l];
                            sc.rot_res[c + a] = ibuf[4 + a][l];
                        }
                    }
                    dequantise(idx, x)
                } else {
                    for l in 0..n {
                        lanes[l].scratch.escape[k] = false;
                    }
                    let dr = d.rotation.to_array();
                    // Sign aligned, every component within half the tolerance (as the
                    // scalar encoder's quick check).
                    let dot = lr[0] * F::splat(dr[0])
                        + lr[1] * F::splat(dr[1])
                        + lr[2] * F::splat(dr[2])
                        + lr[3] * F::splat(dr[3]);
                    let flip = F::select(dot.lt(zero), F::splat(-1.0), one);
                    let tol = F::splat(crate::encoder::UNCODED_TOLERANCE * 0.5);
                    for a in 0..4 {
                        ok &= (lr[a] - F::splat(dr[a]) * flip).abs().le(tol);
                    }
                    ok &= (len2 - one).abs().le(F::splat(1e-6));
                    [
                        F::splat(dr[0]),
                        F::splat(dr[1]),
                        F::splat(dr[2]),
                        F::splat(dr[3]),
                    ]
                };
                let dec_rot = qmul(pr_d, local_rot);
                // The bound, as the scalar encoder checks it: |Δp| + 2·3 cm·|Δq|.
                let dp = sub3(dec_pos, orig_pos);
                let dp = dot3(dp, dp).sqrt();
                let dot = dec_rot[0] * orig_rot[0]
                    + dec_rot[1] * orig_rot[1]
                    + dec_rot[2] * orig_rot[2]
                    + dec_rot[3] * orig_rot[3];
                let flip = F::select(dot.lt(zero), F::splat(-1.0), one);
                let mut dq2 = zero;
                for a in 0..4 {
                    let e = dec_rot[a] - orig_rot[a] * flip;
                    dq2 = dq2 + e * e;
                }
                let broken = (dp + F::splat(2.0 * VIRTUAL_VERTEX_M) * dq2.sqrt()).gt(limit) & ok;
                if broken != 0 && force == 0 && node.channels.rotation {
                    force = broken;
                    continue;
                }
                ok &= !broken;
                for l in 0..n {
                    if force >> l & ok >> l & 1 == 1 {
                        lanes[l].refinements += 1;
                    }
                }
                break dec_rot;
            };
            let p = &mut planes[k];
            for a in 0..4 {
                orig_rot[a].store(&mut p[a]);
                dec_rot[a].store(&mut p[10 + a]);
            }
            for a in 0..3 {
                orig_pos[a].store(&mut p[4 + a]);
                orig_scale[a].store(&mut p[7 + a]);
                dec_pos[a].store(&mut p[14 + a]);
                dec_scale[a].store(&mut p[17 + a]);
            }
            if ok == 0 {
                return [false; BATCH];
            }
        }
        // Morph and physics weights, lane by lane.
        let first = lanes[0].map.morph_first as usize;
        let mut done = [false; BATCH];
        for l in 0..n {
            if ok >> l & 1 == 0 {
                continue;
            }
            let pose = &poses[l];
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
            let sc = &mut lanes[l].scratch;
            let mut fine = true;
            for (i, (w, d, step)) in weights.enumerate() {
                match quantise_linear(w, d, step) {
                    Some(x) if w.is_finite() => sc.x_new[first + i] = x,
                    _ => fine = false,
                }
            }
            done[l] = fine;
        }
        done
    }

    /// Whether each lane's `v` is the layout's `default` for an uncoded channel, within the
    /// scalar encoder's tolerance.
    #[inline(always)]
    fn near_default(v: V3, default: [f32; 3]) -> M {
        let scale = default.iter().fold(1f32, |m, c| m.max(c.abs()));
        let tol = F::splat(crate::encoder::UNCODED_TOLERANCE * scale);
        let mut m: M = 0xFFFF;
        for a in 0..3 {
            m &= (v[a] - F::splat(default[a])).abs().le(tol);
        }
        m
    }

    /// Where a rotation's residuals were rounded, for [`diffuse`].
    struct Rounding {
        pred: [I; 3],
        frac: [F; 3],
        idx: I,
        unit: i32,
        max: i32,
        /// Lanes to diffuse (those not escaping).
        live: M,
    }

    /// The scalar encoder's error diffusion (`choose_rounding`) for 16 lanes: of the eight
    /// roundings of the three residuals, the one leaving the smallest worst error at the
    /// node's virtual vertices and its children's positions; the nearest wins ties. Lanes
    /// at a grid edge or with a tiny dropped component keep the nearest rounding.
    #[inline(always)]
    #[allow(clippy::needless_range_loop)] // components index parallel arrays
    fn diffuse(
        bones: &[V3],
        dp: V3,
        orig_r: Q,
        parent: Q,
        r: Rounding,
        res: &mut [I; 3],
        x: &mut [I; 3],
    ) {
        let unit = I::splat(r.unit);
        let mut floor = [I::splat(0); 3];
        for a in 0..3 {
            let t = r.frac[a].trunc();
            let up = t.to_f().gt(r.frac[a]);
            floor[a] = I::select(up, t.sub(I::splat(1)), t);
        }
        let mut points = [I::splat(0); 3];
        for a in 0..3 {
            points[a] = r.pred[a].add(floor[a].mul(unit));
        }
        // The floor point and each point one unit up from it on the grid.
        let (lo, hi) = (I::splat(0), I::splat(r.max));
        let mut live = r.live;
        for a in 0..3 {
            let up = points[a].add(unit);
            live &= !(points[a].lt(lo) | points[a].gt(hi) | up.gt(hi));
        }
        let q0 = dequantise(r.idx, points);
        let q_idx = pick(q0, r.idx);
        live &= !q_idx.lt(F::splat(1e-3));
        if live == 0 {
            return;
        }
        let oc = conj(orig_r);
        let [px, py, pz, pw] = parent;
        let basis = [
            [pw, pz, -py, -px],
            [-pz, pw, px, -py],
            [py, -px, pw, -pz],
            parent,
        ];
        let cols: [Q; 4] = [
            qmul(basis[0], oc),
            qmul(basis[1], oc),
            qmul(basis[2], oc),
            qmul(basis[3], oc),
        ];
        let mut full = [F::splat(0.0); 4];
        for i in 0..4 {
            for c in 0..4 {
                full[c] = full[c] + cols[i][c] * q0[i];
            }
        }
        let sign = F::select(full[3].lt(F::splat(0.0)), F::splat(-2.0), F::splat(2.0));
        let e0: V3 = [full[0] * sign, full[1] * sign, full[2] * sign];
        let kept_i = kept(r.idx);
        let dc = F::splat(r.unit as f32 * Layout::rot_step(FINE_BITS)) * sign;
        let mut steps = [[F::splat(0.0); 3]; 3];
        for a in 0..3 {
            let ratio = pick(q0, kept_i[a]).div(q_idx);
            for c in 0..3 {
                let col = [cols[0][c], cols[1][c], cols[2][c], cols[3][c]];
                steps[a][c] = (pick(col, kept_i[a]) - pick(col, r.idx) * ratio) * dc;
            }
        }
        let mut turns = [e0; 8];
        for (a, step) in steps.iter().enumerate() {
            let b = 1 << a;
            for m in 0..b {
                turns[m + b] = add3(turns[m], *step);
            }
        }
        let own_p = dot3(dp, dp).sqrt();
        let vv = F::splat(VIRTUAL_VERTEX_M);
        let mut cost = [F::splat(0.0); 8];
        for m in 0..8 {
            let own = own_p + vv * dot3(turns[m], turns[m]).sqrt();
            cost[m] = own * own;
        }
        for b in bones {
            for (w, e) in cost.iter_mut().zip(&turns) {
                let d = add3(dp, cross(*e, *b));
                *w = w.max(dot3(d, d));
            }
        }
        let mut nearest = I::splat(0);
        for a in 0..3 {
            let up = res[a].ne(floor[a]);
            nearest = nearest.add(I::select(up, I::splat(1 << a), I::splat(0)));
        }
        let mut best_cost = cost[0];
        for (m, &c) in cost.iter().enumerate().skip(1) {
            best_cost = F::select(nearest.eq(I::splat(m as i32)), c, best_cost);
        }
        let mut best = nearest;
        for (m, &c) in cost.iter().enumerate() {
            let better = c.lt(best_cost);
            best = I::select(better, I::splat(m as i32), best);
            best_cost = F::select(better, c, best_cost);
        }
        for a in 0..3 {
            let bit = best.shr(I::splat(a as i32)).and(I::splat(1));
            let ra = floor[a].add(bit);
            res[a] = I::select(live, ra, res[a]);
            x[a] = I::select(live, r.pred[a].add(ra.mul(unit)), x[a]);
        }
    }
}
