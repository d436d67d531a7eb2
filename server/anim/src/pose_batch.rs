//! Many characters at once: sampling, blending, forward kinematics and skinning palettes
//! with one character per vector lane, for crowds of characters that share a skeleton and a
//! set of clips (each character at its own times, with its own weights and key cursors).
//!
//! The plane path ([`crate::pose_soa`], [`crate::sample_blend`], [`crate::model_soa`]) puts
//! a character's joints in the lanes, so forward kinematics multiplies one joint's matrix by
//! its parent's at a time with broadcasts, and the blend normalises eight joints per square
//! root. Here the lanes are [`BATCH`] characters: every step of every stage is the same
//! operation for all lanes, so FK and the palette are plain lane arithmetic (no broadcasts, no
//! shuffles), and sampling reads each character's keys with gathers (AVX-512 where the CPU
//! has it: a batch is one 512-bit register per plane; rotations come from a joint-major copy
//! of the keys, two components per 64-bit gather element). CPUs without AVX-512 run the same
//! lane loops on arrays (an AVX2 copy and a portable one): correct, but slower than one
//! character at a time (each lane's keys are read one load at a time; the Fox crowd's
//! single-clip tick takes about twice as long), so callers batch where
//! [`batch_is_vectorised`] holds.
//!
//! Every lane computes exactly what the one-character jobs compute for that character:
//! [`sample_blend_batch`] what [`crate::sample_blend_soa`] writes, [`local_to_model_batch`]
//! what [`crate::local_to_model_soa`] writes and [`skinning_palette_batch`] what
//! [`crate::skinning_palette_mat4`] writes, bit for bit (the same IEEE operations in the same
//! order, no fused multiply-add; tested), so a character gives the same pose whether it is
//! simulated alone or in a batch.
//!
//! [`sample_clip_batch`] (`pose_batch/sampling.rs`) samples one clip with no blending, lane
//! for lane what [`crate::sample_clip`] writes: the simulation's Evaluate stage batches its
//! characters that play a single clip on their base layer through it.
//!
//! Layout: a [`PoseBatch`] holds, per joint, the ten planes of its transform (translation x,
//! y, z, rotation x, y, z, w, scale x, y, z), each [`BATCH`] floats (one per character). A
//! [`MatrixBatch`] holds, per matrix, the twelve planes of a 3×4 affine matrix in column
//! order (basis x, y, z, then translation; the last row is `0 0 0 1`).

// Lane loops index several parallel arrays by lane on purpose: that is what vectorises.
#![allow(clippy::needless_range_loop)]

mod sampling;

pub use sampling::sample_clip_batch;

use glam::{Affine3A, Mat4, Quat, Vec3, Vec4};

use crate::blending::{BLEND_THRESHOLD, usable_weight};
use crate::clip::slerp_weights;
use crate::dense_keys::DenseKeys;
use crate::error::check;
use crate::pose_soa::{PLANES, QX, SX, TX};
use crate::sampling::{joint_keys, shared_span, validate_tracks};
use crate::{
    AnimError, Clip, ClipLayer, NO_PARENT, PoseSoa, SampleBlendScratch, SamplingCursor, Skeleton,
    Skin, Transform, sample_blend_soa,
};

/// Characters per batch (vector lanes): sixteen `f32`, one AVX-512 register per plane.
pub const BATCH: usize = 16;

/// Clips [`sample_blend_batch`] blends per character.
pub const MAX_BATCH_LAYERS: usize = 8;

/// One plane: a value per character.
type Lanes = [f32; BATCH];

/// Planes per matrix of a [`MatrixBatch`].
const MATRIX_PLANES: usize = 12;

/// The local poses of [`BATCH`] characters of one skeleton, one character per lane (see the
/// module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct PoseBatch {
    joints: usize,
    planes: Box<[Lanes]>,
}

impl PoseBatch {
    /// Identity transforms for `joints` joints in every lane. Allocates once.
    pub fn new(joints: usize) -> Self {
        let mut planes = vec![[0.0; BATCH]; joints * PLANES].into_boxed_slice();
        for j in 0..joints {
            for p in [QX + 3, SX, SX + 1, SX + 2] {
                planes[j * PLANES + p] = [1.0; BATCH];
            }
        }
        Self { joints, planes }
    }

    /// Joints per character.
    pub fn joint_count(&self) -> usize {
        self.joints
    }

    /// Joint `joint`'s transform in lane `lane`.
    ///
    /// # Panics
    /// When `lane` is not below [`BATCH`] or `joint` not below [`PoseBatch::joint_count`].
    pub fn get(&self, lane: usize, joint: usize) -> Transform {
        assert!(joint < self.joints, "joint {joint} of {}", self.joints);
        let v = |p: usize| self.planes[joint * PLANES + p][lane];
        Transform {
            translation: Vec3::new(v(TX), v(TX + 1), v(TX + 2)),
            rotation: Quat::from_xyzw(v(QX), v(QX + 1), v(QX + 2), v(QX + 3)),
            scale: Vec3::new(v(SX), v(SX + 1), v(SX + 2)),
        }
    }

    /// Sets joint `joint`'s transform in lane `lane`.
    ///
    /// # Panics
    /// When `lane` is not below [`BATCH`] or `joint` not below [`PoseBatch::joint_count`].
    pub fn set(&mut self, lane: usize, joint: usize, t: &Transform) {
        assert!(joint < self.joints, "joint {joint} of {}", self.joints);
        let (q, s, tr) = (t.rotation, t.scale, t.translation);
        let vals = [tr.x, tr.y, tr.z, q.x, q.y, q.z, q.w, s.x, s.y, s.z];
        for (p, v) in vals.into_iter().enumerate() {
            self.planes[joint * PLANES + p][lane] = v;
        }
    }
}

/// 3×4 affine matrices (model-space joints or skinning matrices) of [`BATCH`] characters,
/// one character per lane (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct MatrixBatch {
    count: usize,
    planes: Box<[Lanes]>,
}

impl MatrixBatch {
    /// `count` identity matrices in every lane. Allocates once.
    pub fn new(count: usize) -> Self {
        let mut planes = vec![[0.0; BATCH]; count * MATRIX_PLANES].into_boxed_slice();
        for m in 0..count {
            for p in [0, 4, 8] {
                planes[m * MATRIX_PLANES + p] = [1.0; BATCH];
            }
        }
        Self { count, planes }
    }

    /// Matrices per character.
    pub fn len(&self) -> usize {
        self.count
    }

    /// Whether the batch holds no matrices.
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// Matrix `index` of lane `lane` as a 4×4 matrix with last row `0 0 0 1` (what the
    /// one-character jobs write into their `Mat4` slices).
    ///
    /// # Panics
    /// When `lane` is not below [`BATCH`] or `index` not below [`MatrixBatch::len`].
    pub fn get(&self, lane: usize, index: usize) -> Mat4 {
        assert!(index < self.count, "matrix {index} of {}", self.count);
        let v = |p: usize| self.planes[index * MATRIX_PLANES + p][lane];
        Mat4::from_cols(
            Vec4::new(v(0), v(1), v(2), 0.0),
            Vec4::new(v(3), v(4), v(5), 0.0),
            Vec4::new(v(6), v(7), v(8), 0.0),
            Vec4::new(v(9), v(10), v(11), 1.0),
        )
    }

    /// Lane `lane`'s matrices into `out`, as [`MatrixBatch::get`] gives them.
    ///
    /// # Errors
    /// [`AnimError::LengthMismatch`] when `out` does not have [`MatrixBatch::len`] entries.
    pub fn write_lane(&self, lane: usize, out: &mut [Mat4]) -> Result<(), AnimError> {
        check("matrix output", self.count, out.len())?;
        for (i, o) in out.iter_mut().enumerate() {
            *o = self.get(lane, i);
        }
        Ok(())
    }
}

