//! Frame-major, structure-of-arrays key storage for clips whose joint tracks share one
//! linear key grid (mocap, baked exports): what makes sampling a few vector loops.
//!
//! Lanes are joints. Each key is one contiguous run of planes: translation x, y, z of every
//! joint (when the clip has translation tracks), rotation x, y, z, w (when it has rotation
//! tracks), scale x, y, z (when it has scale tracks), each plane padded to [`LANES`] floats.
//! Joints a group does not animate hold identity values there and are marked, so samplers
//! take the rest pose for them. Sampling two keys reads two such runs and interpolates
//! [`LANES`] joints per loop iteration; the loops have no branches the compiler cannot turn
//! into selects, so they vectorise (SSE2 on any x86-64, AVX2 where the CPU has it, see
//! `isa.rs`; NEON on arm64).
//!
//! The results are bit-identical to the per-track path: every lane performs the same IEEE
//! operations in the same order as the scalar code (`glam`'s `Quat::dot`, `Vec4::normalize`
//! and `Vec3::lerp`), and square roots and divisions are exactly rounded in both.

// Lane loops index several parallel arrays by lane on purpose: that is what vectorises.
#![allow(clippy::needless_range_loop)]

use std::sync::OnceLock;

use glam::{Quat, Vec3};

use crate::Transform;
use crate::clip::{Interpolation, Track, k_cosf, k_sinf, slerp_weights};
use crate::isa::isa_dispatch;

/// Joints interpolated per loop iteration (the plane padding).
pub const LANES: usize = 8;

/// Up to this many slerp lanes in a chunk, each is computed on its own (measured on the Fox
/// crowd, where about a third of the intervals slerp).
const SCALAR_SLERP_LANES: usize = 3;

/// Clips larger than this many floats (64 MiB) keep the per-track layout only.
pub(crate) const MAX_DENSE_FLOATS: usize = 16 << 20;

/// One group of planes (translations, rotations or scales) in each key.
///
/// Only the chunks of [`LANES`] joints that hold at least one animated joint are stored (a
/// BVH's root translation is one chunk, not one per joint).
#[derive(Debug, Clone, PartialEq)]
struct Group {
    /// Offset of the group's first stored float in a key.
    offset: usize,
    /// Which lanes (joints) the clip animates in this group.
    animated: Box<[bool]>,
    /// Per chunk of the skeleton: its index among the stored chunks, if stored.
    slot: Box<[Option<u32>]>,
    /// How many chunks are stored.
    stored: usize,
    /// Rotation groups of clips with intervals that need slerp carry two more planes per
    /// key: the interval's angle `θ` (0 where nlerp is used) and `1 / sin θ`.
    slerp: bool,
}

impl Group {
    fn new(targets: impl Iterator<Item = u16>, width: usize) -> Self {
        let mut animated = vec![false; width];
        for j in targets {
            animated[j as usize] = true;
        }
        let mut stored = 0;
        let slot = animated
            .chunks(LANES)
            .map(|c| {
                c.iter().any(|&a| a).then(|| {
                    stored += 1;
                    stored as u32 - 1
                })
            })
            .collect();
        Self {
            offset: 0,
            animated: animated.into_boxed_slice(),
            slot,
            stored,
            slerp: false,
        }
    }

    /// Where plane `p` of stored chunk `i` starts in a key.
    #[inline(always)]
    fn at(&self, p: usize, i: usize) -> usize {
        self.offset + (p * self.stored + i) * LANES
    }
}

/// A clip's joint keys laid out frame-major (see the module docs).
#[derive(Debug, Clone)]
pub(crate) struct DenseKeys {
    /// Padded lane count (joints rounded up to [`LANES`]).
    width: usize,
    translation: Option<Group>,
    rotation: Option<Group>,
    scale: Option<Group>,
    /// Floats per key.
    stride: usize,
    data: Box<[f32]>,
    /// Per joint: whether its rotation track has an interval sampled with slerp.
    slerp_joints: Box<[bool]>,
    /// Per joint and group: where its first plane starts in a key, `u32::MAX` where the clip
    /// does not animate it (see [`DenseKeys::joint_planes`]).
    joint_at: Box<[[u32; 3]]>,
    /// Per group: floats from one plane of a joint to the next.
    plane_step: [usize; 3],
    /// The rotation keys once more, joint-major within a key: `x y z w` of every joint (of
    /// the padded width, identity where not animated), key after key; empty without rotation
    /// tracks. The batched sampler reads a character's quaternion with one 64-bit gather per
    /// pair of components (`pose_batch`). As large as the rotation planes, so it is built
    /// from them on the first batched use ([`DenseKeys::quats`]): clips no batch plays never
    /// pay for it. The same floats either way, so results do not depend on when.
    quats: OnceLock<Box<[f32]>>,
}

