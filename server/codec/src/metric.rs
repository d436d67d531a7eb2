//! The error metric (as ACL measures it): for every joint, three virtual vertices 3 cm from
//! the joint along its local axes (3 cm in world units, whatever the joint's scale), in world space after FK of the decoded pose, against the
//! same vertices of the original pose.

use rigstream_anim::glam::{DAffine3, DQuat, DVec3};
use rigstream_anim::{NO_PARENT, Transform};

use crate::layout::VIRTUAL_VERTEX_M;

/// Collects per-joint, per-frame errors.
#[derive(Debug, Clone, Default)]
pub struct ErrorStats {
    errors: Vec<f32>,
    root_max: f32,
    orig: Vec<DAffine3>,
    dec: Vec<DAffine3>,
}

/// Summary of an [`ErrorStats`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ErrorSummary {
    /// Largest virtual-vertex error, metres.
    pub max_m: f32,
    /// 99th percentile over joints and frames, metres.
    pub p99_m: f32,
    /// Largest error of a root joint's position, metres.
    pub root_max_m: f32,
    /// Joint-frames measured.
    pub samples: usize,
}

/// A transform in f64, so the metric measures the codec and not its own rounding.
fn affine64(t: &Transform) -> DAffine3 {
    DAffine3::from_scale_rotation_translation(
        t.scale.as_dvec3(),
        DQuat::from_xyzw(
            f64::from(t.rotation.x),
            f64::from(t.rotation.y),
            f64::from(t.rotation.z),
            f64::from(t.rotation.w),
        )
        .normalize(),
        t.translation.as_dvec3(),
    )
}

fn fk(parents: &[u16], world: &Transform, local: &[Transform], out: &mut Vec<DAffine3>) {
    out.clear();
    let w = affine64(world);
    for (j, t) in local.iter().enumerate() {
        let m = if parents[j] == NO_PARENT {
            w * affine64(t)
        } else {
            out[parents[j] as usize] * affine64(t)
        };
        out.push(m);
    }
}

impl ErrorStats {
    /// Empty statistics.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds one frame: `parents` of the skeleton, the original and decoded world and local
    /// transforms.
    pub fn add(
        &mut self,
        parents: &[u16],
        world: (&Transform, &Transform),
        local: (&[Transform], &[Transform]),
    ) {
        fk(parents, world.0, local.0, &mut self.orig);
        fk(parents, world.1, local.1, &mut self.dec);
        for (j, (o, d)) in self.orig.iter().zip(&self.dec).enumerate() {
            let mut e = 0f64;
            let r = f64::from(VIRTUAL_VERTEX_M);
            for axis in [DVec3::X, DVec3::Y, DVec3::Z] {
                // 3 cm along the joint's axis in world units, whatever the joint's scale.
                let vo = o.translation + o.transform_vector3(axis).normalize_or_zero() * r;
                let vd = d.translation + d.transform_vector3(axis).normalize_or_zero() * r;
                e = e.max((vo - vd).length());
            }
            self.errors.push(e as f32);
            if parents[j] == NO_PARENT {
                let r = (o.translation - d.translation).length() as f32;
                self.root_max = self.root_max.max(r);
            }
        }
    }

    /// Largest error per joint so far.
    pub fn per_joint_max(&self, joints: usize) -> Vec<f32> {
        let mut m = vec![0f32; joints];
        for (i, e) in self.errors.iter().enumerate() {
            m[i % joints] = m[i % joints].max(*e);
        }
        m
    }

    /// Max, p99 and root error so far.
    pub fn summary(&self) -> ErrorSummary {
        let mut e = self.errors.clone();
        e.sort_by(f32::total_cmp);
        let p99 = if e.is_empty() {
            0.0
        } else {
            e[((e.len() - 1) as f64 * 0.99).round() as usize]
        };
        ErrorSummary {
            max_m: e.last().copied().unwrap_or(0.0),
            p99_m: p99,
            root_max_m: self.root_max,
            samples: e.len(),
        }
    }
}
