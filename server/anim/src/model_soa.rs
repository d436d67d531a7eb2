//! Model-space matrices and skinning palettes as [`Mat4`]s, from poses in planes: the
//! forward-kinematics and palette stages of the fast path.
//!
//! A [`Mat4`] column is one SIMD register (the affine's basis column or translation, with
//! `w` 0 or 1), so a product is three broadcast-multiply-adds per column and the results
//! store as they are: this is the layout GPUs take and the one the renderer uploads.
//! [`local_to_model_soa`] reads the local matrices straight from planes (each element is a
//! broadcast load, no transposition), and [`skinning_palette_mat4`] reads the inverse binds
//! the same way.
//!
//! Both compute exactly what [`crate::local_to_model`] and [`crate::skinning_palette`]
//! compute (`glam`'s `Affine3A * Affine3A` operation order, no fused multiply-add), so every
//! path gives the same bits (tested). On x86-64 CPUs with AVX2 the products run on SSE
//! registers with broadcast loads; elsewhere they run through the same four-lane columns as
//! the per-joint jobs.

// Lane loops index several parallel arrays by lane on purpose.
#![allow(clippy::needless_range_loop)]

use glam::{Affine3A, Mat4};

use crate::columns::Columns;
use crate::dense_keys::LANES;
use crate::error::check;
use crate::pose_soa::local_matrices;
use crate::{AnimError, NO_PARENT, PoseSoa, Skeleton, Skin};

/// [`crate::local_to_model`] from planes, into 4×4 matrices (last row `0 0 0 1`):
/// `out[j] = out[parent(j)] · local[j]`, roots multiplied by `root`.
///
/// # Errors
/// [`AnimError::LengthMismatch`] when `local` or `out` does not have one entry per joint.
pub fn local_to_model_soa(
    skeleton: &Skeleton,
    local: &PoseSoa,
    root: &Affine3A,
    out: &mut [Mat4],
) -> Result<(), AnimError> {
    let n = skeleton.joint_count();
    check("local pose planes", n, local.joint_count())?;
    check("model output", n, out.len())?;
    #[cfg(target_arch = "x86_64")]
    if crate::isa::allowed(crate::isa::Isa::Avx2) && std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: `x86::fk` only needs the CPU to support AVX2, checked on this line.
        #[allow(unsafe_code)]
        unsafe {
            x86::fk(skeleton.parents(), skeleton.fk_order(), local, root, out)
        };
        return Ok(());
    }
    fk_portable(skeleton.parents(), local, root, out);
    Ok(())
}

/// [`crate::skinning_palette`] from 4×4 model matrices into 4×4 skinning matrices:
/// `out[i] = model[skin.joints[i]] · inverse_bind[i]` (the inverse bind's last row is taken
/// as `0 0 0 1`, as [`crate::palette::affine_of`] does).
///
/// # Errors
/// [`AnimError::LengthMismatch`] when `out` does not have one entry per skin joint,
/// [`AnimError::IndexOutOfRange`] when the skin names a joint past `model`.
pub fn skinning_palette_mat4(
    skin: &Skin,
    model: &[Mat4],
    out: &mut [Mat4],
) -> Result<(), AnimError> {
    crate::palette::validate(skin, model.len(), out.len())?;
    #[cfg(target_arch = "x86_64")]
    if crate::isa::allowed(crate::isa::Isa::Avx2) && std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: `x86::palette` only needs the CPU to support AVX2, checked on this line.
        #[allow(unsafe_code)]
        unsafe {
            x86::palette(skin, model, out)
        };
        return Ok(());
    }
    palette_portable(skin, model, out);
    Ok(())
}

/// Joints per FK window: [`local_to_model_soa`] computes the local matrices of this many
/// joints at a time (on the stack), then combines them in [`fk_order`].
const FK_WINDOW: usize = 128;

/// The order [`local_to_model_soa`] visits joints in: window by window ([`FK_WINDOW`]
/// joints in index order), and by depth within a window, so consecutive joints rarely
/// depend on each other and their products overlap in the CPU instead of waiting for the
/// parent's (a depth-first order makes each joint wait for the previous one). Parents still
/// come first: a parent has a smaller index, so it is in an earlier window or at a smaller
/// depth in the same one.
pub(crate) fn fk_order(parents: &[u16]) -> Vec<u16> {
    let mut depth = vec![0u16; parents.len()];
    for j in 0..parents.len() {
        let p = parents[j];
        if p != NO_PARENT && (p as usize) < j {
            depth[j] = depth[p as usize] + 1;
        }
    }
    let mut order: Vec<u16> = (0..parents.len() as u16).collect();
    order.sort_by_key(|&j| (j as usize / FK_WINDOW, depth[j as usize], j));
    order
}

