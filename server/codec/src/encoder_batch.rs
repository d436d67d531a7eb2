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
    /// The crowd profile's per-node lane planes ([`crate::crowd_batch`]).
    crowd: Vec<crate::crowd_batch::Planes>,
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
    // The crowd lanes compose scales; the other profiles' lanes take no scale channel.
    let fits = match layout.profile {
        Profile::Crowd => crate::crowd_batch::fits(&layout),
        Profile::Raw => false,
        _ => !layout.nodes.iter().any(|n| n.channels.scale),
    };
    // Lanes the vector path may take: a delta after an earlier tick, of a pose that fits
    // the layout.
    let mut ready = [false; BATCH];
    for (l, e) in lanes.iter().enumerate() {
        ready[l] =
            fits && e.tick().is_some_and(|last| tick > last) && e.check_pose(&poses[l]).is_ok();
    }
    let mut done = [false; BATCH];
    if layout.profile == Profile::Crowd {
        // The crowd profile: lanes of plain arrays, on every CPU.
        if ready.iter().any(|&r| r) {
            done = crate::crowd_batch::quantise(&layout, lanes, &mut scratch.crowd, poses, ready);
        }
    }
    #[cfg(target_arch = "x86_64")]
    if layout.profile != Profile::Crowd
        && ready.iter().any(|&r| r)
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
    use crate::layout::{HALF_RANGE, Layout, NodeLayout, VIRTUAL_VERTEX_M};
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
    // `F` and `I` are only made inside `quantise_avx512` and its stages (every one
    // `#[target_feature(enable = "avx512f")]`), which run only with a `Token` (the CPU has
    // AVX-512F); their loads and stores go through references to whole 16-element arrays.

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

    /// Which lane's pose each lane computes on: lanes that are not ready (a pose that does
    /// not fit, or past the last encoder) compute on a ready lane's pose, whose arrays have
    /// the layout's lengths.
    #[derive(Clone, Copy)]
    struct Src {
        ready: [bool; BATCH],
        first_ready: usize,
    }

    impl Src {
        #[inline(always)]
        fn of(self, l: usize) -> usize {
            if self.ready[l] { l } else { self.first_ready }
        }
    }

    /// What the stages of [`quantise_avx512`] share: the lanes, their poses and the planes
    /// of the nodes done so far, the lanes still on the vector path, and the frame's
    /// constants.
    struct Batch<'a, 'e, 'p> {
        layout: &'a Layout,
        lanes: &'a mut [&'e mut Encoder],
        planes: &'a mut [Planes],
        poses: &'a [PoseRef<'p>],
        src: Src,
        n: usize,
        /// Lanes still on the vector path.
        ok: M,
        limit: F,
        /// The bound itself.
        bound: F,
        /// The largest coordinate of an original position so far in the frame (the nodes
        /// come parents first, so at least the one-chain encoder's reach of the node).
        reach: F,
        max: i32,
        inv_step: F,
        h: F,
        zero: F,
        one: F,
        diffusion: bool,
        buf: [[f32; BATCH]; 10],
        ibuf: [[i32; BATCH]; 7],
    }

    /// A model-space rotation, position and scale per lane.
    #[derive(Clone, Copy)]
    struct Model {
        rot: Q,
        pos: V3,
        scale: V3,
    }

    /// A node's parent: its original and decoded model-space transforms (the identity for
    /// node 0).
    #[derive(Clone, Copy)]
    struct Parent {
        orig: Model,
        dec: Model,
    }

    /// One node per lane as [`Batch::load`] found it.
    #[derive(Clone, Copy)]
    struct Loaded {
        /// The local translation, rotation (as given) and scale.
        lt: V3,
        lr: Q,
        ls: V3,
        /// `|lr|²`.
        len2: F,
        parent: Parent,
        /// The node's original model-space transform.
        orig: Model,
    }

    /// The stages per node, in the order [`Encoder`]'s `quantise` runs them: load,
    /// translation and scale, rotation (with its error diffusion); then the bound check
    /// and the first refinement (the scalar encoder checks after the whole frame); then the
    /// weights.
    #[target_feature(enable = "avx512f")]
    fn quantise_avx512(
        _token: Token,
        layout: &Layout,
        lanes: &mut [&mut Encoder],
        planes: &mut [Planes],
        poses: &[PoseRef<'_>],
        ready: [bool; BATCH],
    ) -> [bool; BATCH] {
        let n = lanes.len();
        assert!((1..=BATCH).contains(&n) && poses.len() == n);
        let Some(first_ready) = ready.iter().position(|&r| r) else {
            return [false; BATCH];
        };
        let mut ok: M = 0;
        for (l, &r) in ready.iter().enumerate() {
            ok |= u16::from(r) << l;
        }
        let diffusion = lanes[0].diffusion;
        let mut b = Batch {
            layout,
            lanes,
            planes,
            poses,
            src: Src { ready, first_ready },
            n,
            ok,
            limit: F::splat(layout.bound_m * crate::encoder::CHECK_FRACTION),
            bound: F::splat(layout.bound_m),
            reach: F::splat(0.0),
            max: (1i32 << FINE_BITS) - 1,
            inv_step: F::splat(Layout::inv_rot_step(FINE_BITS)),
            h: F::splat(HALF_RANGE),
            zero: F::splat(0.0),
            one: F::splat(1.0),
            diffusion,
            buf: [[0f32; BATCH]; 10],
            ibuf: [[0i32; BATCH]; 7],
        };
        for (k, node) in layout.nodes.iter().enumerate() {
            // Load: the local transform per lane, the parent's planes, the node's original
            // model-space transform.
            let loaded = b.load(k, node);
            // Translation and scale, against the decoded parent (error compensation).
            let (dec_pos, dec_scale) = b.translation_and_scale(k, node, &loaded);
            // Rotation (with its error diffusion), then the bound check and the first
            // refinement: a lane whose bound breaks at this node is re-quantised with this
            // rotation sent exactly (the escape), as the scalar encoder's first refinement
            // does; if that is not enough, its own encoder refines the frame.
            let mut force: M = 0;
            let dec_rot = loop {
                let dec_rot = b.rotation(k, node, &loaded, dec_pos, force);
                let (broken, unsure) = b.exceeds_bound(&loaded, dec_pos, dec_rot);
                if broken != 0 && force == 0 && node.channels.rotation {
                    force = broken;
                    continue;
                }
                // Lanes the f32 check cannot settle leave too: their own encoder checks
                // them in f64.
                b.ok &= !unsure;
                b.refine(force, broken);
                break dec_rot;
            };
            b.store(k, &loaded, dec_rot, dec_pos, dec_scale);
            if b.ok == 0 {
                return [false; BATCH];
            }
        }
        // Weights: morph and physics weights, lane by lane.
        b.weights()
    }

    impl Batch<'_, '_, '_> {
        /// Load: node `k`'s local transform per lane (lanes not finite leave the vector
        /// path: their own encoder returns the error), its parent's planes, and its original
        /// model-space transform (the local rotation normalised).
        #[target_feature(enable = "avx512f")]
        #[inline]
        fn load(&mut self, k: usize, node: &NodeLayout) -> Loaded {
            let one = self.one;
            let (lt, lr, ls) = self.local(k);
            let parent = self.parent(node);
            let Model {
                rot: pr_o,
                pos: pp_o,
                scale: ps_o,
            } = parent.orig;
            let len2 = lr[0] * lr[0] + lr[1] * lr[1] + lr[2] * lr[2] + lr[3] * lr[3];
            let off_unit = (len2 - one).abs().gt(F::splat(1e-5));
            let inv_len = one.div(len2.sqrt());
            let mut rot: Q = lr;
            for c in &mut rot {
                *c = F::select(off_unit, *c * inv_len, *c);
            }
            let orig_rot = qmul(pr_o, rot);
            let orig_pos = add3(pp_o, qrot(pr_o, mul3(ps_o, lt)));
            let own = orig_pos[0]
                .abs()
                .max(orig_pos[1].abs())
                .max(orig_pos[2].abs());
            self.reach = self.reach.max(own);
            let orig_scale = mul3(ps_o, ls);
            Loaded {
                lt,
                lr,
                ls,
                len2,
                parent,
                orig: Model {
                    rot: orig_rot,
                    pos: orig_pos,
                    scale: orig_scale,
                },
            }
        }

        /// Node `k`'s local translation, rotation and scale per lane; lanes where one is
        /// not finite leave the vector path (their own encoder returns the error).
        #[target_feature(enable = "avx512f")]
        #[inline]
        fn local(&mut self, k: usize) -> (V3, Q, V3) {
            let (poses, src) = (self.poses, self.src);
            let buf = &mut self.buf;
            // This node's local transform per lane.
            for l in 0..BATCH {
                let t = if k == 0 {
                    &poses[src.of(l)].world
                } else {
                    &poses[src.of(l)].local[k - 1]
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
                self.ok &= v.abs().lt(inf);
            }
            (lt, lr, ls)
        }

        /// The parent's original and decoded transforms from its planes (the identity for
        /// node 0).
        #[target_feature(enable = "avx512f")]
        #[inline]
        fn parent(&self, node: &NodeLayout) -> Parent {
            let (zero, one) = (self.zero, self.one);
            if node.parent == NO_PARENT {
                Parent {
                    orig: Model {
                        rot: [zero, zero, zero, one],
                        pos: [zero; 3],
                        scale: [one; 3],
                    },
                    dec: Model {
                        rot: [zero, zero, zero, one],
                        pos: [zero; 3],
                        scale: [one; 3],
                    },
                }
            } else {
                let p = &self.planes[node.parent as usize];
                Parent {
                    orig: Model {
                        rot: ld4(p, 0),
                        pos: ld3(p, 4),
                        scale: ld3(p, 7),
                    },
                    dec: Model {
                        rot: ld4(p, 10),
                        pos: ld3(p, 14),
                        scale: ld3(p, 17),
                    },
                }
            }
        }

        /// Translation and scale: a coded translation quantised against the decoded parent
        /// (into the lanes' scratch), an uncoded one and the scale (the vector path takes no
        /// coded scale) checked to be at their defaults. Returns the decoded position and
        /// scale.
        #[target_feature(enable = "avx512f")]
        #[inline]
        #[allow(clippy::needless_range_loop)] // lanes and components index parallel arrays
        fn translation_and_scale(
            &mut self,
            k: usize,
            node: &NodeLayout,
            loaded: &Loaded,
        ) -> (V3, V3) {
            let (zero, n) = (self.zero, self.n);
            let Loaded { lt, ls, .. } = *loaded;
            let Model {
                rot: pr_d,
                pos: pp_d,
                scale: ps_d,
            } = loaded.parent.dec;
            let orig_pos = loaded.orig.pos;
            let d = &node.default;
            let first = self.lanes[0].map.node_first[k] as usize;
            let mut c = first + if node.channels.rotation { 3 } else { 0 };
            let dec_t: V3 = if node.channels.translation {
                let target = qrot(conj(pr_d), sub3(orig_pos, pp_d));
                let step = F::splat(node.trans_step);
                let mut out = [zero; 3];
                for a in 0..3 {
                    let o = F::splat(d.translation[a]);
                    let x = (target[a].div(ps_d[a]) - o).div(step);
                    self.ok &= x.abs().le(F::splat(crate::quant::MAX_LINEAR_INDEX as f32));
                    let i = x.round();
                    i.store(&mut self.ibuf[a]);
                    out[a] = o + i.to_f() * step;
                    for l in 0..n {
                        self.lanes[l].scratch.x_new[c] = self.ibuf[a][l];
                    }
                    c += 1;
                }
                out
            } else {
                self.ok &= near_default(lt, d.translation.to_array());
                splat3(d.translation.to_array())
            };
            let dec_pos = add3(pp_d, qrot(pr_d, mul3(ps_d, dec_t)));
            self.ok &= near_default(ls, d.scale.to_array());
            let dec_scale = mul3(ps_d, splat3(d.scale.to_array()));
            (dec_pos, dec_scale)
        }

        /// Rotation: a coded one quantised ([`Batch::coded_rotation`], the lanes in `force`
        /// sent exactly), an uncoded one checked to be at its default. Returns the decoded
        /// model-space rotation.
        #[target_feature(enable = "avx512f")]
        #[inline]
        fn rotation(
            &mut self,
            k: usize,
            node: &NodeLayout,
            loaded: &Loaded,
            dec_pos: V3,
            force: M,
        ) -> Q {
            let local_rot: Q = if node.channels.rotation {
                self.coded_rotation(k, node, loaded, dec_pos, force)
            } else {
                self.uncoded_rotation(k, node, loaded)
            };
            qmul(loaded.parent.dec.rot, local_rot)
        }

        /// A coded rotation against the decoded parent: the smallest-three index and grid
        /// position ([`Batch::grid_position`]), then DPCM on the fine grid (the residual
        /// against the prediction in the joint's units, its rounding chosen by
        /// [`Batch::diffuse`]) or an escape (the grid position itself: a new index, a lane
        /// in `force`, a residual off the grid); into the lanes' scratch. Returns the
        /// decoded local rotation.
        #[target_feature(enable = "avx512f")]
        #[inline]
        #[allow(clippy::needless_range_loop)] // lanes and components index parallel arrays
        fn coded_rotation(
            &mut self,
            k: usize,
            node: &NodeLayout,
            loaded: &Loaded,
            dec_pos: V3,
            force: M,
        ) -> Q {
            let (src, zero, n, max) = (self.src, self.zero, self.n, self.max);
            let pr_d = loaded.parent.dec.rot;
            let orig_rot = loaded.orig.rot;
            let first = self.lanes[0].map.node_first[k] as usize;
            let c = first;
            let target = qmul(conj(pr_d), orig_rot);
            let (lanes, ibuf) = (&mut *self.lanes, &mut self.ibuf);
            for l in 0..BATCH {
                ibuf[0][l] = i32::from(lanes[src.of(l)].state.idx[k]);
                for a in 0..3 {
                    ibuf[1 + a][l] = lanes[src.of(l)].pred[c + a];
                }
            }
            let prev = I::load(&ibuf[0]);
            let pred: [I; 3] = [I::load(&ibuf[1]), I::load(&ibuf[2]), I::load(&ibuf[3])];
            let (idx, g) = self.grid_position(target, prev);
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
            let rounding = Rounding {
                pred,
                frac,
                idx,
                unit,
                max,
                live: !escape,
            };
            self.diffuse(k, loaded, dec_pos, rounding, &mut res, &mut x);
            // Escapes: the target itself on the grid.
            for a in 0..3 {
                let exact = (g[a] + F::splat(0.5)).trunc().clamp(0, max);
                x[a] = I::select(escape, exact, x[a]);
            }
            let (lanes, ibuf) = (&mut *self.lanes, &mut self.ibuf);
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
        }

        /// The smallest-three index of `target` per lane and its three kept components'
        /// positions on the fine grid. The dropped component is the largest, kept from the
        /// last frame (`prev`) while it is at least 0.5 and the others fit the grid.
        #[target_feature(enable = "avx512f")]
        #[inline]
        #[allow(clippy::needless_range_loop)] // components index parallel arrays
        fn grid_position(&self, target: Q, prev: I) -> (I, [F; 3]) {
            let (h, inv_step, zero, one) = (self.h, self.inv_step, self.zero, self.one);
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
            (idx, g)
        }

        /// Error diffusion of node `k`'s rotation where it has children and diffusion is
        /// on: their bones ([`Batch::child_bones`]), then [`choose_rounding`] on the live
        /// lanes of `r`.
        #[target_feature(enable = "avx512f")]
        #[inline]
        fn diffuse(
            &mut self,
            k: usize,
            loaded: &Loaded,
            dec_pos: V3,
            r: Rounding,
            res: &mut [I; 3],
            x: &mut [I; 3],
        ) {
            let (from, to) = self.lanes[0].kids[k];
            if to > from && self.diffusion {
                let Model {
                    rot: orig_rot,
                    pos: orig_pos,
                    scale: orig_scale,
                } = loaded.orig;
                let (bones, count) = self.child_bones(from, to, orig_rot, orig_scale);
                choose_rounding(
                    &bones[..count],
                    sub3(dec_pos, orig_pos),
                    orig_rot,
                    loaded.parent.dec.rot,
                    r,
                    res,
                    x,
                );
            }
        }

        /// The bones in model space of the children `from..to` of `kid_nodes` (the first
        /// [`crate::encoder::MAX_WEIGHED_KIDS`], their count second), per lane.
        #[target_feature(enable = "avx512f")]
        #[inline]
        fn child_bones(
            &mut self,
            from: u32,
            to: u32,
            orig_rot: Q,
            orig_scale: V3,
        ) -> ([V3; crate::encoder::MAX_WEIGHED_KIDS], usize) {
            let (poses, src, zero) = (self.poses, self.src, self.zero);
            let buf = &mut self.buf;
            let kids = &self.lanes[0].kid_nodes[from as usize..to as usize];
            let kids = &kids[..kids.len().min(crate::encoder::MAX_WEIGHED_KIDS)];
            let mut bones = [[zero; 3]; crate::encoder::MAX_WEIGHED_KIDS];
            for (b, &ch) in bones.iter_mut().zip(kids) {
                for l in 0..BATCH {
                    let t = poses[src.of(l)].local[ch as usize - 1].translation;
                    buf[0][l] = t.x;
                    buf[1][l] = t.y;
                    buf[2][l] = t.z;
                }
                let t: V3 = [F::load(&buf[0]), F::load(&buf[1]), F::load(&buf[2])];
                *b = qrot(orig_rot, mul3(orig_scale, t));
            }
            (bones, kids.len())
        }

        /// An uncoded rotation: each lane's local rotation checked to be the default
        /// (lanes that are not leave the vector path), which it returns.
        #[target_feature(enable = "avx512f")]
        #[inline]
        fn uncoded_rotation(&mut self, k: usize, node: &NodeLayout, loaded: &Loaded) -> Q {
            let (zero, one, n) = (self.zero, self.one, self.n);
            let Loaded { lr, len2, .. } = *loaded;
            let d = &node.default;
            for l in 0..n {
                self.lanes[l].scratch.escape[k] = false;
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
                self.ok &= (lr[a] - F::splat(dr[a]) * flip).abs().le(tol);
            }
            self.ok &= (len2 - one).abs().le(F::splat(1e-6));
            [
                F::splat(dr[0]),
                F::splat(dr[1]),
                F::splat(dr[2]),
                F::splat(dr[3]),
            ]
        }

        /// The bound check, as the scalar encoder's: the lanes still on the vector path
        /// whose `|Δp| + 2·3 cm·|Δq|` passes the checked bound, and those where the check's
        /// f32 rounding (the reach times [`crate::encoder::F32_ROUNDING_PER_M`]) could
        /// carry it past the bound.
        #[target_feature(enable = "avx512f")]
        #[inline]
        fn exceeds_bound(&self, loaded: &Loaded, dec_pos: V3, dec_rot: Q) -> (M, M) {
            let (zero, one, limit, ok) = (self.zero, self.one, self.limit, self.ok);
            let Model {
                rot: orig_rot,
                pos: orig_pos,
                ..
            } = loaded.orig;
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
            let e = dp + F::splat(2.0 * VIRTUAL_VERTEX_M) * dq2.sqrt();
            let rounding = self.reach * F::splat(crate::encoder::F32_ROUNDING_PER_M);
            (e.gt(limit) & ok, (e + rounding).gt(self.bound) & ok)
        }

        /// The first refinement settled: lanes still `broken` leave the vector path, and
        /// each lane that stays after its rotation was sent exactly (`force`) counts a
        /// refinement.
        #[target_feature(enable = "avx512f")]
        #[inline]
        fn refine(&mut self, force: M, broken: M) {
            self.ok &= !broken;
            for l in 0..self.n {
                if force >> l & self.ok >> l & 1 == 1 {
                    self.lanes[l].refinements += 1;
                }
            }
        }

        /// Node `k`'s original and decoded transforms into its planes, for its children.
        #[target_feature(enable = "avx512f")]
        #[inline]
        fn store(&mut self, k: usize, loaded: &Loaded, dec_rot: Q, dec_pos: V3, dec_scale: V3) {
            let Model {
                rot: orig_rot,
                pos: orig_pos,
                scale: orig_scale,
            } = loaded.orig;
            let p = &mut self.planes[k];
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
        }

        /// Weights: each lane still on the vector path gets its morph and physics weights
        /// on their linear grids; returns the lanes done (those whose weights all fit).
        #[target_feature(enable = "avx512f")]
        #[inline]
        fn weights(&mut self) -> [bool; BATCH] {
            let (layout, poses, ok) = (self.layout, self.poses, self.ok);
            let lanes = &mut *self.lanes;
            let first = lanes[0].map.morph_first as usize;
            let mut done = [false; BATCH];
            for l in 0..self.n {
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

    /// Where a rotation's residuals were rounded, for [`choose_rounding`].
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
    /// at a grid edge or with a tiny dropped component keep the nearest rounding. The
    /// stages are the scalar one's: the floor point, the turns of the eight roundings,
    /// their costs, the best.
    #[inline(always)]
    #[allow(clippy::needless_range_loop)] // components index parallel arrays
    fn choose_rounding(
        bones: &[V3],
        dp: V3,
        orig_r: Q,
        parent: Q,
        r: Rounding,
        res: &mut [I; 3],
        x: &mut [I; 3],
    ) {
        let unit = I::splat(r.unit);
        let FloorPoint {
            floor,
            q0,
            q_idx,
            live,
        } = floor_point(&r, unit);
        if live == 0 {
            return;
        }
        let turns = rounding_turns(&r, orig_r, parent, q0, q_idx);
        let cost = rounding_costs(dp, &turns, bones);
        let mut nearest = I::splat(0);
        for a in 0..3 {
            let up = res[a].ne(floor[a]);
            nearest = nearest.add(I::select(up, I::splat(1 << a), I::splat(0)));
        }
        let best = best_rounding(&cost, nearest);
        for a in 0..3 {
            let bit = best.shr(I::splat(a as i32)).and(I::splat(1));
            let ra = floor[a].add(bit);
            res[a] = I::select(live, ra, res[a]);
            x[a] = I::select(live, r.pred[a].add(ra.mul(unit)), x[a]);
        }
    }

    /// The floor point of [`floor_point`]: every residual rounded down, the decoded
    /// rotation there and its dropped component, and the lanes still to diffuse.
    struct FloorPoint {
        floor: [I; 3],
        q0: Q,
        q_idx: F,
        live: M,
    }

    /// The floor point per lane; lanes where that point or one a unit up from it on any
    /// component is off the grid, or whose dropped component is too small to divide by,
    /// leave `live`.
    #[inline(always)]
    #[allow(clippy::needless_range_loop)] // components index parallel arrays
    fn floor_point(r: &Rounding, unit: I) -> FloorPoint {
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
        FloorPoint {
            floor,
            q0,
            q_idx,
            live,
        }
    }

    /// The turns: each rounding's orientation error as a rotation vector (bit a of the
    /// index: residual a rounded up), exact at the floor point `q0` and by superposition of
    /// one unit per component elsewhere, as the scalar encoder's `rounding_turns`.
    #[inline(always)]
    #[allow(clippy::needless_range_loop)] // components index parallel arrays
    fn rounding_turns(r: &Rounding, orig_r: Q, parent: Q, q0: Q, q_idx: F) -> [V3; 8] {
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
        turns
    }

    /// The costs: each rounding's squared worst error at the node's own virtual vertices
    /// and at each child (`dp` plus the turn of its bone).
    #[inline(always)]
    #[allow(clippy::needless_range_loop)] // roundings index parallel arrays
    fn rounding_costs(dp: V3, turns: &[V3; 8], bones: &[V3]) -> [F; 8] {
        let own_p = dot3(dp, dp).sqrt();
        let vv = F::splat(VIRTUAL_VERTEX_M);
        let mut cost = [F::splat(0.0); 8];
        for m in 0..8 {
            let own = own_p + vv * dot3(turns[m], turns[m]).sqrt();
            cost[m] = own * own;
        }
        for b in bones {
            for (w, e) in cost.iter_mut().zip(turns) {
                let d = add3(dp, cross(*e, *b));
                *w = w.max(dot3(d, d));
            }
        }
        cost
    }

    /// The best: per lane the rounding of the smallest cost, `nearest` on ties.
    #[inline(always)]
    fn best_rounding(cost: &[F; 8], nearest: I) -> I {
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
        best
    }
}
