//! Local poses as planes (structure of arrays) and the jobs that run on them a vector of
//! joints at a time: sampling ([`sample_clip_soa`]), blending ([`blend_soa`]) and forward
//! kinematics ([`crate::local_to_model_soa`], in [`crate::model_soa`]).
//!
//! A [`PoseSoa`] holds ten planes — translation x, y, z, rotation x, y, z, w, scale x, y, z —
//! of one float per joint, each padded to [`LANES`]. The jobs' inner loops are plain lane
//! loops the compiler vectorises. They compute exactly what the per-joint jobs
//! ([`crate::sample_clip`], [`crate::blend_poses`], [`crate::local_to_model`]) compute, with
//! the same IEEE operations in the same order, so both paths give the same bits (tested).

// Lane loops index several parallel arrays by lane on purpose: that is what vectorises.
#![allow(clippy::needless_range_loop)]

use glam::{Quat, Vec3};

use crate::blending::{BLEND_THRESHOLD, usable_weight};
use crate::dense_keys::{LANES, normalize_lanes};
use crate::error::check;
use crate::isa::isa_dispatch;
use crate::sampling::{JointValue, joint_keys, joint_values, shared_span, validate_tracks};
use crate::{AnimError, Clip, SamplingCursor, Skeleton, Transform};

/// Plane indices.
pub(crate) const TX: usize = 0;
pub(crate) const QX: usize = 3;
pub(crate) const SX: usize = 7;
pub(crate) const PLANES: usize = 10;

/// A local pose as ten padded planes (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct PoseSoa {
    joints: usize,
    width: usize,
    data: Box<[f32]>,
}

impl Default for PoseSoa {
    /// A pose of no joints.
    fn default() -> Self {
        Self::new(0)
    }
}

impl PoseSoa {
    /// A pose of `joints` identity transforms. Allocates once.
    pub fn new(joints: usize) -> Self {
        let width = joints.div_ceil(LANES).max(1) * LANES;
        let mut p = Self {
            joints,
            width,
            data: vec![0.0; PLANES * width].into_boxed_slice(),
        };
        p.plane_mut(QX + 3).fill(1.0);
        for a in 0..3 {
            p.plane_mut(SX + a).fill(1.0);
        }
        p
    }

    /// The pose in planes.
    pub fn from_pose(pose: &[Transform]) -> Self {
        let mut p = Self::new(pose.len());
        for (j, t) in pose.iter().enumerate() {
            p.set(j, t);
        }
        p
    }

    /// Joints in the pose.
    pub fn joint_count(&self) -> usize {
        self.joints
    }

    /// Joint `j`'s transform.
    ///
    /// # Panics
    /// When `j` is not below [`PoseSoa::joint_count`].
    #[inline]
    pub fn get(&self, j: usize) -> Transform {
        assert!(j < self.joints, "joint {j} of {}", self.joints);
        let v = |p: usize| self.data[p * self.width + j];
        Transform {
            translation: Vec3::new(v(TX), v(TX + 1), v(TX + 2)),
            rotation: Quat::from_xyzw(v(QX), v(QX + 1), v(QX + 2), v(QX + 3)),
            scale: Vec3::new(v(SX), v(SX + 1), v(SX + 2)),
        }
    }

