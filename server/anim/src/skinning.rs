//! CPU skinning reference: rigid, linear blend (any number of influences up to 8) and dual
//! quaternion skinning. The GPU paths are checked against these.

use glam::{Affine3A, Mat3A, Quat, Vec3, Vec3A};

use crate::error::check;
use crate::{AnimError, DualQuat, Influences};

/// Which skinning method to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SkinningMethod {
    /// Linear blend skinning: `v' = Σ wᵢ·Mᵢ·v`.
    #[default]
    Linear,
    /// Dual quaternion skinning: blend unit dual quaternions, then transform (no candy-wrapper
    /// collapse on twisting joints; rigid transforms only).
    DualQuaternion,
    /// One joint per vertex: the largest-weight influence only, at weight 1.
    Rigid,
}

/// Skins positions (and normals, if given) with linear blend skinning.
///
/// Normals are transformed by the cofactor of the blended matrix (correct under non-uniform
/// scale) and renormalised. `normals_in`/`normals_out` may be empty.
///
/// # Errors
/// [`AnimError::LengthMismatch`] for buffers of the wrong size, [`AnimError::IndexOutOfRange`]
/// for an influence naming a joint past the palette.
pub fn skin_linear(
    influences: &Influences,
    palette: &[Affine3A],
    positions_in: &[Vec3],
    normals_in: &[Vec3],
    positions_out: &mut [Vec3],
    normals_out: &mut [Vec3],
) -> Result<(), AnimError> {
    let buffers = Buffers::new(positions_in, normals_in, positions_out, normals_out);
    skin_vertices(influences, palette.len(), buffers, |js, ws| {
        let mut m = Affine3A::ZERO;
        for (j, &w) in js.iter().zip(ws) {
            if w != 0.0 {
                let p = &palette[*j as usize];
                m.matrix3 += p.matrix3 * w;
                m.translation += p.translation * w;
            }
        }
        m
    })
}

/// Skins with one joint per vertex: the influence with the largest weight.
///
/// # Errors
/// As [`skin_linear`].
pub fn skin_rigid(
    influences: &Influences,
    palette: &[Affine3A],
    positions_in: &[Vec3],
    normals_in: &[Vec3],
    positions_out: &mut [Vec3],
    normals_out: &mut [Vec3],
) -> Result<(), AnimError> {
    let buffers = Buffers::new(positions_in, normals_in, positions_out, normals_out);
    skin_vertices(influences, palette.len(), buffers, |js, ws| {
        let best = (0..ws.len()).fold(0, |b, i| if ws[i] > ws[b] { i } else { b });
        palette[js[best] as usize]
    })
}

/// Skins with dual quaternions: weights blend the palette's dual quaternions (each flipped
/// into the first influence's hemisphere), the sum is normalised and applied.
///
/// # Errors
/// As [`skin_linear`].
pub fn skin_dual_quat(
    influences: &Influences,
    palette: &[DualQuat],
    positions_in: &[Vec3],
    normals_in: &[Vec3],
    positions_out: &mut [Vec3],
    normals_out: &mut [Vec3],
) -> Result<(), AnimError> {
    let buffers = Buffers::new(positions_in, normals_in, positions_out, normals_out);
    skin_vertices(influences, palette.len(), buffers, |js, ws| {
        let pivot = palette[js[0] as usize].real;
        let mut real = Quat::from_xyzw(0.0, 0.0, 0.0, 0.0);
        let mut dual = real;
        for (j, &w) in js.iter().zip(ws) {
            if w != 0.0 {
                let dq = &palette[*j as usize];
                let w = if dq.real.dot(pivot) < 0.0 { -w } else { w };
                real += dq.real * w;
                dual += dq.dual * w;
            }
        }
        let len = real.length();
        DualQuat {
            real: real / len,
            dual: dual / len,
        }
    })
}

/// The vertex buffers of one skinning call: bind-pose positions and normals in, skinned ones
/// out (the normals may be empty).
struct Buffers<'a> {
    positions_in: &'a [Vec3],
    normals_in: &'a [Vec3],
    positions_out: &'a mut [Vec3],
    normals_out: &'a mut [Vec3],
}