/// One clip of [`sample_blend_batch`], with each character's time and weight.
#[derive(Debug, Clone, Copy)]
pub struct BatchLayer<'a> {
    /// The clip (the same for every character of the batch).
    pub clip: &'a Clip,
    /// Per character: where in the clip, in seconds (clamped to it).
    pub time: [f32; BATCH],
    /// Per character: its blend weight (not positive or not finite: the clip is left out
    /// for that character).
    pub weight: [f32; BATCH],
}

impl<'a> BatchLayer<'a> {
    /// The layer as character `lane` plays it (what [`crate::sample_blend_soa`] takes for
    /// that character alone).
    ///
    /// # Panics
    /// When `lane` is not below [`BATCH`].
    pub fn lane(&self, lane: usize) -> ClipLayer<'a> {
        ClipLayer {
            clip: self.clip,
            time: self.time[lane],
            weight: self.weight[lane],
        }
    }
}

/// Buffers [`sample_blend_batch`] needs when a clip cannot go through the batched pass
/// (clips without a shared linear key grid): it then samples each character alone. Allocate
/// once per worker.
#[derive(Debug, Clone, Default)]
pub struct BatchScratch {
    single: SampleBlendScratch,
    pose: PoseSoa,
}

impl BatchScratch {
    /// Scratch for skeletons of `joints` joints (it grows on first use if needed).
    pub fn new(joints: usize) -> Self {
        Self {
            single: SampleBlendScratch::new(joints),
            pose: PoseSoa::new(joints),
        }
    }
}

/// Samples every layer's clip for each of the [`BATCH`] characters and blends them by the
/// character's weights into its lane of `out`: lane `l` is what [`crate::sample_blend_soa`]
/// writes for the layers at `time[l]` with `weight[l]`, bit for bit. `cursors[l *
/// layers.len() + i]` is character `l`'s key cursor for layer `i`. Does not allocate once
/// `scratch` fits the skeleton.
///
/// # Errors
/// [`AnimError::TooManyLayers`] for more than [`MAX_BATCH_LAYERS`] layers,
/// [`AnimError::LengthMismatch`] when `rest`, `out`, the cursors or a cursor do not fit,
/// [`AnimError::IndexOutOfRange`] when a clip was built for a larger skeleton. `out` is
/// unchanged then.
pub fn sample_blend_batch(
    skeleton: &Skeleton,
    layers: &[BatchLayer],
    cursors: &mut [SamplingCursor],
    rest: &PoseSoa,
    scratch: &mut BatchScratch,
    out: &mut PoseBatch,
) -> Result<(), AnimError> {
    let n = skeleton.joint_count();
    if layers.len() > MAX_BATCH_LAYERS {
        return Err(AnimError::TooManyLayers {
            count: layers.len(),
            max: MAX_BATCH_LAYERS,
        });
    }
    check("rest pose planes", n, rest.joint_count())?;
    check("output pose batch", n, out.joint_count())?;
    check("sampling cursors", layers.len() * BATCH, cursors.len())?;
    for (i, cursor) in cursors.iter().enumerate() {
        validate_tracks(layers[i % layers.len()].clip, skeleton, cursor)?;
    }
    let w = rest.width();
    let mut prepared = [Prepared::EMPTY; MAX_BATCH_LAYERS];
    let mut single_pass = true;
    for (i, layer) in layers.iter().enumerate() {
        let Some(keys) = layer.clip.dense.as_ref().filter(|d| d.width() == w) else {
            single_pass = false;
            break;
        };
        let p = &mut prepared[i];
        p.keys = Some(keys);
        let mut rows = [0usize; BATCH];
        for l in 0..BATCH {
            let weight = usable_weight(layer.weight[l]);
            if weight == 0.0 {
                continue;
            }
            let time = if layer.time[l].is_finite() {
                layer.time[l]
            } else {
                0.0
            };
            let cursor = &mut cursors[l * layers.len() + i];
            let Some(span) = shared_span(layer.clip, time, joint_keys(layer.clip, cursor)) else {
                single_pass = false;
                break;
            };
            rows[l] = span.k;
            p.s[l] = span.s;
            p.weight[l] = weight;
            p.included[l] = true;
        }
        p.rows = KeyRows::new(keys, rows);
    }
    if !single_pass {
        return sample_each(skeleton, layers, cursors, rest, scratch, out);
    }
    let prepared = &prepared[..layers.len()];
    #[cfg(target_arch = "x86_64")]
    {
        if let Some(v) = Avx512::detect() {
            // SAFETY: `sample_avx512` only needs the CPU to support AVX-512F, which an
            // `Avx512` proves (it is only made after checking).
            #[allow(unsafe_code)]
            unsafe {
                sample_avx512(v, prepared, rest.data(), w, n, &mut out.planes)
            };
            return Ok(());
        }
        if avx2() {
            // SAFETY: `sample_avx2` only needs the CPU to support AVX2, checked on this line.
            #[allow(unsafe_code)]
            unsafe {
                sample_avx2(prepared, rest.data(), w, n, &mut out.planes)
            };
            return Ok(());
        }
    }
    sample_planes(Portable, prepared, rest.data(), w, n, &mut out.planes);
    Ok(())
}

/// The fallback of [`sample_blend_batch`]: each character through [`sample_blend_soa`].
fn sample_each(
    skeleton: &Skeleton,
    layers: &[BatchLayer],
    cursors: &mut [SamplingCursor],
    rest: &PoseSoa,
    scratch: &mut BatchScratch,
    out: &mut PoseBatch,
) -> Result<(), AnimError> {
    let n = skeleton.joint_count();
    if scratch.pose.joint_count() != n {
        *scratch = BatchScratch::new(n);
    }
    for l in 0..BATCH {
        let one: [ClipLayer; MAX_BATCH_LAYERS] =
            std::array::from_fn(|i| layers[i.min(layers.len() - 1)].lane(l));
        let lane_cursors = &mut cursors[l * layers.len()..(l + 1) * layers.len()];
        sample_blend_soa(
            skeleton,
            &one[..layers.len()],
            lane_cursors,
            rest,
            &mut scratch.single,
            &mut scratch.pose,
        )?;
        for j in 0..n {
            out.set(l, j, &scratch.pose.get(j));
        }
    }
    Ok(())
}

/// Each lane's key `k` and `k + 1` in a clip's dense keys, as float offsets (`k + 1` is `k`
/// where `k` is the last key: the fraction is 0 there and the second key is not used).
///
/// `qa`, `qb` and `qstride` are the same for [`DenseKeys::quats`].
///
/// Invariant (checked when built): every row plus its stride is within the keys' data, so
/// any offset inside a key read from any row is in bounds.
#[derive(Debug, Clone, Copy)]
struct KeyRows {
    a: [i32; BATCH],
    b: [i32; BATCH],
    stride: usize,
    qa: [i32; BATCH],
    qb: [i32; BATCH],
    qstride: usize,
}

impl KeyRows {
    const EMPTY: Self = Self {
        a: [0; BATCH],
        b: [0; BATCH],
        stride: 0,
        qa: [0; BATCH],
        qb: [0; BATCH],
        qstride: 0,
    };