    /// Sets joint `j`'s transform.
    ///
    /// # Panics
    /// When `j` is not below [`PoseSoa::joint_count`].
    #[inline]
    pub fn set(&mut self, j: usize, t: &Transform) {
        assert!(j < self.joints, "joint {j} of {}", self.joints);
        let w = self.width;
        let vals = [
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
        for (p, v) in vals.into_iter().enumerate() {
            self.data[p * w + j] = v;
        }
    }

    /// Writes the pose into per-joint transforms.
    ///
    /// # Errors
    /// [`AnimError::LengthMismatch`] when `out` has another joint count.
    pub fn write_to(&self, out: &mut [Transform]) -> Result<(), AnimError> {
        check("pose output", self.joints, out.len())?;
        for (j, o) in out.iter_mut().enumerate() {
            *o = self.get(j);
        }
        Ok(())
    }

    /// Floats per plane: the joint count rounded up to a whole chunk of lanes (the size
    /// [`blend_soa`]'s weight scratch takes).
    #[inline]
    pub fn width(&self) -> usize {
        self.width
    }

    /// The ten planes, one after another.
    #[inline]
    pub(crate) fn data(&self) -> &[f32] {
        &self.data
    }

    /// The ten planes, one after another.
    #[inline]
    pub(crate) fn data_mut(&mut self) -> &mut [f32] {
        &mut self.data
    }

    #[inline]
    fn plane_mut(&mut self, p: usize) -> &mut [f32] {
        &mut self.data[p * self.width..(p + 1) * self.width]
    }

    /// Copies the planes of `group` (translation 0, rotation 3 or scale 7; `n` planes) from
    /// another pose of the same size.
    fn copy_group(&mut self, from: &PoseSoa, group: usize, n: usize) {
        let w = self.width;
        self.data[group * w..(group + n) * w]
            .copy_from_slice(&from.data[group * w..(group + n) * w]);
    }
}

/// [`crate::sample_clip`] into planes: `rest` (the skeleton's rest pose in planes, see
/// [`PoseSoa::from_pose`]) fills the joints the clip does not animate. Morph weights are not
/// sampled here (use [`crate::sample_clip`] for clips with morph tracks). Does not allocate.
///
/// # Errors
/// [`AnimError::LengthMismatch`] when `rest`, `out` or the cursor do not fit,
/// [`AnimError::IndexOutOfRange`] when the clip was built for a larger skeleton.
pub fn sample_clip_soa(
    clip: &Clip,
    skeleton: &Skeleton,
    time: f32,
    cursor: &mut SamplingCursor,
    rest: &PoseSoa,
    out: &mut PoseSoa,
) -> Result<(), AnimError> {
    let n = skeleton.joint_count();
    check("rest pose planes", n, rest.joints)?;
    check("output pose planes", n, out.joints)?;
    validate_tracks(clip, skeleton, cursor)?;
    let time = if time.is_finite() { time } else { 0.0 };
    let keys = joint_keys(clip, cursor);
    let span = shared_span(clip, time, keys);
    match (span, clip.dense.as_ref().filter(|d| d.width() == out.width)) {
        (Some(span), Some(dense)) => {
            for ((first, planes), present) in
                [(TX, 3), (QX, 4), (SX, 3)].into_iter().zip(dense.present())
            {
                if !present {
                    out.copy_group(rest, first, planes);
                }
            }
            dense.sample_planes(span.k, span.s, &rest.data, &mut out.data);
        }
        (span, _) => {
            out.data.copy_from_slice(&rest.data);
            joint_values(clip, time, span, keys, |v| {
                let (j, first, vals) = match v {
                    JointValue::Translation(j, v) => (j, TX, [v.x, v.y, v.z, 0.0]),
                    JointValue::Rotation(j, q) => (j, QX, q.to_array()),
                    JointValue::Scale(j, v) => (j, SX, [v.x, v.y, v.z, 0.0]),
                };
                let planes = if first == QX { 4 } else { 3 };
                let w = out.width;
                for (a, v) in vals.into_iter().take(planes).enumerate() {
                    out.data[(first + a) * w + j as usize] = v;
                }
            });
        }
    }
    Ok(())
}

/// [`crate::blend_poses`] on planes, for layers without masks: weighted sums with
/// rotations flipped into the accumulated hemisphere, the rest pose filling in below
/// [`BLEND_THRESHOLD`], then normalised. `weights_scratch` holds one float per lane
/// ([`PoseSoa`]'s padded width, at least the joint count rounded up to [`LANES`]).
///
/// # Errors
/// [`AnimError::LengthMismatch`] when a pose, `rest`, `out` or the scratch do not match.
pub fn blend_soa(
    layers: &[(&PoseSoa, f32)],
    rest: &PoseSoa,
    weights_scratch: &mut [f32],
    out: &mut PoseSoa,
) -> Result<(), AnimError> {
    let n = rest.joints;
    check("blend output planes", n, out.joints)?;
    for (p, _) in layers {
        check("blend layer planes", n, p.joints)?;
    }
    let w = out.width;
    check("blend weight scratch", w, weights_scratch.len())?;
    blend_planes(layers, &rest.data, w, weights_scratch, &mut out.data);
    Ok(())
}

isa_dispatch! {
    fn blend_planes(
        layers: &[(&PoseSoa, f32)],
        rest: &[f32],
        w: usize,
        acc: &mut [f32],
        out: &mut [f32],
    ) {
        out.fill(0.0);
        acc.fill(0.0);
        for (pose, weight) in layers {
            accumulate_planes(out, acc, &pose.data, w, *weight);
        }
        // Rest fills in where the weight is short; then normalise.
        finish_lanes(out, acc, rest, w);
    }
}

isa_dispatch! {
    /// One layer of [`blend_planes`]: `out += pose · weight` (rotations in the accumulated
    /// hemisphere), `acc += weight`; nothing for a weight that is not positive and finite.
    pub(crate) fn accumulate_planes(out: &mut [f32], acc: &mut [f32], pose: &[f32], w: usize, weight: f32) {
        let wt = usable_weight(weight);
        if wt == 0.0 {
            return;
        }
        for c in 0..w / LANES {
            accumulate_chunk(out, acc, pose, w, c * LANES, &[wt; LANES], &[true; LANES]);
        }
    }
}

isa_dispatch! {
    /// The end of [`blend_planes`]: rest fills in where the weight is short, then the
    /// weighted sums are divided by the weight and rotations normalised.
    pub(crate) fn finish_planes(out: &mut [f32], acc: &mut [f32], rest: &[f32], w: usize) {
        finish_lanes(out, acc, rest, w);
    }
}

/// `o += p · weight` per lane of one chunk, with the hemisphere flip, where `apply` (as
/// `blending::accumulate`).
/// Writes chunk `base`'s four rotation planes.
#[inline(always)]
fn store_rotation(o: &mut [f32], w: usize, base: usize, q: &[[f32; LANES]; 4]) {
    for (k, qk) in q.iter().enumerate() {
        let i = (QX + k) * w + base;
        o[i..i + LANES].copy_from_slice(qk);
    }
}

#[inline(always)]
pub(crate) fn arr(d: &[f32], i: usize) -> [f32; LANES] {
    d[i..i + LANES]
        .try_into()
        .expect("planes are padded to LANES")
}

#[inline(always)]
fn accumulate_chunk(
    o: &mut [f32],
    acc: &mut [f32],
    p: &[f32],
    w: usize,
    base: usize,
    wl: &[f32; LANES],
    apply: &[bool; LANES],
) {
    let mut a = arr(acc, base);
    let oq: [[f32; LANES]; 4] = std::array::from_fn(|k| arr(o, (QX + k) * w + base));
    let pq: [[f32; LANES]; 4] = std::array::from_fn(|k| arr(p, (QX + k) * w + base));
    let mut sign = [1.0f32; LANES];
    for l in 0..LANES {
        let d =
            oq[0][l] * pq[0][l] + oq[1][l] * pq[1][l] + oq[2][l] * pq[2][l] + oq[3][l] * pq[3][l];
        sign[l] = if (a[l] > 0.0) & (d < 0.0) { -1.0 } else { 1.0 };
    }
    for plane in 0..PLANES {
        let i = plane * w + base;
        let mut ov = arr(o, i);
        let pv = arr(p, i);
        if (QX..QX + 4).contains(&plane) {
            for l in 0..LANES {
                let sum = ov[l] + (pv[l] * sign[l]) * wl[l];
                ov[l] = if apply[l] { sum } else { ov[l] };
            }
        } else {
            for l in 0..LANES {
                let sum = ov[l] + pv[l] * wl[l];
                ov[l] = if apply[l] { sum } else { ov[l] };
            }
        }
        o[i..i + LANES].copy_from_slice(&ov);
    }
    for l in 0..LANES {
        let sum = a[l] + wl[l];
        a[l] = if apply[l] { sum } else { a[l] };
    }
    acc[base..base + LANES].copy_from_slice(&a);
}

#[inline(always)]
fn finish_lanes(o: &mut [f32], acc: &mut [f32], rest: &[f32], w: usize) {
    for c in 0..w / LANES {
        let base = c * LANES;
        let a = arr(acc, base);
        let mut wl = [0.0f32; LANES];
        let mut short = [false; LANES];
        for l in 0..LANES {
            short[l] = a[l] < BLEND_THRESHOLD;
            wl[l] = BLEND_THRESHOLD - a[l];
        }
        accumulate_chunk(o, acc, rest, w, base, &wl, &short);
        let a = arr(acc, base);
        let mut inv = [0.0f32; LANES];
        for l in 0..LANES {
            inv[l] = 1.0 / a[l];
        }
        for plane in (TX..TX + 3).chain(SX..SX + 3) {
            let i = plane * w + base;
            let mut v = arr(o, i);
            for l in 0..LANES {
                v[l] *= inv[l];
            }
            o[i..i + LANES].copy_from_slice(&v);
        }
        let mut q: [[f32; LANES]; 4] = std::array::from_fn(|k| arr(o, (QX + k) * w + base));
        normalize_lanes(&mut q);
        store_rotation(o, w, base, &q);
    }
}

/// `out = lerp(out, other, w)` on every joint, as the controller's per-joint pose lerp:
/// rotations by [`crate::lerp_quat`] (shortest arc, normalised), translations and scales by
/// `glam`'s `Vec3::lerp`; `w ≤ 0` leaves `out`, `w ≥ 1` copies `other`.
///
/// # Errors
/// [`AnimError::LengthMismatch`] when the poses have different joint counts.
pub fn lerp_soa(out: &mut PoseSoa, other: &PoseSoa, w: f32) -> Result<(), AnimError> {
    check("lerp planes", out.joints, other.joints)?;
    if w.is_nan() || w <= 0.0 {
        return Ok(());
    }
    if w >= 1.0 {
        out.data.copy_from_slice(&other.data);
        return Ok(());
    }
    lerp_planes(&mut out.data, &other.data, out.width, w);
    Ok(())
}

isa_dispatch! {
    fn lerp_planes(o: &mut [f32], p: &[f32], w: usize, s: f32) {
        let t = 1.0 - s;
        for c in 0..w / LANES {
            let base = c * LANES;
            for plane in (TX..TX + 3).chain(SX..SX + 3) {
                let i = plane * w + base;
                let (a, b) = (arr(o, i), arr(p, i));
                let mut v = [0.0f32; LANES];
                for l in 0..LANES {
                    v[l] = a[l] * t + b[l] * s;
                }
                o[i..i + LANES].copy_from_slice(&v);
            }
            let a: [[f32; LANES]; 4] = std::array::from_fn(|k| arr(o, (QX + k) * w + base));
            let b: [[f32; LANES]; 4] = std::array::from_fn(|k| arr(p, (QX + k) * w + base));
            let mut q = [[0.0f32; LANES]; 4];
            for l in 0..LANES {
                let d = a[0][l] * b[0][l] + a[1][l] * b[1][l] + a[2][l] * b[2][l] + a[3][l] * b[3][l];
                let bias = if d >= 0.0 { 1.0 } else { -1.0 };
                let x = a[0][l] * t + (b[0][l] * bias) * s;
                let y = a[1][l] * t + (b[1][l] * bias) * s;
                let z = a[2][l] * t + (b[2][l] * bias) * s;
                let qw = a[3][l] * t + (b[3][l] * bias) * s;
                q[0][l] = x;
                q[1][l] = y;
                q[2][l] = z;
                q[3][l] = qw;
            }
            normalize_lanes(&mut q);
            store_rotation(o, w, base, &q);
        }
    }
}

/// The local matrices (`T · R · S`, as `glam`'s `Affine3A::from_scale_rotation_translation`)
/// of chunk `c`'s joints: nine planes of the 3×3 part, column by column, then the
/// translation.
#[inline(always)]
pub(crate) fn local_matrices(local: &PoseSoa, c: usize) -> [[f32; LANES]; 12] {
    let w = local.width;
    let v: [[f32; LANES]; PLANES] = std::array::from_fn(|p| arr(&local.data, p * w + c * LANES));
    let mut m = [[0.0f32; LANES]; 12];
    for l in 0..LANES {
        let (x, y, z, qw) = (v[QX][l], v[QX + 1][l], v[QX + 2][l], v[QX + 3][l]);
        let (x2, y2, z2) = (x + x, y + y, z + z);
        let (xx, xy, xz) = (x * x2, x * y2, x * z2);
        let (yy, yz, zz) = (y * y2, y * z2, z * z2);
        let (wx, wy, wz) = (qw * x2, qw * y2, qw * z2);
        let (sx, sy, sz) = (v[SX][l], v[SX + 1][l], v[SX + 2][l]);
        m[0][l] = (1.0 - (yy + zz)) * sx;
        m[1][l] = (xy + wz) * sx;
        m[2][l] = (xz - wy) * sx;
        m[3][l] = (xy - wz) * sy;
        m[4][l] = (1.0 - (xx + zz)) * sy;
        m[5][l] = (yz + wx) * sy;
        m[6][l] = (xz + wy) * sz;
        m[7][l] = (yz - wx) * sz;
        m[8][l] = (1.0 - (xx + yy)) * sz;
        m[9][l] = v[TX][l];
        m[10][l] = v[TX + 1][l];
        m[11][l] = v[TX + 2][l];
    }
    m
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::{
        BlendLayer, Interpolation, NO_PARENT, Track, blend_poses, local_to_model,
        local_to_model_soa, sample_clip,
    };
    use glam::Affine3A;

    /// A small deterministic generator (tests only).
    pub(crate) struct Lcg(pub(crate) u64);
    impl Lcg {
        pub(crate) fn next(&mut self) -> f32 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((self.0 >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        }
        pub(crate) fn quat(&mut self, spread: f32) -> Quat {
            Quat::from_euler(
                glam::EulerRot::XYZ,
                self.next() * spread,
                self.next() * spread,
                self.next() * spread,
            )
        }
    }

    pub(crate) fn skeleton(n: usize, rng: &mut Lcg) -> Skeleton {
        Skeleton::new(
            (0..n).map(|i| format!("j{i}")).collect(),
            (0..n)
                .map(|i| if i == 0 { NO_PARENT } else { (i / 2) as u16 })
                .collect(),
            (0..n)
                .map(|_| Transform {
                    translation: Vec3::new(rng.next(), rng.next(), rng.next()),
                    rotation: rng.quat(1.0),
                    scale: Vec3::ONE,
                })
                .collect(),
        )
        .unwrap()
    }

    /// Rotation tracks on most joints (mostly small steps, a few wide ones that need slerp),
    /// a root translation and a scale track; `times` shared or per track.
    pub(crate) fn clip(n: usize, keys: usize, uniform: bool, rng: &mut Lcg) -> Clip {
        clip_with(n, keys, uniform, false, rng)
    }

    /// `shared`: irregular key times, but the same on every track.
    pub(crate) fn clip_with(
        n: usize,
        keys: usize,
        uniform: bool,
        shared: bool,
        rng: &mut Lcg,
    ) -> Clip {
        let times = |off: f32| -> Vec<f32> {
            (0..keys)
                .map(|k| {
                    let t = k as f32 / 30.0;
                    if uniform {
                        t
                    } else {
                        t + off * (k % 3) as f32 / 100.0
                    }
                })
                .collect()
        };
        let rot = (0..n)
            .filter(|j| j % 5 != 3)
            .map(|j| {
                let mut q = rng.quat(1.0);
                let values = (0..keys)
                    .map(|k| {
                        // Every lane slerps on some intervals (the vector path), a few on others.
                        let step = if k % 17 == 5 || (k + j) % 11 == 0 {
                            0.6
                        } else {
                            0.03
                        };
                        q = (q * rng.quat(step)).normalize();
                        if k % 7 == 0 { -q } else { q }
                    })
                    .collect();
                let off = if uniform {
                    0.0
                } else if shared {
                    1.0
                } else {
                    (j % 4) as f32 * 0.25
                };
                Track::new(j as u16, Interpolation::Linear, times(off), values, 1, "r").unwrap()
            })
            .collect();
        let tra = vec![
            Track::new(
                0,
                Interpolation::Linear,
                times(if shared { 1.0 } else { 0.0 }),
                (0..keys)
                    .map(|_| Vec3::new(rng.next(), rng.next(), rng.next()))
                    .collect(),
                1,
                "t",
            )
            .unwrap(),
        ];
        let sca = vec![
            Track::new(
                (n - 1) as u16,
                Interpolation::Linear,
                times(if shared { 1.0 } else { 0.0 }),
                (0..keys)
                    .map(|_| Vec3::splat(1.0 + 0.1 * rng.next()))
                    .collect(),
                1,
                "s",
            )
            .unwrap(),
        ];
        Clip::new("c".into(), tra, rot, sca, vec![], n, 0).unwrap()
    }

    pub(crate) fn bits(p: &[Transform]) -> Vec<u32> {
        p.iter()
            .flat_map(|t| {
                t.translation
                    .to_array()
                    .into_iter()
                    .chain(t.rotation.to_array())
                    .chain(t.scale.to_array())
            })
            .map(f32::to_bits)
            .collect()
    }

    #[test]
    fn planes_sample_blend_and_fk_to_the_same_bits_as_per_joint_jobs() {
        check_planes_against_per_joint();
    }

    /// The plane jobs against the per-joint jobs, bit for bit (see the test above).
    pub(crate) fn check_planes_against_per_joint() {
        let mut rng = Lcg(7);
        let n = 21;
        let sk = skeleton(n, &mut rng);
        let clips = [
            clip(n, 90, true, &mut rng),
            clip(n, 90, false, &mut rng),
            clip(n, 60, true, &mut rng),
            clip_with(n, 50, false, true, &mut rng),
        ];
        assert!(clips[0].dense.is_some() && clips[2].dense.is_some());
        assert!(
            clips[3].dense.is_some(),
            "shared irregular keys are dense too"
        );
        assert!(clips[1].dense.is_none());
        assert!(
            clips[0].rotations().iter().any(|t| !t.slerp.is_empty()),
            "some intervals need slerp"
        );
        // The per-track layout of the dense clips, as the reference.
        let per_track: Vec<Clip> = clips
            .iter()
            .map(|c| {
                let mut c = c.clone();
                c.dense = None;
                c
            })
            .collect();
        let mut ref_cursors: Vec<_> = clips.iter().map(SamplingCursor::new).collect();
        let mut reference = vec![Transform::IDENTITY; n];
        let rest = PoseSoa::from_pose(sk.rest_pose());
        let mut cursors: Vec<_> = clips.iter().map(SamplingCursor::new).collect();
        let mut soa_cursors = cursors.clone();
        let mut soa: Vec<_> = (0..4).map(|_| PoseSoa::new(n)).collect();
        let mut aos = vec![vec![Transform::IDENTITY; n]; 4];
        let mut scratch = vec![0.0; n];
        let mut soa_scratch = vec![0.0; n.div_ceil(LANES) * LANES];
        let mut blended = vec![Transform::IDENTITY; n];
        let mut blended_soa = PoseSoa::new(n);
        let (mut m1, mut m2) = (vec![Affine3A::IDENTITY; n], vec![glam::Mat4::IDENTITY; n]);
        let root = Affine3A::from_rotation_translation(Quat::from_rotation_y(0.3), Vec3::X);
        let mut out = vec![Transform::IDENTITY; n];
        for step in 0..400 {
            // Forward playback, then jumps, past the end and exactly on keys.
            let t = match step {
                0..200 => step as f32 / 97.0,
                200..300 => ((step * 37) % 101) as f32 / 31.0,
                _ => (step - 300) as f32 / 30.0,
            };
            for i in 0..4 {
                let c = &clips[i];
                sample_clip(c, &sk, t, &mut cursors[i], &mut aos[i], &mut []).unwrap();
                sample_clip_soa(c, &sk, t, &mut soa_cursors[i], &rest, &mut soa[i]).unwrap();
                soa[i].write_to(&mut out).unwrap();
                assert_eq!(bits(&aos[i]), bits(&out), "clip {i} at {t}");
                let r = &per_track[i];
                sample_clip(r, &sk, t, &mut ref_cursors[i], &mut reference, &mut []).unwrap();
                assert_eq!(bits(&reference), bits(&out), "clip {i} at {t}, per-track");
            }
            // Weights with a short total on some steps, so the rest pose fills in.
            let w = [
                0.5,
                0.3 * (step % 3) as f32,
                if step % 4 == 0 { 0.0 } else { 0.02 },
            ];
            let w = if step % 5 == 0 { [0.03, 0.0, 0.04] } else { w };
            let layers: Vec<_> = (0..3)
                .map(|i| BlendLayer {
                    pose: &aos[i],
                    weight: w[i],
                    mask: None,
                })
                .collect();
            blend_poses(&layers, sk.rest_pose(), &mut scratch, &mut blended).unwrap();
            let layers: Vec<_> = (0..3).map(|i| (&soa[i], w[i])).collect();
            blend_soa(&layers, &rest, &mut soa_scratch, &mut blended_soa).unwrap();
            blended_soa.write_to(&mut out).unwrap();
            assert_eq!(bits(&blended), bits(&out), "blend at {t}");
            local_to_model(&sk, &blended, &root, &mut m1).unwrap();
            local_to_model_soa(&sk, &blended_soa, &root, &mut m2).unwrap();
            let m1: Vec<glam::Mat4> = m1.iter().map(|m| glam::Mat4::from(*m)).collect();
            assert_eq!(m1, m2, "fk at {t}");
        }
    }

    #[test]
    fn every_instruction_set_copy_gives_the_same_bits() {
        use crate::isa::{Isa, set_max_isa};
        #[cfg(target_arch = "x86_64")]
        assert!(
            std::arch::is_x86_feature_detected!("avx2"),
            "this test runs the portable and AVX2 copies: run it on a CPU with AVX2"
        );
        for isa in [Isa::Portable, Isa::Avx2] {
            set_max_isa(isa);
            check_planes_against_per_joint();
            crate::sample_blend::tests::check_against_two_steps();
        }
        set_max_isa(Isa::BEST);
    }

    #[test]
    fn plane_lerp_equals_the_per_joint_lerp_bit_for_bit() {
        let mut rng = Lcg(11);
        let n = 19;
        let pose = |rng: &mut Lcg| -> Vec<Transform> {
            (0..n)
                .map(|_| Transform {
                    translation: Vec3::new(rng.next(), rng.next(), rng.next()),
                    rotation: rng.quat(3.0),
                    scale: Vec3::splat(1.0 + 0.2 * rng.next()),
                })
                .collect()
        };
        for w in [-1.0, 0.0, 0.13, 0.5, 0.999, 1.0, 2.0] {
            let (mut a, b) = (pose(&mut rng), pose(&mut rng));
            let mut pa = PoseSoa::from_pose(&a);
            lerp_soa(&mut pa, &PoseSoa::from_pose(&b), w).unwrap();
            for (o, p) in a.iter_mut().zip(&b) {
                if w <= 0.0 {
                    continue;
                }
                if w >= 1.0 {
                    *o = *p;
                    continue;
                }
                o.rotation = o.rotation.lerp(p.rotation, w);
                o.translation = o.translation.lerp(p.translation, w);
                o.scale = o.scale.lerp(p.scale, w);
            }
            let mut out = vec![Transform::IDENTITY; n];
            pa.write_to(&mut out).unwrap();
            assert_eq!(bits(&a), bits(&out), "w {w}");
        }
        assert!(lerp_soa(&mut PoseSoa::new(3), &PoseSoa::new(4), 0.5).is_err());
    }

    #[test]
    fn mismatched_sizes_are_errors() {
        let mut rng = Lcg(3);
        let sk = skeleton(5, &mut rng);
        let c = clip(5, 10, true, &mut rng);
        let mut cur = SamplingCursor::new(&c);
        let rest = PoseSoa::from_pose(sk.rest_pose());
        let mut small = PoseSoa::new(4);
        assert!(sample_clip_soa(&c, &sk, 0.1, &mut cur, &rest, &mut small).is_err());
        let mut out = PoseSoa::new(5);
        let mut bad = SamplingCursor::new(&clip(5, 10, false, &mut rng));
        bad.reset();
        let other = Clip::new("e".into(), vec![], vec![], vec![], vec![], 5, 0).unwrap();
        let mut wrong = SamplingCursor::new(&other);
        assert!(sample_clip_soa(&c, &sk, 0.1, &mut wrong, &rest, &mut out).is_err());
        assert!(blend_soa(&[(&out, 1.0)], &rest, &mut [0.0; 3], &mut small).is_err());
        assert!(blend_soa(&[(&out, 1.0)], &rest, &mut [0.0; 3], &mut out.clone()).is_err());
        let mut m = vec![glam::Mat4::IDENTITY; 4];
        assert!(local_to_model_soa(&sk, &out, &Affine3A::IDENTITY, &mut m).is_err());
    }

    #[test]
    fn round_trips_transforms() {
        let t = Transform {
            translation: Vec3::new(1.0, 2.0, 3.0),
            rotation: Quat::from_rotation_y(0.5),
            scale: Vec3::new(0.5, 1.0, 2.0),
        };
        let mut p = PoseSoa::new(11);
        p.set(9, &t);
        assert_eq!(p.get(9), t);
        assert_eq!(p.get(3), Transform::IDENTITY);
        let mut out = vec![Transform::IDENTITY; 11];
        p.write_to(&mut out).unwrap();
        assert_eq!(out[9], t);
        assert!(p.write_to(&mut out[..3]).is_err());
    }
}