impl<'a> Buffers<'a> {
    fn new(
        positions_in: &'a [Vec3],
        normals_in: &'a [Vec3],
        positions_out: &'a mut [Vec3],
        normals_out: &'a mut [Vec3],
    ) -> Self {
        Self {
            positions_in,
            normals_in,
            positions_out,
            normals_out,
        }
    }
}

/// What a vertex's influences blend into: something that moves its position and its normal.
trait VertexTransform {
    /// The skinned position.
    fn point(&self, p: Vec3) -> Vec3;
    /// The skinned normal, unit length (zero where it degenerates).
    fn normal(&self, n: Vec3) -> Vec3;
}

impl VertexTransform for Affine3A {
    #[inline]
    fn point(&self, p: Vec3) -> Vec3 {
        self.transform_point3(p)
    }

    #[inline]
    fn normal(&self, n: Vec3) -> Vec3 {
        transform_normal(&self.matrix3, n)
    }
}

impl VertexTransform for DualQuat {
    #[inline]
    fn point(&self, p: Vec3) -> Vec3 {
        self.transform_point(p)
    }

    #[inline]
    fn normal(&self, n: Vec3) -> Vec3 {
        (self.real * n).normalize_or_zero()
    }
}

/// The loop every skinning method shares: checks the buffers against the influences and a
/// palette of `palette_len` entries, then per vertex `blend`s its joints and weights (one
/// `per_vertex` slice of each) into a transform and applies it to the position and, when
/// normals are given, the normal.
#[inline]
fn skin_vertices<T: VertexTransform>(
    influences: &Influences,
    palette_len: usize,
    b: Buffers<'_>,
    blend: impl Fn(&[u16], &[f32]) -> T,
) -> Result<(), AnimError> {
    validate(influences, palette_len, &b)?;
    let k = influences.per_vertex();
    let with_normals = !b.normals_in.is_empty();
    for v in 0..b.positions_in.len() {
        let js = &influences.joints()[v * k..v * k + k];
        let ws = &influences.weights()[v * k..v * k + k];
        let m = blend(js, ws);
        b.positions_out[v] = m.point(b.positions_in[v]);
        if with_normals {
            b.normals_out[v] = m.normal(b.normals_in[v]);
        }
    }
    Ok(())
}

#[inline]
fn transform_normal(m: &Mat3A, n: Vec3) -> Vec3 {
    // Cofactor matrix = det · inverse-transpose; the direction is what matters.
    let (c0, c1, c2) = (m.x_axis, m.y_axis, m.z_axis);
    let cof = Mat3A::from_cols(c1.cross(c2), c2.cross(c0), c0.cross(c1));
    let det = c0.dot(c1.cross(c2));
    let r: Vec3A = cof * Vec3A::from(n);
    let r = if det < 0.0 { -r } else { r };
    Vec3::from(r).normalize_or_zero()
}