    fn new(keys: &DenseKeys, k: [usize; BATCH]) -> Self {
        let stride = keys.stride();
        let count = keys.data().len() / stride;
        let row = |k: usize| {
            assert!(k < count, "key {k} of {count}");
            // The data holds at most `MAX_DENSE_FLOATS` (2^24) floats.
            i32::try_from(k * stride).expect("dense keys fit i32 offsets")
        };
        let qstride = keys.quats().len() / count;
        let qrow = |k: usize| i32::try_from(k * qstride).expect("dense keys fit i32 offsets");
        let next = k.map(|k| (k + 1).min(count - 1));
        Self {
            a: k.map(row),
            b: next.map(row),
            stride,
            qa: k.map(qrow),
            qb: next.map(qrow),
            qstride,
        }
    }
}

/// One layer of the batched pass: its dense keys, each lane's key rows, fraction and weight,
/// and whether the lane takes the layer at all.
#[derive(Debug, Clone, Copy)]
struct Prepared<'a> {
    keys: Option<&'a DenseKeys>,
    rows: KeyRows,
    s: Lanes,
    weight: Lanes,
    included: [bool; BATCH],
}

impl Prepared<'_> {
    const EMPTY: Self = Self {
        keys: None,
        rows: KeyRows::EMPTY,
        s: [0.0; BATCH],
        weight: [0.0; BATCH],
        included: [false; BATCH],
    };
}

/// [`BATCH`] lanes of `f32` arithmetic, each operation exactly the IEEE operation of the
/// scalar code (no fused multiply-add), and lane masks.
trait Simd: Copy {
    /// A float per lane.
    type V: Copy;
    /// A flag per lane.
    type M: Copy;
    fn splat(self, x: f32) -> Self::V;
    fn load(self, a: &Lanes) -> Self::V;
    fn store(self, v: Self::V, out: &mut Lanes);
    fn add(self, a: Self::V, b: Self::V) -> Self::V;
    fn sub(self, a: Self::V, b: Self::V) -> Self::V;
    fn mul(self, a: Self::V, b: Self::V) -> Self::V;
    fn div(self, a: Self::V, b: Self::V) -> Self::V;
    fn sqrt(self, a: Self::V) -> Self::V;
    /// `a < b` (false where either is NaN).
    fn lt(self, a: Self::V, b: Self::V) -> Self::M;
    /// `a == b` (false where either is NaN).
    fn eq(self, a: Self::V, b: Self::V) -> Self::M;
    fn and(self, a: Self::M, b: Self::M) -> Self::M;
    fn or(self, a: Self::M, b: Self::M) -> Self::M;
    fn and_not(self, a: Self::M, b: Self::M) -> Self::M;
    /// `m ? a : b` per lane.
    fn select(self, m: Self::M, a: Self::V, b: Self::V) -> Self::V;
    /// Whether any lane of the mask holds.
    fn any(self, m: Self::M) -> bool;
    fn mask(self, b: &[bool; BATCH]) -> Self::M;
    fn unmask(self, m: Self::M) -> [bool; BATCH];
    /// `data[rows[l] + offset]` per lane (`rows` from [`KeyRows`], `offset < stride`).
    fn gather(self, data: &[f32], rows: &[i32; BATCH], stride: usize, offset: usize) -> Self::V;
    /// The four floats at `data[rows[l] + offset..]` per lane, as four vectors (`rows` from
    /// [`KeyRows`], `offset + 4 <= stride`).
    fn gather4(
        self,
        data: &[f32],
        rows: &[i32; BATCH],
        stride: usize,
        offset: usize,
    ) -> [Self::V; 4];
}

/// Plain arrays, on any CPU (compiled once more with AVX2 enabled, see
/// [`sample_blend_batch`]).
#[derive(Debug, Clone, Copy)]
struct Portable;

impl Simd for Portable {
    type V = Lanes;
    type M = [bool; BATCH];
    #[inline(always)]
    fn splat(self, x: f32) -> Lanes {
        [x; BATCH]
    }
    #[inline(always)]
    fn load(self, a: &Lanes) -> Lanes {
        *a
    }
    #[inline(always)]
    fn store(self, v: Lanes, out: &mut Lanes) {
        *out = v;
    }
    #[inline(always)]
    fn add(self, a: Lanes, b: Lanes) -> Lanes {
        std::array::from_fn(|l| a[l] + b[l])
    }
    #[inline(always)]
    fn sub(self, a: Lanes, b: Lanes) -> Lanes {
        std::array::from_fn(|l| a[l] - b[l])
    }
    #[inline(always)]
    fn mul(self, a: Lanes, b: Lanes) -> Lanes {
        std::array::from_fn(|l| a[l] * b[l])
    }
    #[inline(always)]
    fn div(self, a: Lanes, b: Lanes) -> Lanes {
        std::array::from_fn(|l| a[l] / b[l])
    }
    #[inline(always)]
    fn sqrt(self, a: Lanes) -> Lanes {
        std::array::from_fn(|l| a[l].sqrt())
    }
    #[inline(always)]
    fn lt(self, a: Lanes, b: Lanes) -> [bool; BATCH] {
        std::array::from_fn(|l| a[l] < b[l])
    }
    #[inline(always)]
    fn eq(self, a: Lanes, b: Lanes) -> [bool; BATCH] {
        std::array::from_fn(|l| a[l] == b[l])
    }
    #[inline(always)]
    fn and(self, a: [bool; BATCH], b: [bool; BATCH]) -> [bool; BATCH] {
        std::array::from_fn(|l| a[l] & b[l])
    }
    #[inline(always)]
    fn or(self, a: [bool; BATCH], b: [bool; BATCH]) -> [bool; BATCH] {
        std::array::from_fn(|l| a[l] | b[l])
    }
    #[inline(always)]
    fn and_not(self, a: [bool; BATCH], b: [bool; BATCH]) -> [bool; BATCH] {
        std::array::from_fn(|l| a[l] & !b[l])
    }
    #[inline(always)]
    fn select(self, m: [bool; BATCH], a: Lanes, b: Lanes) -> Lanes {
        std::array::from_fn(|l| if m[l] { a[l] } else { b[l] })
    }
    #[inline(always)]
    fn any(self, m: [bool; BATCH]) -> bool {
        m.iter().any(|&x| x)
    }
    #[inline(always)]
    fn mask(self, b: &[bool; BATCH]) -> [bool; BATCH] {
        *b
    }
    #[inline(always)]
    fn unmask(self, m: [bool; BATCH]) -> [bool; BATCH] {
        m
    }
    #[inline(always)]
    fn gather(self, data: &[f32], rows: &[i32; BATCH], _stride: usize, offset: usize) -> Lanes {
        std::array::from_fn(|l| data[rows[l] as usize + offset])
    }
    #[inline(always)]
    fn gather4(
        self,
        data: &[f32],
        rows: &[i32; BATCH],
        _stride: usize,
        offset: usize,
    ) -> [Lanes; 4] {
        let mut out = [[0.0f32; BATCH]; 4];
        for l in 0..BATCH {
            let at = rows[l] as usize + offset;
            for p in 0..4 {
                out[p][l] = data[at + p];
            }
        }
        out
    }
}

/// AVX-512F registers (a lane per character, [`BATCH`] = 16 floats) and mask registers.
/// Only [`Avx512::detect`] makes one, after checking that the CPU has AVX-512F: holding one
/// is what makes its methods (AVX-512 instructions) sound to run.
#[cfg(target_arch = "x86_64")]
#[derive(Debug, Clone, Copy)]
struct Avx512(());

#[cfg(target_arch = "x86_64")]
impl Avx512 {
    fn detect() -> Option<Self> {
        (crate::isa::allowed(crate::isa::Isa::Avx512)
            && std::arch::is_x86_feature_detected!("avx512f"))
        .then_some(Self(()))
    }
}