/// Equal keys: the joint-major copy is derived from the planes, so whether it was built yet
/// does not matter.
impl PartialEq for DenseKeys {
    fn eq(&self, o: &Self) -> bool {
        (
            self.width,
            self.stride,
            &self.data,
            &self.slerp_joints,
            &self.joint_at,
        ) == (o.width, o.stride, &o.data, &o.slerp_joints, &o.joint_at)
            && (
                &self.translation,
                &self.rotation,
                &self.scale,
                self.plane_step,
            ) == (&o.translation, &o.rotation, &o.scale, o.plane_step)
    }
}

impl DenseKeys {
    /// Lays out the tracks of a clip for a skeleton of `joints` joints when they all share
    /// one key grid with linear interpolation (the grid need not be uniform: the
    /// sampler finds the span once per clip either way), and the result fits
    /// [`MAX_DENSE_FLOATS`]; `None` otherwise.
    pub fn build(
        translations: &[Track<Vec3>],
        rotations: &[Track<Quat>],
        scales: &[Track<Vec3>],
        joints: usize,
    ) -> Option<Self> {
        let keys = shared_grid(translations, rotations, scales)?.len();
        let width = joints.div_ceil(LANES).max(1) * LANES;
        let layout = Layout::new(translations, rotations, scales, width);
        let quat_stride = if rotations.is_empty() { 0 } else { 4 * width };
        if keys.checked_mul(layout.stride + quat_stride)? > MAX_DENSE_FLOATS {
            return None;
        }
        let data = layout.frame_major(translations, rotations, scales, keys);
        let groups = [&layout.translation, &layout.rotation, &layout.scale];
        let joint_at = joint_starts(groups, width);
        let plane_step = groups.map(|g| g.as_ref().map_or(0, |g| g.stored * LANES));
        let mut slerp_joints = vec![false; width];
        for t in rotations.iter().filter(|t| !t.slerp.is_empty()) {
            slerp_joints[t.target() as usize] = true;
        }
        Some(Self {
            width,
            translation: layout.translation,
            rotation: layout.rotation,
            scale: layout.scale,
            stride: layout.stride,
            data,
            slerp_joints: slerp_joints.into_boxed_slice(),
            joint_at,
            plane_step,
            quats: OnceLock::new(),
        })
    }

    /// Padded lane count.
    pub fn width(&self) -> usize {
        self.width
    }

    /// The `planes` planes of `group` at key `k`, stored chunk `i`, interpolated towards key
    /// `k + 1` by `s` (key `k` itself when `s == 0`).
    #[inline(always)]
    fn chunk(&self, g: &Group, planes: usize, k: usize, s: f32, i: usize) -> [[f32; LANES]; 4] {
        let at = |key: usize, p: usize| {
            let i = key * self.stride + g.at(p, i);
            lanes(&self.data[i..i + LANES])
        };
        let mut out = [[0.0f32; LANES]; 4];
        if s == 0.0 {
            for (p, o) in out.iter_mut().enumerate().take(planes) {
                *o = *at(k, p);
            }
        } else if planes == 4 {
            let (a, b) = (
                [at(k, 0), at(k, 1), at(k, 2), at(k, 3)],
                [at(k + 1, 0), at(k + 1, 1), at(k + 1, 2), at(k + 1, 3)],
            );
            nlerp_lanes(a, b, s, &mut out);
            if g.slerp {
                slerp_lanes(a, b, [at(k, 4), at(k, 5)], s, &mut out);
            }
        } else {
            for (p, o) in out.iter_mut().enumerate().take(planes) {
                lerp_lanes(at(k, p), at(k + 1, p), s, o);
            }
        }
        out
    }

    #[inline(always)]
    fn groups(&self) -> [(Option<&Group>, usize, usize); 3] {
        [
            (self.translation.as_ref(), 0, 3),
            (self.rotation.as_ref(), 3, 4),
            (self.scale.as_ref(), 7, 3),
        ]
    }

    /// Samples keys `k`/`k + 1` at fraction `s` into pose planes `out` (ten planes of
    /// [`DenseKeys::width`] floats, see `PoseSoa`), taking `rest`'s planes for unanimated
    /// joints. Groups the clip has no tracks for are left untouched.
    pub fn sample_planes(&self, k: usize, s: f32, rest: &[f32], out: &mut [f32]) {
        sample_planes(self, k, s, rest, out);
    }