fn fk_portable(parents: &[u16], local: &PoseSoa, root: &Affine3A, out: &mut [Mat4]) {
    let n = parents.len();
    let root = Columns::from_affine(root);
    for c in 0..local.width() / LANES {
        let m = local_matrices(local, c);
        for l in 0..LANES.min(n - c * LANES) {
            let j = c * LANES + l;
            let col = |i: usize| [m[3 * i][l], m[3 * i + 1][l], m[3 * i + 2][l]];
            let local = Columns::from_cols(col(0), col(1), col(2), col(3));
            let p = parents[j];
            let parent = if p == NO_PARENT {
                root
            } else {
                Columns::from_affine(&Affine3A::from_mat4(out[p as usize]))
            };
            out[j] = Mat4::from(parent.mul(&local).to_affine());
        }
    }
}

fn palette_portable(skin: &Skin, model: &[Mat4], out: &mut [Mat4]) {
    for ((o, &j), ibm) in out.iter_mut().zip(&skin.joints).zip(&skin.inverse_bind) {
        let m = Columns::from_affine(&Affine3A::from_mat4(model[j as usize]));
        *o = Mat4::from(
            m.mul(&Columns::from_affine(&Affine3A::from_mat4(*ibm)))
                .to_affine(),
        );
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::{
        __m128, _mm_add_ps, _mm_broadcast_ss, _mm_mul_ps, _mm_set_ps, _mm_setr_ps,
    };

    use glam::{Affine3A, Mat4, Vec4};

    use super::FK_WINDOW;
    use crate::dense_keys::LANES;
    use crate::pose_soa::local_matrices;
    use crate::{NO_PARENT, PoseSoa, Skin};

    /// `glam`'s `Mat3A * Vec3A` of parent columns `p` and the column whose three elements
    /// are at `e0`, `e1`, `e2`: `(p.x·e0 + p.y·e1) + p.z·e2`.
    macro_rules! rotate {
        ($p:expr, $e0:expr, $e1:expr, $e2:expr) => {
            _mm_add_ps(
                _mm_add_ps(
                    _mm_mul_ps($p[0], _mm_broadcast_ss($e0)),
                    _mm_mul_ps($p[1], _mm_broadcast_ss($e1)),
                ),
                _mm_mul_ps($p[2], _mm_broadcast_ss($e2)),
            )
        };
    }

    /// A column as a register.
    macro_rules! load {
        ($v:expr) => {{
            let v: Vec4 = $v;
            _mm_set_ps(v.w, v.z, v.y, v.x)
        }};
    }

    /// The four columns of an affine product into a [`Mat4`]. Their `w` lanes hold ±0 (basis
    /// columns) and 1 (translation) already, for finite inputs; adding `(-0, -0, -0, +0)`
    /// turns a -0 there into +0 and leaves every other lane as it is (`x + -0 = x` for every
    /// `x`), so the result is `Mat4::from(Affine3A)` to the bit, stored as four vectors.
    macro_rules! store {
        ($x:expr, $y:expr, $z:expr, $t:expr) => {{
            let w = _mm_setr_ps(-0.0, -0.0, -0.0, 0.0);
            let col = |v: __m128| Vec4::from_array(bytemuck::cast(_mm_add_ps(v, w)));
            Mat4::from_cols(col($x), col($y), col($z), col($t))
        }};
    }

    /// See [`super::local_to_model_soa`].
    #[target_feature(enable = "avx2")]
    pub(super) fn fk(
        parents: &[u16],
        order: &[u16],
        local: &PoseSoa,
        root: &Affine3A,
        out: &mut [Mat4],
    ) {
        let n = parents.len();
        let r = Mat4::from(*root);
        let root = [
            load!(r.x_axis),
            load!(r.y_axis),
            load!(r.z_axis),
            load!(r.w_axis),
        ];
        const CHUNKS: usize = FK_WINDOW / LANES;
        let mut next = 0;
        let mut m = [[[0.0f32; LANES]; 12]; CHUNKS];
        for first in (0..local.width() / LANES).step_by(CHUNKS) {
            let chunks = CHUNKS.min(local.width() / LANES - first);
            for (i, mi) in m.iter_mut().take(chunks).enumerate() {
                *mi = local_matrices(local, first + i);
            }
            let end = n.min((first + chunks) * LANES);
            while let Some(&j) = order.get(next).filter(|&&j| (j as usize) < end) {
                next += 1;
                let j = j as usize;
                let (m, l) = (&m[j / LANES - first], j % LANES);
                let p = parents[j];
                let pc = if p == NO_PARENT {
                    root
                } else {
                    let q = &out[p as usize];
                    [
                        load!(q.x_axis),
                        load!(q.y_axis),
                        load!(q.z_axis),
                        load!(q.w_axis),
                    ]
                };
                let x = rotate!(pc, &m[0][l], &m[1][l], &m[2][l]);
                let y = rotate!(pc, &m[3][l], &m[4][l], &m[5][l]);
                let z = rotate!(pc, &m[6][l], &m[7][l], &m[8][l]);
                let t = _mm_add_ps(rotate!(pc, &m[9][l], &m[10][l], &m[11][l]), pc[3]);
                out[j] = store!(x, y, z, t);
            }
        }
    }

    /// See [`super::skinning_palette_mat4`].
    #[target_feature(enable = "avx2")]
    pub(super) fn palette(skin: &Skin, model: &[Mat4], out: &mut [Mat4]) {
        for ((o, &j), b) in out.iter_mut().zip(&skin.joints).zip(&skin.inverse_bind) {
            let q = &model[j as usize];
            let mc = [
                load!(q.x_axis),
                load!(q.y_axis),
                load!(q.z_axis),
                load!(q.w_axis),
            ];
            let x = rotate!(mc, &b.x_axis.x, &b.x_axis.y, &b.x_axis.z);
            let y = rotate!(mc, &b.y_axis.x, &b.y_axis.y, &b.y_axis.z);
            let z = rotate!(mc, &b.z_axis.x, &b.z_axis.y, &b.z_axis.z);
            let t = _mm_add_ps(rotate!(mc, &b.w_axis.x, &b.w_axis.y, &b.w_axis.z), mc[3]);
            *o = store!(x, y, z, t);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Transform, local_to_model, skinning_palette};
    use glam::{Quat, Vec3};

    fn rig() -> (Skeleton, Vec<Transform>, Skin) {
        // More than one FK window, with branches and long chains.
        let n = 300;
        let pose: Vec<Transform> = (0..n)
            .map(|j| {
                let f = j as f32;
                Transform {
                    translation: Vec3::new(0.1 * f, -0.3 + 0.05 * f, 0.7 - 0.02 * f),
                    rotation: Quat::from_euler(glam::EulerRot::XYZ, 0.3 * f, -0.11 * f, 0.7),
                    scale: Vec3::new(1.0 + 0.001 * f, 0.9, 1.1 - 0.001 * f),
                }
            })
            .collect();
        let sk = Skeleton::new(
            (0..n).map(|i| format!("j{i}")).collect(),
            (0..n)
                .map(|i| {
                    if i == 0 {
                        NO_PARENT
                    } else {
                        ((i - 1) / 2) as u16
                    }
                })
                .collect(),
            pose.clone(),
        )
        .unwrap();
        let mut model = vec![Affine3A::IDENTITY; n];
        local_to_model(&sk, &pose, &Affine3A::IDENTITY, &mut model).unwrap();
        let skin = Skin {
            name: None,
            // Out of order and with a repeat, as skins may be.
            joints: (0..n as u16).rev().chain([3]).collect(),
            inverse_bind: (0..n)
                .rev()
                .chain([3])
                .map(|j| Mat4::from(model[j].inverse()) * Mat4::from_rotation_x(0.01 * j as f32))
                .collect(),
        };
        (sk, pose, skin)
    }

    type Fk = fn(&Skeleton, &PoseSoa, &Affine3A, &mut [Mat4]);
    type Palette = fn(&Skin, &[Mat4], &mut [Mat4]);

    fn check_paths(fk: Fk, pal: Palette) {
        let (sk, pose, skin) = rig();
        let n = pose.len();
        let root = Affine3A::from_scale_rotation_translation(
            Vec3::new(1.0, 1.2, 0.8),
            Quat::from_rotation_y(0.3),
            Vec3::new(1.0, -2.0, 0.5),
        );
        let mut reference = vec![Affine3A::IDENTITY; n];
        local_to_model(&sk, &pose, &root, &mut reference).unwrap();
        let mut model = vec![Mat4::ZERO; n];
        fk(&sk, &PoseSoa::from_pose(&pose), &root, &mut model);
        let expected: Vec<Mat4> = reference.iter().map(|m| Mat4::from(*m)).collect();
        assert!(
            model.iter().all(|m| m.is_finite()),
            "a well-conditioned rig"
        );
        assert_eq!(bits(&model), bits(&expected), "model matrices");
        let mut ref_pal = vec![Affine3A::IDENTITY; skin.joints.len()];
        skinning_palette(&skin, &reference, &mut ref_pal).unwrap();
        let mut out = vec![Mat4::ZERO; skin.joints.len()];
        pal(&skin, &model, &mut out);
        let expected: Vec<Mat4> = ref_pal.iter().map(|m| Mat4::from(*m)).collect();
        for (i, (a, b)) in out.iter().zip(&expected).enumerate() {
            assert_eq!(
                bits(&[*a]),
                bits(&[*b]),
                "palette entry {i}: {a} against {b}"
            );
        }
    }

    fn bits(m: &[Mat4]) -> Vec<u32> {
        m.iter()
            .flat_map(|m| m.to_cols_array())
            .map(f32::to_bits)
            .collect()
    }

    #[test]
    fn portable_path_equals_the_per_joint_jobs_bit_for_bit() {
        check_paths(
            |s, l, r, o| fk_portable(s.parents(), l, r, o),
            palette_portable,
        );
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn avx2_path_equals_the_per_joint_jobs_bit_for_bit() {
        assert!(
            std::arch::is_x86_feature_detected!("avx2"),
            "this test needs an x86-64 CPU with AVX2"
        );
        fn fk(s: &Skeleton, l: &PoseSoa, r: &Affine3A, o: &mut [Mat4]) {
            // SAFETY: AVX2 is present (asserted above).
            #[allow(unsafe_code)]
            unsafe {
                x86::fk(s.parents(), s.fk_order(), l, r, o)
            }
        }
        fn pal(s: &Skin, m: &[Mat4], o: &mut [Mat4]) {
            // SAFETY: AVX2 is present (asserted above).
            #[allow(unsafe_code)]
            unsafe {
                x86::palette(s, m, o)
            }
        }
        check_paths(fk, pal);
    }

    #[test]
    fn fk_order_visits_every_joint_once_parents_first() {
        let (sk, _, _) = rig();
        let order = sk.fk_order();
        let mut seen = vec![false; sk.joint_count()];
        for &j in order {
            let p = sk.parents()[j as usize];
            assert!(
                p == NO_PARENT || seen[p as usize],
                "joint {j} before its parent {p}"
            );
            assert!(!seen[j as usize], "joint {j} twice");
            seen[j as usize] = true;
        }
        assert!(seen.iter().all(|&s| s));
        // Windows in index order, depth order inside each.
        let depth = |j: u16| {
            let (mut d, mut p) = (0, sk.parents()[j as usize]);
            while p != NO_PARENT {
                d += 1;
                p = sk.parents()[p as usize];
            }
            d
        };
        let key = |j: u16| (j as usize / FK_WINDOW, depth(j));
        assert!(order.windows(2).all(|w| key(w[0]) <= key(w[1])));
        assert!(sk.joint_count() > FK_WINDOW, "the rig spans windows");
    }

    #[test]
    fn mismatched_sizes_are_errors() {
        let (sk, pose, skin) = rig();
        let local = PoseSoa::from_pose(&pose);
        let mut short = vec![Mat4::IDENTITY; pose.len() - 1];
        assert!(local_to_model_soa(&sk, &local, &Affine3A::IDENTITY, &mut short).is_err());
        let model = vec![Mat4::IDENTITY; pose.len()];
        assert!(skinning_palette_mat4(&skin, &model, &mut short).is_err());
        assert!(
            skinning_palette_mat4(
                &skin,
                &model[..3],
                &mut vec![Mat4::IDENTITY; skin.joints.len()]
            )
            .is_err()
        );
    }
}