// SAFETY (every `unsafe` block below): the intrinsics need AVX-512F, which the CPU has
// because `self` exists (see `Avx512`); loads and stores go through references to whole
// `[f32; 16]` / `[i32; 16]` arrays, and `gather` reads inside `data`, see there.
#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
impl Simd for Avx512 {
    type V = std::arch::x86_64::__m512;
    type M = std::arch::x86_64::__mmask16;
    #[inline(always)]
    fn splat(self, x: f32) -> Self::V {
        unsafe { std::arch::x86_64::_mm512_set1_ps(x) }
    }
    #[inline(always)]
    fn load(self, a: &Lanes) -> Self::V {
        unsafe { std::arch::x86_64::_mm512_loadu_ps(a.as_ptr()) }
    }
    #[inline(always)]
    fn store(self, v: Self::V, out: &mut Lanes) {
        unsafe { std::arch::x86_64::_mm512_storeu_ps(out.as_mut_ptr(), v) }
    }
    #[inline(always)]
    fn add(self, a: Self::V, b: Self::V) -> Self::V {
        unsafe { std::arch::x86_64::_mm512_add_ps(a, b) }
    }
    #[inline(always)]
    fn sub(self, a: Self::V, b: Self::V) -> Self::V {
        unsafe { std::arch::x86_64::_mm512_sub_ps(a, b) }
    }
    #[inline(always)]
    fn mul(self, a: Self::V, b: Self::V) -> Self::V {
        unsafe { std::arch::x86_64::_mm512_mul_ps(a, b) }
    }
    #[inline(always)]
    fn div(self, a: Self::V, b: Self::V) -> Self::V {
        unsafe { std::arch::x86_64::_mm512_div_ps(a, b) }
    }
    #[inline(always)]
    fn sqrt(self, a: Self::V) -> Self::V {
        unsafe { std::arch::x86_64::_mm512_sqrt_ps(a) }
    }
    #[inline(always)]
    fn lt(self, a: Self::V, b: Self::V) -> Self::M {
        use std::arch::x86_64::{_CMP_LT_OQ, _mm512_cmp_ps_mask};
        unsafe { _mm512_cmp_ps_mask::<_CMP_LT_OQ>(a, b) }
    }
    #[inline(always)]
    fn eq(self, a: Self::V, b: Self::V) -> Self::M {
        use std::arch::x86_64::{_CMP_EQ_OQ, _mm512_cmp_ps_mask};
        unsafe { _mm512_cmp_ps_mask::<_CMP_EQ_OQ>(a, b) }
    }
    #[inline(always)]
    fn and(self, a: Self::M, b: Self::M) -> Self::M {
        a & b
    }
    #[inline(always)]
    fn or(self, a: Self::M, b: Self::M) -> Self::M {
        a | b
    }
    #[inline(always)]
    fn and_not(self, a: Self::M, b: Self::M) -> Self::M {
        a & !b
    }
    #[inline(always)]
    fn select(self, m: Self::M, a: Self::V, b: Self::V) -> Self::V {
        // `mask_blend(k, x, y)` takes `y` where `k` is set.
        unsafe { std::arch::x86_64::_mm512_mask_blend_ps(m, b, a) }
    }
    #[inline(always)]
    fn any(self, m: Self::M) -> bool {
        m != 0
    }
    #[inline(always)]
    fn mask(self, b: &[bool; BATCH]) -> Self::M {
        let mut m = 0u16;
        for l in 0..BATCH {
            m |= u16::from(b[l]) << l;
        }
        m
    }
    #[inline(always)]
    fn unmask(self, m: Self::M) -> [bool; BATCH] {
        std::array::from_fn(|l| m >> l & 1 != 0)
    }
    #[inline(always)]
    fn gather(self, data: &[f32], rows: &[i32; BATCH], stride: usize, offset: usize) -> Self::V {
        use std::arch::x86_64::{_mm512_i32gather_ps, _mm512_loadu_epi32};
        assert!(offset < stride, "offset {offset} outside a key of {stride}");
        // Every row comes from `KeyRows::new`, so row + stride <= data.len(), and
        // offset < stride (asserted): every lane reads inside `data`.
        unsafe {
            let idx = _mm512_loadu_epi32(rows.as_ptr());
            _mm512_i32gather_ps::<4>(idx, data.as_ptr().add(offset))
        }
    }
    #[inline(always)]
    fn gather4(
        self,
        data: &[f32],
        rows: &[i32; BATCH],
        stride: usize,
        offset: usize,
    ) -> [Self::V; 4] {
        use std::arch::x86_64::{
            __m256i, _mm256_loadu_si256, _mm512_castpd_ps, _mm512_i32gather_pd,
            _mm512_permutex2var_ps, _mm512_setr_epi32,
        };
        assert!(
            offset + 4 <= stride,
            "offset {offset} + 4 outside a key of {stride}"
        );
        // Every row comes from `KeyRows::new`, so row + stride <= data.len(), and
        // offset + 4 <= stride (asserted): every lane reads its four floats inside `data`.
        unsafe {
            let lo = _mm256_loadu_si256(rows.as_ptr().cast::<__m256i>());
            let hi = _mm256_loadu_si256(rows.as_ptr().add(8).cast::<__m256i>());
            // Two floats per 64-bit element: (x, y) then (z, w) of eight lanes at a time.
            let pair = |idx: __m256i, at: usize| {
                _mm512_castpd_ps(_mm512_i32gather_pd::<4>(
                    idx,
                    data.as_ptr().add(offset + at).cast::<f64>(),
                ))
            };
            let (xy_lo, xy_hi, zw_lo, zw_hi) = (pair(lo, 0), pair(hi, 0), pair(lo, 2), pair(hi, 2));
            let even = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
            let odd = _mm512_setr_epi32(1, 3, 5, 7, 9, 11, 13, 15, 17, 19, 21, 23, 25, 27, 29, 31);
            [
                _mm512_permutex2var_ps(xy_lo, even, xy_hi),
                _mm512_permutex2var_ps(xy_lo, odd, xy_hi),
                _mm512_permutex2var_ps(zw_lo, even, zw_hi),
                _mm512_permutex2var_ps(zw_lo, odd, zw_hi),
            ]
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn sample_avx512(
    v: Avx512,
    layers: &[Prepared],
    rest: &[f32],
    w: usize,
    n: usize,
    out: &mut [Lanes],
) {
    sample_planes(v, layers, rest, w, n, out);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn sample_avx2(layers: &[Prepared], rest: &[f32], w: usize, n: usize, out: &mut [Lanes]) {
    sample_planes(Portable, layers, rest, w, n, out);
}

/// The batched pass: per joint and group (translation, rotation, scale), every layer sampled
/// and accumulated in the order [`crate::sample_blend_soa`]'s single pass uses, lane by lane.
#[inline(always)]
fn sample_planes<S: Simd>(
    v: S,
    layers: &[Prepared],
    rest: &[f32],
    w: usize,
    n: usize,
    out: &mut [Lanes],
) {
    let weights = LaneWeights::new(v, layers);
    let live = live_chunks(v, layers, &weights, n);
    let pass = Pass {
        v,
        layers,
        weights,
        live,
        rest,
        w,
        n,
    };
    pass.blend_rotations(out);
    pass.blend_vectors(out);
}

/// Chunks of `dense_keys::LANES` joints in the largest skeleton.
const MAX_CHUNKS: usize = crate::MAX_JOINTS / crate::dense_keys::LANES;

/// One layer's lanes: whether each takes the layer, its weight, its fraction, and whether
/// the fraction is 0.
type LayerLanes<S> = (
    <S as Simd>::M,
    <S as Simd>::V,
    <S as Simd>::V,
    <S as Simd>::M,
);

/// Per lane, what every joint of the batched pass shares.
struct LaneWeights<S: Simd> {
    /// Per layer: whether the lane takes it, its weight, its fraction and whether that is 0
    /// (the lane sits on a key).
    layer: [LayerLanes<S>; MAX_BATCH_LAYERS],
    /// Per layer: the weight taken before it.
    before: [S::V; MAX_BATCH_LAYERS],
    /// The weight taken in all.
    total: S::V,
    /// Where the total is short of [`BLEND_THRESHOLD`] (the rest pose fills in, as
    /// `finish_lanes`).
    short: S::M,
    /// Whether any lane is short.
    any_short: bool,
    /// The rest pose's weight where short.
    rest: S::V,
    /// `1 / (total + rest)` where short, else `1 / total`.
    inv: S::V,
}

impl<S: Simd> LaneWeights<S> {
    #[inline(always)]
    fn new(v: S, layers: &[Prepared]) -> Self {
        let zero = v.splat(0.0);
        let none = v.mask(&[false; BATCH]);
        let mut a = zero;
        let mut before = [zero; MAX_BATCH_LAYERS];
        let mut layer = [(none, zero, zero, none); MAX_BATCH_LAYERS];
        for (i, l) in layers.iter().enumerate() {
            let (inc, wt, s) = (v.mask(&l.included), v.load(&l.weight), v.load(&l.s));
            layer[i] = (inc, wt, s, v.eq(s, zero));
            before[i] = a;
            a = v.select(inc, v.add(a, wt), a);
        }
        let threshold = v.splat(BLEND_THRESHOLD);
        let short = v.lt(a, threshold);
        let wl = v.sub(threshold, a);
        Self {
            layer,
            before,
            total: a,
            short,
            any_short: v.any(short),
            rest: wl,
            inv: v.div(v.splat(1.0), v.select(short, v.add(a, wl), a)),
        }
    }
}

/// Per group and chunk, the lanes whose group is blended: a layer the lane takes stores the
/// group for the chunk (`live` in the single pass); elsewhere it is the rest pose exactly.
#[inline(always)]
fn live_chunks<S: Simd>(
    v: S,
    layers: &[Prepared],
    weights: &LaneWeights<S>,
    n: usize,
) -> [[S::M; MAX_CHUNKS]; 3] {
    use crate::dense_keys::LANES;
    let mut live = [[v.mask(&[false; BATCH]); MAX_CHUNKS]; 3];
    for c in 0..n.div_ceil(LANES) {
        for g in 0..3 {
            for (i, layer) in layers.iter().enumerate() {
                if layer.keys.is_some_and(|k| k.stores(g, c)) {
                    live[g][c] = v.or(live[g][c], weights.layer[i].0);
                }
            }
        }
    }
    live
}

/// What the stages of [`sample_planes`] share: the layers, their lane weights, the live
/// chunks, the rest pose's planes (`w` floats each) and the joint count.
struct Pass<'a, 'k, S: Simd> {
    v: S,
    layers: &'a [Prepared<'k>],
    weights: LaneWeights<S>,
    live: [[S::M; MAX_CHUNKS]; 3],
    rest: &'a [f32],
    w: usize,
    n: usize,
}

impl<S: Simd> Pass<'_, '_, S> {
    /// Rotations, `JB` joints at a time and layer by layer within them: the joints' chains
    /// (gathers, nlerp, square root, division, accumulation) do not depend on each other, so
    /// the CPU overlaps them. A last, partial block repeats its last joint and stores it
    /// once.
    #[inline(always)]
    fn blend_rotations(&self, out: &mut [Lanes]) {
        use crate::dense_keys::LANES;
        const JB: usize = 4;
        let Self {
            v,
            layers,
            ref weights,
            ref live,
            rest,
            w,
            n,
        } = *self;
        let zero = v.splat(0.0);
        let none = v.mask(&[false; BATCH]);
        for j0 in (0..n).step_by(JB) {
            let joint = |b: usize| (j0 + b).min(n - 1);
            let mut r = [[zero; 4]; JB];
            let mut lv = [none; JB];
            for b in 0..JB {
                for p in 0..4 {
                    r[b][p] = v.splat(rest[(QX + p) * w + joint(b)]);
                }
                lv[b] = live[1][joint(b) / LANES];
            }
            let mut o = [[zero; 4]; JB];
            if lv.iter().any(|&m| v.any(m)) {
                for (i, layer) in layers.iter().enumerate() {
                    let Some(keys) = layer.keys else { continue };
                    let (inc, wt, s, at_key) = weights.layer[i];
                    for b in 0..JB {
                        let q = sample_rotation(v, keys, &layer.rows, s, at_key, joint(b))
                            .unwrap_or(r[b]);
                        add_rotation(v, &mut o[b], &q, weights.before[i], wt, inc);
                    }
                }
            }
            for b in 0..JB.min(n - j0) {
                let j = j0 + b;
                let dst = &mut out[j * PLANES + QX..j * PLANES + QX + 4];
                if !v.any(lv[b]) {
                    for p in 0..4 {
                        v.store(r[b][p], &mut dst[p]);
                    }
                    continue;
                }
                if weights.any_short {
                    add_rotation(
                        v,
                        &mut o[b],
                        &r[b],
                        weights.total,
                        weights.rest,
                        weights.short,
                    );
                }
                normalize(v, &mut o[b]);
                for p in 0..4 {
                    v.store(v.select(lv[b], o[b][p], r[b][p]), &mut dst[p]);
                }
            }
        }
    }

    /// Translations and scales, joint by joint (a mocap clip animates few of them).
    #[inline(always)]
    fn blend_vectors(&self, out: &mut [Lanes]) {
        use crate::dense_keys::LANES;
        let Self {
            v,
            layers,
            ref weights,
            ref live,
            rest,
            w,
            n,
        } = *self;
        let zero = v.splat(0.0);
        for j in 0..n {
            for (group, first) in [(0, TX), (2, SX)] {
                let mut r = [zero; 4];
                for p in 0..3 {
                    r[p] = v.splat(rest[(first + p) * w + j]);
                }
                let live = live[group][j / LANES];
                let dst = &mut out[j * PLANES + first..j * PLANES + first + 3];
                if !v.any(live) {
                    for p in 0..3 {
                        v.store(r[p], &mut dst[p]);
                    }
                    continue;
                }
                let mut o = [zero; 4];
                for (i, layer) in layers.iter().enumerate() {
                    let Some(keys) = layer.keys else { continue };
                    let (inc, wt, s, at_key) = weights.layer[i];
                    let x = sample_vector(v, keys, group, &layer.rows, s, at_key, j).unwrap_or(r);
                    add_vector(v, &mut o, &x, wt, inc);
                }
                if weights.any_short {
                    add_vector(v, &mut o, &r, weights.rest, weights.short);
                }
                for p in 0..3 {
                    v.store(v.select(live, v.mul(o[p], weights.inv), r[p]), &mut dst[p]);
                }
            }
        }
    }
}

/// Joint `j`'s translation (`group` 0) or scale (2) from `keys` in every lane, as
/// `DenseKeys::chunk` gives it (key `k` itself where `s == 0`, else `a·(1 − s) + b·s`);
/// `None` when the clip does not animate it.
#[inline(always)]
fn sample_vector<S: Simd>(
    v: S,
    keys: &DenseKeys,
    group: usize,
    rows: &KeyRows,
    s: S::V,
    at_key: S::M,
    j: usize,
) -> Option<[S::V; 4]> {
    let (start, step) = keys.joint_planes(group, j)?;
    let data = keys.data();
    let t = v.sub(v.splat(1.0), s);
    let mut out = [v.splat(0.0); 4];
    for p in 0..3 {
        let a = v.gather(data, &rows.a, rows.stride, start + p * step);
        let b = v.gather(data, &rows.b, rows.stride, start + p * step);
        let lerp = v.add(v.mul(a, t), v.mul(b, s));
        out[p] = v.select(at_key, a, lerp);
    }
    Some(out)
}

/// `((a0·b0 + a1·b1) + a2·b2) + a3·b3` per lane.
#[inline(always)]
fn dot4<S: Simd>(v: S, a: &[S::V; 4], b: &[S::V; 4]) -> S::V {
    let d = v.add(v.mul(a[0], b[0]), v.mul(a[1], b[1]));
    let d = v.add(d, v.mul(a[2], b[2]));
    v.add(d, v.mul(a[3], b[3]))
}

/// Joint `j`'s rotation from `keys` in every lane, as `DenseKeys::chunk` gives it (key `k`
/// where `s == 0`; else shortest-path nlerp, or slerp on the intervals that need it);
/// `None` when the clip does not animate it.
#[inline(always)]
fn sample_rotation<S: Simd>(
    v: S,
    keys: &DenseKeys,
    rows: &KeyRows,
    s: S::V,
    at_key: S::M,
    j: usize,
) -> Option<[S::V; 4]> {
    let (start, step) = keys.joint_planes(1, j)?;
    let data = keys.data();
    let zero = v.splat(0.0);
    let a = v.gather4(keys.quats(), &rows.qa, rows.qstride, 4 * j);
    let b = v.gather4(keys.quats(), &rows.qb, rows.qstride, 4 * j);
    let d = dot4(v, &a, &b);
    let sign = v.select(v.lt(d, zero), v.splat(-1.0), v.splat(1.0));
    let mut q = [zero; 4];
    for p in 0..4 {
        q[p] = v.add(a[p], v.mul(v.sub(v.mul(b[p], sign), a[p]), s));
    }
    normalize(v, &mut q);
    if keys.slerps(j) {
        let theta = v.gather(data, &rows.a, rows.stride, start + 4 * step);
        let slerp = v.and_not(v.lt(zero, theta), at_key);
        if v.any(slerp) {
            let inv_sin = v.gather(data, &rows.a, rows.stride, start + 5 * step);
            slerp_lanes(v, &a, &b, [theta, inv_sin, s], slerp, &mut q);
        }
    }
    for p in 0..4 {
        q[p] = v.select(at_key, a[p], q[p]);
    }
    Some(q)
}

/// Where `slerp` holds, `Track::slerp_at` (`glam`'s slerp bit for bit) replaces `q`, one lane
/// at a time (few lanes slerp on mocap).
#[inline(always)]
fn slerp_lanes<S: Simd>(
    v: S,
    a: &[S::V; 4],
    b: &[S::V; 4],
    [theta, inv_sin, s]: [S::V; 3],
    slerp: S::M,
    q: &mut [S::V; 4],
) {
    let mut x = [[0.0f32; BATCH]; 15];
    for p in 0..4 {
        v.store(a[p], &mut x[p]);
        v.store(b[p], &mut x[4 + p]);
        v.store(q[p], &mut x[8 + p]);
    }
    v.store(theta, &mut x[12]);
    v.store(inv_sin, &mut x[13]);
    v.store(s, &mut x[14]);
    slerp_scalar(&mut x, &v.unmask(slerp));
    for p in 0..4 {
        q[p] = v.load(&x[8 + p]);
    }
}

/// [`slerp_lanes`] on planes `a`, `b`, `q` (four each), `θ`, `1 / sin θ` and `s`, out of line.
#[inline(never)]
fn slerp_scalar(x: &mut [Lanes; 15], on: &[bool; BATCH]) {
    for l in (0..BATCH).filter(|&l| on[l]) {
        let qa = Quat::from_xyzw(x[0][l], x[1][l], x[2][l], x[3][l]);
        let qb = Quat::from_xyzw(x[4][l], x[5][l], x[6][l], x[7][l]);
        let qb = if qa.dot(qb) < 0.0 { -qb } else { qb };
        let r = slerp_weights(qa, qb, x[12][l], x[13][l], x[14][l]).to_array();
        for p in 0..4 {
            x[8 + p][l] = r[p];
        }
    }
}

/// `q · (1 / √(q·q))` per lane, in `glam`'s scalar order (`Quat::normalize`, bit for bit).
#[inline(always)]
fn normalize<S: Simd>(v: S, q: &mut [S::V; 4]) {
    let inv = v.div(v.splat(1.0), v.sqrt(dot4(v, q, q)));
    for p in q.iter_mut() {
        *p = v.mul(*p, inv);
    }
}

/// `o += (q · sign) · wl` where `apply`, `sign` flipping `q` into the hemisphere of the sum so
/// far once there is one (`a > 0`), as the single pass's `add_rotation`.
#[inline(always)]
fn add_rotation<S: Simd>(v: S, o: &mut [S::V; 4], q: &[S::V; 4], a: S::V, wl: S::V, apply: S::M) {
    let zero = v.splat(0.0);
    let flip = v.and(v.lt(zero, a), v.lt(dot4(v, o, q), zero));
    let sign = v.select(flip, v.splat(-1.0), v.splat(1.0));
    for p in 0..4 {
        let sum = v.add(o[p], v.mul(v.mul(q[p], sign), wl));
        o[p] = v.select(apply, sum, o[p]);
    }
}

/// `o += x · wl` in the first three planes where `apply`.
#[inline(always)]
fn add_vector<S: Simd>(v: S, o: &mut [S::V; 4], x: &[S::V; 4], wl: S::V, apply: S::M) {
    for p in 0..3 {
        let sum = v.add(o[p], v.mul(x[p], wl));
        o[p] = v.select(apply, sum, o[p]);
    }
}

/// [`crate::local_to_model_soa`] for every lane: `out[j] = out[parent(j)] · local[j]`, roots
/// multiplied by `root` (the same for every character).
///
/// # Errors
/// [`AnimError::LengthMismatch`] when `local` or `out` does not have one entry per joint.
pub fn local_to_model_batch(
    skeleton: &Skeleton,
    local: &PoseBatch,
    root: &Affine3A,
    out: &mut MatrixBatch,
) -> Result<(), AnimError> {
    let n = skeleton.joint_count();
    check("local pose batch", n, local.joint_count())?;
    check("model output batch", n, out.len())?;
    let m = root.matrix3;
    let root = [
        m.x_axis.to_array(),
        m.y_axis.to_array(),
        m.z_axis.to_array(),
        root.translation.to_array(),
    ];
    let (parents, out) = (skeleton.parents(), &mut out.planes);
    #[cfg(target_arch = "x86_64")]
    {
        // SAFETY (both): the copy only needs the CPU feature, checked on the line before
        // (an `Avx512` exists only after checking).
        #[allow(unsafe_code)]
        if let Some(v) = Avx512::detect() {
            unsafe { fk_avx512(v, parents, &local.planes, &root, out) };
            return Ok(());
        }
        #[allow(unsafe_code)]
        if avx2() {
            unsafe { fk_avx2(parents, &local.planes, &root, out) };
            return Ok(());
        }
    }
    fk_planes(Portable, parents, &local.planes, &root, out);
    Ok(())
}

/// [`crate::skinning_palette_mat4`] for every lane: `out[i] = model[skin.joints[i]] ·
/// inverse_bind[i]` (the inverse bind's last row taken as `0 0 0 1`).
///
/// # Errors
/// [`AnimError::LengthMismatch`] when `out` does not have one entry per skin joint,
/// [`AnimError::IndexOutOfRange`] when the skin names a joint past `model`.
pub fn skinning_palette_batch(
    skin: &Skin,
    model: &MatrixBatch,
    out: &mut MatrixBatch,
) -> Result<(), AnimError> {
    crate::palette::validate(skin, model.len(), out.len())?;
    let (model, out) = (&model.planes, &mut out.planes);
    #[cfg(target_arch = "x86_64")]
    {
        // SAFETY (both): the copy only needs the CPU feature, checked on the line before
        // (an `Avx512` exists only after checking).
        #[allow(unsafe_code)]
        if let Some(v) = Avx512::detect() {
            unsafe { palette_avx512(v, skin, model, out) };
            return Ok(());
        }
        #[allow(unsafe_code)]
        if avx2() {
            unsafe { palette_avx2(skin, model, out) };
            return Ok(());
        }
    }
    palette_planes(Portable, skin, model, out);
    Ok(())
}

/// `parent · m` (both 3×4 in column planes; `m` loaded by `m(e)`) into `dst`, in
/// `Affine3A * Affine3A`'s order: each column `(p.x·e0 + p.y·e1) + p.z·e2` (`glam`'s
/// `Mat3A * Vec3A`), plus the parent's translation for the last.
#[inline(always)]
fn product<S: Simd>(
    v: S,
    parent: &[S::V; MATRIX_PLANES],
    m: &[S::V; MATRIX_PLANES],
    dst: &mut [Lanes],
) {
    for col in 0..4 {
        for r in 0..3 {
            let e = |k: usize| m[3 * col + k];
            let x = v.add(
                v.add(v.mul(parent[r], e(0)), v.mul(parent[3 + r], e(1))),
                v.mul(parent[6 + r], e(2)),
            );
            let x = if col == 3 { v.add(x, parent[9 + r]) } else { x };
            v.store(x, &mut dst[3 * col + r]);
        }
    }
}

/// FK for every lane (see [`local_to_model_batch`]).
#[inline(always)]
fn fk_planes<S: Simd>(
    v: S,
    parents: &[u16],
    local: &[Lanes],
    root: &[[f32; 3]; 4],
    out: &mut [Lanes],
) {
    let mut rootv = [v.splat(0.0); MATRIX_PLANES];
    for e in 0..MATRIX_PLANES {
        rootv[e] = v.splat(root[e / 3][e % 3]);
    }
    let one = v.splat(1.0);
    for (j, &p) in parents.iter().enumerate() {
        let t = &local[j * PLANES..(j + 1) * PLANES];
        // `pose_soa::local_matrices`, lane by lane.
        let (x, y, z, qw) = (
            v.load(&t[QX]),
            v.load(&t[QX + 1]),
            v.load(&t[QX + 2]),
            v.load(&t[QX + 3]),
        );
        let (x2, y2, z2) = (v.add(x, x), v.add(y, y), v.add(z, z));
        let (xx, xy, xz) = (v.mul(x, x2), v.mul(x, y2), v.mul(x, z2));
        let (yy, yz, zz) = (v.mul(y, y2), v.mul(y, z2), v.mul(z, z2));
        let (wx, wy, wz) = (v.mul(qw, x2), v.mul(qw, y2), v.mul(qw, z2));
        let (sx, sy, sz) = (v.load(&t[SX]), v.load(&t[SX + 1]), v.load(&t[SX + 2]));
        let m = [
            v.mul(v.sub(one, v.add(yy, zz)), sx),
            v.mul(v.add(xy, wz), sx),
            v.mul(v.sub(xz, wy), sx),
            v.mul(v.sub(xy, wz), sy),
            v.mul(v.sub(one, v.add(xx, zz)), sy),
            v.mul(v.add(yz, wx), sy),
            v.mul(v.add(xz, wy), sz),
            v.mul(v.sub(yz, wx), sz),
            v.mul(v.sub(one, v.add(xx, yy)), sz),
            v.load(&t[TX]),
            v.load(&t[TX + 1]),
            v.load(&t[TX + 2]),
        ];
        let (done, rest) = out.split_at_mut(j * MATRIX_PLANES);
        let parent = if p == NO_PARENT {
            rootv
        } else {
            let at = p as usize * MATRIX_PLANES;
            let mut pc = rootv;
            for e in 0..MATRIX_PLANES {
                pc[e] = v.load(&done[at + e]);
            }
            pc
        };
        product(v, &parent, &m, &mut rest[..MATRIX_PLANES]);
    }
}

/// Palettes for every lane (see [`skinning_palette_batch`]).
#[inline(always)]
fn palette_planes<S: Simd>(v: S, skin: &Skin, model: &[Lanes], out: &mut [Lanes]) {
    for (i, (&j, b)) in skin.joints.iter().zip(&skin.inverse_bind).enumerate() {
        let at = j as usize * MATRIX_PLANES;
        let mut mc = [v.splat(0.0); MATRIX_PLANES];
        for e in 0..MATRIX_PLANES {
            mc[e] = v.load(&model[at + e]);
        }
        let cols = [b.x_axis, b.y_axis, b.z_axis, b.w_axis];
        let mut m = mc;
        for e in 0..MATRIX_PLANES {
            m[e] = v.splat(cols[e / 3][e % 3]);
        }
        product(
            v,
            &mc,
            &m,
            &mut out[i * MATRIX_PLANES..(i + 1) * MATRIX_PLANES],
        );
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn fk_avx512(v: Avx512, parents: &[u16], local: &[Lanes], root: &[[f32; 3]; 4], out: &mut [Lanes]) {
    fk_planes(v, parents, local, root, out);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn fk_avx2(parents: &[u16], local: &[Lanes], root: &[[f32; 3]; 4], out: &mut [Lanes]) {
    fk_planes(Portable, parents, local, root, out);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn palette_avx512(v: Avx512, skin: &Skin, model: &[Lanes], out: &mut [Lanes]) {
    palette_planes(v, skin, model, out);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn palette_avx2(skin: &Skin, model: &[Lanes], out: &mut [Lanes]) {
    palette_planes(Portable, skin, model, out);
}

/// Whether the batched jobs run their AVX-512 copy here (the CPU has AVX-512F and
/// [`crate::set_max_isa`] allows it): only then are they faster than one character at a
/// time, since the AVX2 and portable copies read each lane's keys one load at a time
/// (docs/benchmarks.md). The results are the same bits either way.
pub fn batch_is_vectorised() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        Avx512::detect().is_some()
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Whether the AVX2 copies may run (the CPU has AVX2 and no test lowered the level).
#[cfg(target_arch = "x86_64")]
fn avx2() -> bool {
    crate::isa::allowed(crate::isa::Isa::Avx2) && std::arch::is_x86_feature_detected!("avx2")
}

#[cfg(test)]
mod tests {
    #![allow(clippy::too_many_lines, reason = "a test reads as one scenario")]

    use super::*;
    use crate::isa::{Isa, set_max_isa};
    use crate::pose_soa::tests::{Lcg, clip, clip_with, skeleton};
    use crate::{local_to_model_soa, skinning_palette_mat4};

    fn mat_bits(m: &Mat4) -> [u32; 16] {
        m.to_cols_array().map(f32::to_bits)
    }

    fn transform_bits(t: &Transform) -> [u32; 10] {
        let (tr, q, s) = (t.translation, t.rotation, t.scale);
        [tr.x, tr.y, tr.z, q.x, q.y, q.z, q.w, s.x, s.y, s.z].map(f32::to_bits)
    }

    /// Lane `l`'s time and weight of layer `i` at `step`: exact key times, times past either
    /// end, a non-finite time, weights left out, negative, NaN or short of the threshold.
    fn lane_input(step: usize, l: usize, i: usize) -> (f32, f32) {
        let time = match (step + l) % 9 {
            0 => (step + l) as f32 / 30.0,
            1 => -0.5,
            2 => 50.0,
            3 if l == 5 => f32::NAN,
            _ => (step * 7 + l * 13 + i * 5) as f32 / 97.0 % 3.0,
        };
        let weights = match (step + 2 * l) % 6 {
            0 => [0.03, 0.0, 0.04],
            1 => [0.5, 0.3, 0.2],
            2 => [0.0, 0.0, 0.7],
            3 => [f32::NAN, 0.6, -1.0],
            4 => [0.0, 0.0, 0.0],
            _ => [0.2 + l as f32 * 0.01, 0.2, 0.25],
        };
        (time, weights[i])
    }

    #[test]
    fn every_lane_is_the_one_character_jobs_bit_for_bit() {
        let mut rng = Lcg(11);
        let n = 29;
        let sk = skeleton(n, &mut rng);
        let rest = PoseSoa::from_pose(sk.rest_pose());
        let clips = [
            clip(n, 90, true, &mut rng),
            clip(n, 60, true, &mut rng),
            clip_with(n, 50, false, true, &mut rng),
            clip(n, 70, false, &mut rng),
        ];
        assert!(clips[..3].iter().all(|c| c.dense.is_some()) && clips[3].dense.is_none());
        let joints: Vec<u16> = (0..n as u16).rev().step_by(2).collect();
        let skin = Skin {
            name: None,
            inverse_bind: joints
                .iter()
                .map(|_| {
                    Mat4::from(Affine3A::from_scale_rotation_translation(
                        Vec3::splat(1.0 + 0.2 * rng.next()),
                        rng.quat(2.0),
                        Vec3::new(rng.next(), rng.next(), rng.next()),
                    ))
                })
                .collect(),
            joints,
        };
        let root = Affine3A::from_rotation_translation(rng.quat(1.0), Vec3::new(0.5, -1.0, 2.0));
        for isa in [Isa::Portable, Isa::Avx2, Isa::Avx512] {
            set_max_isa(isa);
            // The batched pass (dense clips) and the fallback (a clip without a shared key
            // grid among them).
            for set in [[0usize, 1, 2], [0, 3, 1]] {
                let chosen: Vec<&Clip> = set.iter().map(|&i| &clips[i]).collect();
                let mut cursors: Vec<SamplingCursor> = (0..BATCH * 3)
                    .map(|i| SamplingCursor::new(chosen[i % 3]))
                    .collect();
                let mut ref_cursors = cursors.clone();
                let mut scratch = BatchScratch::default();
                let mut single = SampleBlendScratch::default();
                let mut pose = PoseBatch::new(n);
                let mut model = MatrixBatch::new(n);
                let mut pal = MatrixBatch::new(skin.joints.len());
                let mut one = PoseSoa::new(n);
                let mut one_model = vec![Mat4::IDENTITY; n];
                let mut one_pal = vec![Mat4::IDENTITY; skin.joints.len()];
                for step in 0..120 {
                    let layers: Vec<BatchLayer> = (0..3)
                        .map(|i| BatchLayer {
                            clip: chosen[i],
                            time: std::array::from_fn(|l| lane_input(step, l, i).0),
                            weight: std::array::from_fn(|l| lane_input(step, l, i).1),
                        })
                        .collect();
                    sample_blend_batch(&sk, &layers, &mut cursors, &rest, &mut scratch, &mut pose)
                        .unwrap();
                    local_to_model_batch(&sk, &pose, &root, &mut model).unwrap();
                    skinning_palette_batch(&skin, &model, &mut pal).unwrap();
                    for l in 0..BATCH {
                        let one_layers: Vec<ClipLayer> = layers.iter().map(|b| b.lane(l)).collect();
                        let cur = &mut ref_cursors[l * 3..(l + 1) * 3];
                        sample_blend_soa(&sk, &one_layers, cur, &rest, &mut single, &mut one)
                            .unwrap();
                        local_to_model_soa(&sk, &one, &root, &mut one_model).unwrap();
                        skinning_palette_mat4(&skin, &one_model, &mut one_pal).unwrap();
                        let at = format!("{isa:?}, clips {set:?}, step {step}, lane {l}");
                        for j in 0..n {
                            assert_eq!(
                                transform_bits(&pose.get(l, j)),
                                transform_bits(&one.get(j)),
                                "{at}, joint {j}"
                            );
                            assert_eq!(
                                mat_bits(&model.get(l, j)),
                                mat_bits(&one_model[j]),
                                "{at}, model {j}"
                            );
                        }
                        for (i, m) in one_pal.iter().enumerate() {
                            assert_eq!(mat_bits(&pal.get(l, i)), mat_bits(m), "{at}, palette {i}");
                        }
                    }
                }
            }
        }
        set_max_isa(Isa::BEST);
    }

    #[test]
    fn bad_sizes_are_errors_and_leave_the_output() {
        let mut rng = Lcg(3);
        let sk = skeleton(12, &mut rng);
        let rest = PoseSoa::from_pose(sk.rest_pose());
        let c = clip(12, 10, true, &mut rng);
        let layer = BatchLayer {
            clip: &c,
            time: [0.1; BATCH],
            weight: [1.0; BATCH],
        };
        let mut scratch = BatchScratch::new(12);
        let mut out = PoseBatch::new(12);
        let before = out.clone();
        let mut cursors = vec![SamplingCursor::new(&c); BATCH];
        let many = [layer; MAX_BATCH_LAYERS + 1];
        let err = sample_blend_batch(&sk, &many, &mut cursors, &rest, &mut scratch, &mut out);
        assert_eq!(
            err,
            Err(AnimError::TooManyLayers {
                count: MAX_BATCH_LAYERS + 1,
                max: MAX_BATCH_LAYERS
            })
        );
        let mut few = vec![SamplingCursor::new(&c); BATCH - 1];
        let err = sample_blend_batch(&sk, &[layer], &mut few, &rest, &mut scratch, &mut out);
        assert!(matches!(
            err,
            Err(AnimError::LengthMismatch {
                what: "sampling cursors",
                ..
            })
        ));
        let other = Clip::new("e".into(), vec![], vec![], vec![], vec![], 12, 0).unwrap();
        let mut wrong = vec![SamplingCursor::new(&other); BATCH];
        assert!(
            sample_blend_batch(&sk, &[layer], &mut wrong, &rest, &mut scratch, &mut out).is_err()
        );
        let mut small = PoseBatch::new(11);
        assert!(
            sample_blend_batch(&sk, &[layer], &mut cursors, &rest, &mut scratch, &mut small)
                .is_err()
        );
        assert_eq!(out, before);
        let mut model = MatrixBatch::new(11);
        assert!(local_to_model_batch(&sk, &out, &Affine3A::IDENTITY, &mut model).is_err());
        let skin = Skin {
            name: None,
            joints: vec![12],
            inverse_bind: vec![Mat4::IDENTITY],
        };
        let model = MatrixBatch::new(12);
        let mut pal = MatrixBatch::new(1);
        assert!(matches!(
            skinning_palette_batch(&skin, &model, &mut pal),
            Err(AnimError::IndexOutOfRange { .. })
        ));
    }
}