    /// Samples keys `k`/`k + 1` at fraction `s` into the animated joints of `out` (all
    /// joints' transforms), except those whose `mask` weight is 0.
    pub fn sample_joints(&self, k: usize, s: f32, mask: Option<&[f32]>, out: &mut [Transform]) {
        sample_joints(self, k, s, mask, out);
    }

    /// Whether the clip stores keys for chunk `c` (joints `c·LANES..`) of group `g`
    /// (0 translation, 1 rotation, 2 scale).
    #[inline(always)]
    pub fn stores(&self, g: usize, c: usize) -> bool {
        self.groups()[g].0.is_some_and(|grp| grp.slot[c].is_some())
    }

    /// Group `g` (as [`DenseKeys::stores`]) of chunk `c` sampled at keys `k`/`k + 1`,
    /// fraction `s`, with `rest`'s values in the lanes the clip does not animate: what
    /// [`DenseKeys::sample_planes`] writes there. `rest` when the clip stores nothing for the
    /// chunk. Translation and scale use the first three planes.
    #[inline(always)]
    pub fn sample_chunk(
        &self,
        g: usize,
        c: usize,
        k: usize,
        s: f32,
        rest: &[[f32; LANES]; 4],
    ) -> [[f32; LANES]; 4] {
        let (group, _, planes) = self.groups()[g];
        let Some(grp) = group else { return *rest };
        let Some(i) = grp.slot[c] else { return *rest };
        let v = self.chunk(grp, planes, k, s, i as usize);
        let animated = lanes_bool(&grp.animated[c * LANES..(c + 1) * LANES]);
        let mut out = *rest;
        for p in 0..planes {
            for l in 0..LANES {
                out[p][l] = if animated[l] { v[p][l] } else { rest[p][l] };
            }
        }
        out
    }

    /// Where the first plane of group `g` (as [`DenseKeys::stores`]) of joint `j` starts in a
    /// key and how far apart its planes are, when the clip animates that group of the joint:
    /// plane `p` is at `start + p · step` (rotation planes 4 and 5 are a slerp group's angle
    /// and `1 / sin θ`).
    #[inline(always)]
    pub(crate) fn joint_planes(&self, g: usize, j: usize) -> Option<(usize, usize)> {
        let at = self.joint_at[j][g];
        (at != u32::MAX).then_some((at as usize, self.plane_step[g]))
    }

    /// The joint-major rotation keys (see the field): `4 · width` floats per key, joint `j`'s
    /// quaternion at `4 · j` in a key; built from the rotation planes on the first call.
    #[inline]
    pub(crate) fn quats(&self) -> &[f32] {
        self.quats.get_or_init(|| self.joint_major_quats())
    }

    /// The rotation planes copied joint-major (see [`DenseKeys::quats`]): per key, every
    /// joint's `x y z w`, identity where the clip does not animate its rotation.
    fn joint_major_quats(&self) -> Box<[f32]> {
        if self.rotation.is_none() {
            return Box::new([]);
        }
        let quat_stride = 4 * self.width;
        let keys = self.data.len() / self.stride;
        let mut quats = vec![0.0f32; keys * quat_stride];
        for q in quats.chunks_exact_mut(4) {
            q[3] = 1.0;
        }
        for j in 0..self.width {
            let Some((start, step)) = self.joint_planes(1, j) else {
                continue;
            };
            for k in 0..keys {
                let (key, at) = (k * self.stride + start, k * quat_stride + 4 * j);
                for p in 0..4 {
                    quats[at + p] = self.data[key + p * step];
                }
            }
        }
        quats.into_boxed_slice()
    }

    /// Bytes of the frame-major keys, bytes of the joint-major rotation copy once built, and
    /// whether it is built (a batched sampler read it).
    pub(crate) fn bytes(&self) -> (usize, usize, bool) {
        let f = std::mem::size_of::<f32>();
        let keys = self.data.len() / self.stride.max(1);
        let quats = if self.rotation.is_some() {
            keys * 4 * self.width
        } else {
            0
        };
        (self.data.len() * f, quats * f, self.quats.get().is_some())
    }

    /// Floats per key.
    #[inline(always)]
    pub(crate) fn stride(&self) -> usize {
        self.stride
    }

    /// Every key, one after another ([`DenseKeys::stride`] floats each).
    #[inline(always)]
    pub(crate) fn data(&self) -> &[f32] {
        &self.data
    }