/// One position (and normal, when given) per vertex in and out, and every influence's joint
/// inside the palette.
fn validate(influences: &Influences, palette_len: usize, b: &Buffers<'_>) -> Result<(), AnimError> {
    let n = influences.vertex_count();
    check("input positions", n, b.positions_in.len())?;
    check("output positions", n, b.positions_out.len())?;
    if !b.normals_in.is_empty() {
        check("input normals", n, b.normals_in.len())?;
        check("output normals", n, b.normals_out.len())?;
    }
    if let Some(&j) = influences
        .joints()
        .iter()
        .find(|&&j| j as usize >= palette_len)
    {
        return Err(AnimError::IndexOutOfRange {
            what: "palette joint",
            index: j as usize,
            len: palette_len,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn two_joint_palette(angle: f32) -> Vec<Affine3A> {
        vec![
            Affine3A::IDENTITY,
            Affine3A::from_rotation_translation(
                Quat::from_rotation_z(angle),
                Vec3::new(0.0, 0.0, 0.0),
            ),
        ]
    }

    #[test]
    fn full_weight_on_one_joint_is_that_joints_transform() {
        let inf = Influences::new(4, vec![1, 0, 0, 0], vec![1.0, 0.0, 0.0, 0.0], 1, 2).unwrap();
        let pal = two_joint_palette(std::f32::consts::FRAC_PI_2);
        let mut out = [Vec3::ZERO];
        let mut nout = [Vec3::ZERO];
        skin_linear(&inf, &pal, &[Vec3::X], &[Vec3::X], &mut out, &mut nout).unwrap();
        assert!((out[0] - Vec3::Y).length() < 1e-6);
        assert!((nout[0] - Vec3::Y).length() < 1e-6);
    }

    #[test]
    fn weights_not_summing_to_one_are_renormalised() {
        let a = Influences::new(4, vec![0, 1, 0, 0], vec![0.2, 0.2, 0.0, 0.0], 1, 2).unwrap();
        let b = Influences::new(4, vec![0, 1, 0, 0], vec![0.5, 0.5, 0.0, 0.0], 1, 2).unwrap();
        assert_eq!(a.weights(), b.weights());
    }

    #[test]
    fn eight_influences_equal_four_when_extra_weights_are_zero() {
        let pal = vec![
            Affine3A::from_translation(Vec3::X),
            Affine3A::from_translation(Vec3::Y),
            Affine3A::from_translation(Vec3::Z),
        ];
        let i4 = Influences::new(4, vec![0, 1, 2, 0], vec![0.5, 0.25, 0.25, 0.0], 1, 3).unwrap();
        let i8 = Influences::new(
            8,
            vec![0, 1, 2, 0, 0, 0, 0, 0],
            vec![0.5, 0.25, 0.25, 0.0, 0.0, 0.0, 0.0, 0.0],
            1,
            3,
        )
        .unwrap();
        let (mut a, mut b) = ([Vec3::ZERO], [Vec3::ZERO]);
        skin_linear(&i4, &pal, &[Vec3::ZERO], &[], &mut a, &mut []).unwrap();
        skin_linear(&i8, &pal, &[Vec3::ZERO], &[], &mut b, &mut []).unwrap();
        assert_eq!(a, b);
        assert!((a[0] - Vec3::new(0.5, 0.25, 0.25)).length() < 1e-6);
    }

    #[test]
    fn dual_quat_keeps_volume_where_linear_collapses() {
        // A 180-degree twist split half/half: LBS collapses the point onto the axis, DQS keeps
        // its distance from the axis.
        let pal = vec![
            Affine3A::IDENTITY,
            Affine3A::from_quat(Quat::from_rotation_x(std::f32::consts::PI * 0.999)),
        ];
        let dq: Vec<DualQuat> = pal.iter().map(DualQuat::from_affine).collect();
        let inf = Influences::new(4, vec![0, 1, 0, 0], vec![0.5, 0.5, 0.0, 0.0], 1, 2).unwrap();
        let p = [Vec3::new(0.0, 1.0, 0.0)];
        let (mut lbs, mut dqs) = ([Vec3::ZERO], [Vec3::ZERO]);
        skin_linear(&inf, &pal, &p, &[], &mut lbs, &mut []).unwrap();
        skin_dual_quat(&inf, &dq, &p, &[], &mut dqs, &mut []).unwrap();
        assert!(lbs[0].length() < 0.01);
        assert!((dqs[0].length() - 1.0).abs() < 1e-4);
    }

    #[test]
    fn rigid_uses_heaviest_joint() {
        let pal = two_joint_palette(std::f32::consts::FRAC_PI_2);
        let inf = Influences::new(4, vec![0, 1, 0, 0], vec![0.3, 0.7, 0.0, 0.0], 1, 2).unwrap();
        let mut out = [Vec3::ZERO];
        skin_rigid(&inf, &pal, &[Vec3::X], &[], &mut out, &mut []).unwrap();
        assert!((out[0] - Vec3::Y).length() < 1e-6);
    }

    #[test]
    fn bad_inputs_are_errors_not_panics() {
        assert!(Influences::new(4, vec![5, 0, 0, 0], vec![1.0, 0.0, 0.0, 0.0], 1, 2).is_err());
        assert!(Influences::new(4, vec![0; 4], vec![f32::NAN, 0.0, 0.0, 0.0], 1, 2).is_err());
        assert!(Influences::new(9, vec![0; 9], vec![0.1; 9], 1, 2).is_err());
        let inf = Influences::new(4, vec![1, 0, 0, 0], vec![1.0, 0.0, 0.0, 0.0], 1, 2).unwrap();
        let mut out = [Vec3::ZERO];
        assert!(
            skin_linear(
                &inf,
                &[Affine3A::IDENTITY],
                &[Vec3::X],
                &[],
                &mut out,
                &mut []
            )
            .is_err()
        );
    }
}
