//! The shapes stage: a capsule per body, fitted to the skin vertices the body carries where
//! it has enough of them, else laid along its bone, and each body's bone direction for the
//! joint frames.

use rigstream_anim::glam::{Quat, Vec3};

use super::Builder;
use crate::profile::Role;

/// A capsule in model space.
struct Capsule {
    /// The axis (unit).
    axis: Vec3,
    center: Vec3,
    half_height: f32,
    radius: f32,
    /// Whether skin vertices (true) or the bone (false) sized it.
    from_mesh: bool,
}

impl Builder<'_> {
    /// Every body's capsule in its lead joint's frame (an override's radius where it names
    /// one, at least 0.5 % of the rig's size), and its bone's direction.
    pub(super) fn fit_shapes(&mut self) {
        let per_body = self.points_per_body();
        let (pos, rot) = (&self.rig.pos, &self.rig.rot);
        let min_size = 0.005 * self.rig.extent;
        for (b, pts) in per_body.iter().enumerate() {
            let lead_j = self.bodies[b].lead as usize;
            let end = self.bone_end(b);
            let capsule = if pts.len() >= 12 {
                capsule_from_points(pts)
            } else {
                self.capsule_from_bone(b, end)
            };
            let inv = rot[lead_j].inverse();
            let fixed_radius = self.overrides.radius_m.get(&self.bodies[b].name).copied();
            let body = &mut self.bodies[b];
            body.radius = fixed_radius.unwrap_or(capsule.radius).max(min_size);
            body.half_height = capsule.half_height;
            body.shape_offset = inv * (capsule.center - pos[lead_j]);
            body.shape_rotation =
                Quat::from_rotation_arc(Vec3::Y, (inv * capsule.axis).normalize());
            body.from_mesh = capsule.from_mesh;
            self.bones
                .push((end - pos[lead_j]).normalize_or(capsule.axis));
        }
    }

    /// The skin vertices each body carries (by their heaviest joint).
    fn points_per_body(&self) -> Vec<Vec<Vec3>> {
        let mut per_body: Vec<Vec<Vec3>> = vec![Vec::new(); self.bodies.len()];
        for (p, j) in &self.input.points {
            if let Some(Some(b)) = self.body_of_joint.get(*j as usize) {
                per_body[*b as usize].push(*p);
            }
        }
        per_body
    }

    /// The bone's far end: the one child body, the head/spine child of a branching (else its
    /// largest child), else the farthest joint the body carries.
    fn bone_end(&self, b: usize) -> Vec3 {
        let bodies = &self.bodies;
        let pos = &self.rig.pos;
        let kids: Vec<usize> = (0..bodies.len())
            .filter(|&c| bodies[c].parent == Some(b as u16))
            .collect();
        match kids.len() {
            1 => pos[bodies[kids[0]].lead as usize],
            0 => self.rig.farthest_joint(&bodies[b]),
            _ => {
                let pick = kids
                    .iter()
                    .copied()
                    .find(|&c| matches!(bodies[c].role, Role::Spine | Role::Chest | Role::Head))
                    .unwrap_or_else(|| {
                        *kids
                            .iter()
                            .max_by_key(|&&c| self.rig.size[bodies[c].lead as usize])
                            .unwrap_or(&kids[0])
                    });
                pos[bodies[pick].lead as usize]
            }
        }
    }

    /// A capsule from the lead joint to `end` (the pelvis: between the thighs, lifted half
    /// way to the pelvis joint), its radius the role's fraction of the rig's size.
    fn capsule_from_bone(&self, b: usize, end: Vec3) -> Capsule {
        let pos = &self.rig.pos;
        let (role, lead_j) = (self.bodies[b].role, self.bodies[b].lead as usize);
        let (p0, p1) = if role == Role::Pelvis && self.thighs.len() == 2 {
            let (a, c) = (pos[self.thighs[0].0], pos[self.thighs[1].0]);
            let lift = (pos[lead_j].y - (a.y + c.y) * 0.5).max(0.0);
            (a + Vec3::Y * lift * 0.5, c + Vec3::Y * lift * 0.5)
        } else {
            (pos[lead_j], end)
        };
        let extent = self.rig.extent;
        let r = role.radius_fraction() * extent;
        let d = p1 - p0;
        let len = d.length();
        Capsule {
            axis: if len > 1e-6 { d / len } else { Vec3::Y },
            center: (p0 + p1) * 0.5,
            half_height: (len * 0.5 - r * 0.5).max(0.005 * extent),
            radius: r,
            from_mesh: false,
        }
    }
}

/// Fits a capsule to points: axis = principal direction, radius = 75th percentile of the
/// distance to the axis, length = 2nd..98th percentile of the projection.
fn capsule_from_points(pts: &[Vec3]) -> Capsule {
    let mean = pts.iter().copied().sum::<Vec3>() / pts.len() as f32;
    let mut cov = [[0.0f32; 3]; 3];
    for p in pts {
        let d = (*p - mean).to_array();
        for (r, row) in cov.iter_mut().enumerate() {
            for (c, v) in row.iter_mut().enumerate() {
                *v += d[r] * d[c];
            }
        }
    }
    let m = rigstream_anim::glam::Mat3::from_cols_array_2d(&cov);
    let mut axis = Vec3::new(0.577, 0.577, 0.577);
    for _ in 0..32 {
        let next = m * axis;
        if next.length() < 1e-12 {
            break;
        }
        axis = next.normalize();
    }
    let mut t: Vec<f32> = pts.iter().map(|p| (*p - mean).dot(axis)).collect();
    let mut r: Vec<f32> = pts
        .iter()
        .map(|p| {
            let d = *p - mean;
            (d - axis * d.dot(axis)).length()
        })
        .collect();
    t.sort_by(f32::total_cmp);
    r.sort_by(f32::total_cmp);
    let pick = |v: &[f32], q: f32| v[((v.len() - 1) as f32 * q).round() as usize];
    let (t0, t1) = (pick(&t, 0.02), pick(&t, 0.98));
    let radius = pick(&r, 0.75).max(1e-4);
    let half = ((t1 - t0) * 0.5 - radius).max(radius * 0.1);
    Capsule {
        axis,
        center: mean + axis * ((t0 + t1) * 0.5),
        half_height: half,
        radius,
        from_mesh: true,
    }
}