    /// Whether joint `j`'s rotation has an interval sampled with slerp (its angle plane is
    /// then non-zero somewhere).
    #[inline(always)]
    pub(crate) fn slerps(&self, j: usize) -> bool {
        self.slerp_joints[j]
    }

    /// Whether the clip has translation, rotation and scale tracks.
    pub fn present(&self) -> [bool; 3] {
        [
            self.translation.is_some(),
            self.rotation.is_some(),
            self.scale.is_some(),
        ]
    }
}

/// The key times every track shares, when every track is linear on the same grid.
fn shared_grid<'a>(
    translations: &'a [Track<Vec3>],
    rotations: &'a [Track<Quat>],
    scales: &'a [Track<Vec3>],
) -> Option<&'a [f32]> {
    let times = translations
        .first()
        .map(Track::times)
        .or(rotations.first().map(Track::times))
        .or(scales.first().map(Track::times))?;
    let fits = |i: Interpolation, t: &[f32]| i == Interpolation::Linear && t == times;
    let all = translations
        .iter()
        .all(|t| fits(t.interpolation(), t.times()))
        && rotations.iter().all(|t| fits(t.interpolation(), t.times()))
        && scales.iter().all(|t| fits(t.interpolation(), t.times()));
    all.then_some(times)
}

/// Where each group's planes sit in a key, and the floats per key.
struct Layout {
    translation: Option<Group>,
    rotation: Option<Group>,
    scale: Option<Group>,
    stride: usize,
}

impl Layout {
    /// Groups for the tracks present, one after another in a key: translation (3 planes),
    /// rotation (4, or 6 with the slerp angle planes), scale (3).
    fn new(
        translations: &[Track<Vec3>],
        rotations: &[Track<Quat>],
        scales: &[Track<Vec3>],
        width: usize,
    ) -> Self {
        let mut stride = 0;
        let mut group = |targets: Vec<u16>, planes: usize| {
            (!targets.is_empty()).then(|| {
                let mut g = Group::new(targets.into_iter(), width);
                g.offset = stride;
                stride += planes * g.stored * LANES;
                g
            })
        };
        let translation = group(translations.iter().map(Track::target).collect(), 3);
        let slerp = rotations.iter().any(|t| !t.slerp.is_empty());
        let mut rotation = group(
            rotations.iter().map(Track::target).collect(),
            if slerp { 6 } else { 4 },
        );
        if let Some(g) = &mut rotation {
            g.slerp = slerp;
        }
        let scale = group(scales.iter().map(Track::target).collect(), 3);
        Self {
            translation,
            rotation,
            scale,
            stride,
        }
    }

    /// Every track's `keys` keys written frame-major, identity in the lanes not animated.
    fn frame_major(
        &self,
        translations: &[Track<Vec3>],
        rotations: &[Track<Quat>],
        scales: &[Track<Vec3>],
        keys: usize,
    ) -> Box<[f32]> {
        let stride = self.stride;
        let slerp = self.rotation.as_ref().is_some_and(|g| g.slerp);
        let mut data = vec![0.0f32; keys * stride];
        for k in 0..keys {
            let key = &mut data[k * stride..(k + 1) * stride];
            // Identity in every stored lane first, so unanimated lanes stay finite.
            if let Some(g) = &self.rotation {
                key[g.at(3, 0)..g.at(4, 0)].fill(1.0);
            }
            if let Some(g) = &self.scale {
                key[g.at(0, 0)..g.at(3, 0)].fill(1.0);
            }
            let mut put = |g: &Option<Group>, j: u16, vals: &[f32]| {
                if let Some(g) = g {
                    let (c, l) = (j as usize / LANES, j as usize % LANES);
                    let i = g.slot[c].expect("an animated joint's chunk is stored") as usize;
                    for (p, v) in vals.iter().enumerate() {
                        key[g.at(p, i) + l] = *v;
                    }
                }
            };
            for t in translations {
                put(&self.translation, t.target(), &t.values()[k].to_array());
            }
            for t in rotations {
                let q = t.values()[k].to_array();
                let [theta, inv_sin] = t.slerp.get(k).copied().unwrap_or([0.0, 0.0]);
                let n = if slerp { 6 } else { 4 };
                put(
                    &self.rotation,
                    t.target(),
                    &[q[0], q[1], q[2], q[3], theta, inv_sin][..n],
                );
            }
            for t in scales {
                put(&self.scale, t.target(), &t.values()[k].to_array());
            }
        }
        data.into_boxed_slice()
    }
}

/// Per joint and group, where its first plane starts in a key (`u32::MAX` where the group
/// does not animate it; `DenseKeys::joint_at`).
fn joint_starts(groups: [&Option<Group>; 3], width: usize) -> Box<[[u32; 3]]> {
    (0..width)
        .map(|j| {
            groups.map(|g| {
                g.as_ref()
                    .filter(|g| g.animated[j])
                    .and_then(|g| {
                        g.slot[j / LANES].map(|i| (g.at(0, i as usize) + j % LANES) as u32)
                    })
                    .unwrap_or(u32::MAX)
            })
        })
        .collect()
}

isa_dispatch! {
    fn sample_planes(keys: &DenseKeys, k: usize, s: f32, rest: &[f32], out: &mut [f32]) {
        let w = keys.width;
        for (g, first_plane, planes) in keys.groups() {
            let Some(g) = g else { continue };
            for c in 0..w / LANES {
                let Some(i) = g.slot[c] else {
                    for p in first_plane..first_plane + planes {
                        let i = p * w + c * LANES;
                        out[i..i + LANES].copy_from_slice(&rest[i..i + LANES]);
                    }
                    continue;
                };
                let v = keys.chunk(g, planes, k, s, i as usize);
                let animated = lanes_bool(&g.animated[c * LANES..(c + 1) * LANES]);
                for (p, vp) in v.iter().enumerate().take(planes) {
                    let i = (first_plane + p) * w + c * LANES;
                    let r = *lanes(&rest[i..i + LANES]);
                    let o: &mut [f32; LANES] = (&mut out[i..i + LANES])
                        .try_into()
                        .expect("planes are padded to LANES");
                    for l in 0..LANES {
                        o[l] = if animated[l] { vp[l] } else { r[l] };
                    }
                }
            }
        }
    }
}

isa_dispatch! {
    fn sample_joints(
        keys: &DenseKeys,
        k: usize,
        s: f32,
        mask: Option<&[f32]>,
        out: &mut [Transform],
    ) {
        for (g, first_plane, planes) in keys.groups() {
            let Some(g) = g else { continue };
            for c in 0..keys.width / LANES {
                let Some(i) = g.slot[c] else { continue };
                let joints = c * LANES..((c + 1) * LANES).min(out.len());
                // A masked layer pays only for the chunks it moves.
                if mask.is_some_and(|m| joints.clone().all(|j| m[j] == 0.0)) {
                    continue;
                }
                let v = keys.chunk(g, planes, k, s, i as usize);
                for j in joints {
                    if !g.animated[j] || mask.is_some_and(|m| m[j] == 0.0) {
                        continue;
                    }
                    let l = j - c * LANES;
                    let t = &mut out[j];
                    match first_plane {
                        0 => t.translation = Vec3::new(v[0][l], v[1][l], v[2][l]),
                        3 => t.rotation = Quat::from_xyzw(v[0][l], v[1][l], v[2][l], v[3][l]),
                        _ => t.scale = Vec3::new(v[0][l], v[1][l], v[2][l]),
                    }
                }
            }
        }
    }
}

#[inline]
fn lanes_bool(s: &[bool]) -> &[bool; LANES] {
    s.try_into().expect("lanes are padded to LANES")
}

#[inline]
fn lanes(s: &[f32]) -> &[f32; LANES] {
    s.try_into().expect("planes are padded to LANES")
}

/// Shortest-path normalised lerp of `LANES` quaternions, in `glam`'s scalar operation
/// order: `d = a·b`, `b = -b` when `d < 0`, `q = a + (b − a)·s`, `q · (1 / √(q·q))`.
#[inline(always)]
fn nlerp_lanes(a: [&[f32; LANES]; 4], b: [&[f32; LANES]; 4], s: f32, out: &mut [[f32; LANES]; 4]) {
    for i in 0..LANES {
        let d = a[0][i] * b[0][i] + a[1][i] * b[1][i] + a[2][i] * b[2][i] + a[3][i] * b[3][i];
        let sign = if d < 0.0 { -1.0 } else { 1.0 };
        for c in 0..4 {
            out[c][i] = a[c][i] + (b[c][i] * sign - a[c][i]) * s;
        }
    }
    normalize_lanes(out);
}

/// `q · (1 / √(q·q))` per lane, in `glam`'s scalar order (`Quat::normalize`, bit for bit).
#[inline(always)]
pub(crate) fn normalize_lanes(q: &mut [[f32; LANES]; 4]) {
    for l in 0..LANES {
        let (x, y, z, w) = (q[0][l], q[1][l], q[2][l], q[3][l]);
        let inv = 1.0 / (x * x + y * y + z * z + w * w).sqrt();
        q[0][l] = x * inv;
        q[1][l] = y * inv;
        q[2][l] = z * inv;
        q[3][l] = w * inv;
    }
}

/// Where a lane's angle `θ` is non-zero, its slerp replaces `out`, as `Track::slerp_at`
/// (`glam`'s slerp bit for bit), all lanes at once.
#[inline(always)]
fn slerp_lanes(
    a: [&[f32; LANES]; 4],
    b: [&[f32; LANES]; 4],
    table: [&[f32; LANES]; 2],
    s: f32,
    out: &mut [[f32; LANES]; 4],
) {
    let (theta, inv_sin) = (table[0], table[1]);
    let count = theta.iter().filter(|&&t| t > 0.0).count();
    if count == 0 {
        return;
    }
    if count <= SCALAR_SLERP_LANES {
        // Few lanes: one scalar slerp each (one sine kernel per weight instead of both for
        // all eight lanes). Same operations per lane, so the same bits.
        for i in (0..LANES).filter(|&i| theta[i] > 0.0) {
            let qa = Quat::from_xyzw(a[0][i], a[1][i], a[2][i], a[3][i]);
            let qb = Quat::from_xyzw(b[0][i], b[1][i], b[2][i], b[3][i]);
            let qb = if qa.dot(qb) < 0.0 { -qb } else { qb };
            let q = slerp_weights(qa, qb, theta[i], inv_sin[i], s);
            for (c, v) in q.to_array().into_iter().enumerate() {
                out[c][i] = v;
            }
        }
        return;
    }
    let mut x1 = [0.0f32; LANES];
    let mut x2 = [0.0f32; LANES];
    for i in 0..LANES {
        x1[i] = theta[i] * (1.0 - s);
        x2[i] = theta[i] * s;
    }
    let (s1, s2) = (sinf_lanes(&x1), sinf_lanes(&x2));
    for i in 0..LANES {
        let d = a[0][i] * b[0][i] + a[1][i] * b[1][i] + a[2][i] * b[2][i] + a[3][i] * b[3][i];
        let sign = if d < 0.0 { -1.0 } else { 1.0 };
        for c in 0..4 {
            let v = (a[c][i] * s1[i] + (b[c][i] * sign) * s2[i]) * inv_sin[i];
            out[c][i] = if theta[i] > 0.0 { v } else { out[c][i] };
        }
    }
}

/// `clip::sinf_first_quadrant` (libm's `sinf`, bit for bit) of `LANES` arguments in `[0, π/2]` (slerp weights), branch-free
/// so it vectorises: both of musl's kernels for every lane, then a select.
#[inline(always)]
fn sinf_lanes(x: &[f32; LANES]) -> [f32; LANES] {
    let mut out = [0.0f32; LANES];
    for i in 0..LANES {
        let ix = x[i].to_bits();
        let xd = f64::from(x[i]);
        let k_sin = k_sinf(xd);
        let k_cos = k_cosf(xd - std::f64::consts::FRAC_PI_2);
        out[i] = if ix < 0x3980_0000 {
            x[i]
        } else if ix <= 0x3f49_0fda {
            k_sin
        } else {
            k_cos
        };
    }
    out
}

/// `a·(1 − s) + b·s` per lane (`glam`'s `Vec3::lerp`).
#[inline(always)]
fn lerp_lanes(a: &[f32; LANES], b: &[f32; LANES], s: f32, out: &mut [f32; LANES]) {
    let t = 1.0 - s;
    for i in 0..LANES {
        out[i] = a[i] * t + b[i] * s;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lane_sines_are_libms_bit_for_bit() {
        let end = std::f32::consts::FRAC_PI_2.to_bits();
        let near = [0x3980_0000u32, 0x3f49_0fda]
            .into_iter()
            .flat_map(|t| t - 3..t + 3);
        let xs: Vec<f32> = (0..end)
            .step_by(997)
            .chain(near)
            .chain([end])
            .map(f32::from_bits)
            .collect();
        for chunk in xs.chunks_exact(LANES) {
            let got = sinf_lanes(chunk.try_into().unwrap());
            for (g, x) in got.iter().zip(chunk) {
                assert_eq!(g.to_bits(), libm::sinf(*x).to_bits(), "sin({x})");
            }
        }
    }
}
