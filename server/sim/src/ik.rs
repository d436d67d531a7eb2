//! IK as post-process stages with weights: analytic two-bone IK with a pole vector (feet,
//! hands) and look-at/aim (head, eyes), with joint limits (the bend range of the middle
//! joint, the largest turn of an aim).

use rigstream_anim::glam::{Affine3A, Quat, Vec3};
use rigstream_anim::{NO_PARENT, Skeleton, Transform, local_to_model};

/// An IK chain definition.
#[derive(Debug, Clone, PartialEq)]
pub enum IkChain {
    /// Root–mid–tip chain (hip–knee–ankle, shoulder–elbow–wrist).
    TwoBone {
        /// Name (IK targets refer to it).
        name: String,
        /// Upper joint.
        root: u16,
        /// Middle (hinge) joint.
        mid: u16,
        /// End effector.
        tip: u16,
        /// Smallest and largest interior angle at the middle joint, radians (π = straight).
        bend_limits: (f32, f32),
    },
    /// Turn one joint so a local axis points at the target.
    LookAt {
        /// Name.
        name: String,
        /// The joint to turn.
        joint: u16,
        /// The joint's local axis that should point at the target.
        forward: Vec3,
        /// Largest turn away from the animated pose, radians.
        max_angle: f32,
    },
}

impl IkChain {
    /// The chain's name.
    pub fn name(&self) -> &str {
        match self {
            IkChain::TwoBone { name, .. } | IkChain::LookAt { name, .. } => name,
        }
    }
}

/// A chain's live goal: world-space target, optional pole (where the middle joint should
/// point), weight 0..1.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct IkGoal {
    /// Target position, world space.
    pub target: Vec3,
    /// Pole position, world space (two-bone only; `None` keeps the animated bend plane).
    pub pole: Option<Vec3>,
    /// Blend between the animated pose (0) and the solved pose (1).
    pub weight: f32,
}

fn global_rotations(
    skeleton: &Skeleton,
    world: &Transform,
    local: &[Transform],
    out: &mut Vec<Quat>,
) {
    out.clear();
    for (j, t) in local.iter().enumerate() {
        let p = skeleton.parents()[j];
        let parent = if p == NO_PARENT {
            world.rotation
        } else {
            out[p as usize]
        };
        out.push((parent * t.rotation).normalize());
    }
}

fn safe_acos(x: f32) -> f32 {
    x.clamp(-1.0, 1.0).acos()
}

/// Reusable buffers of [`solve_with`].
#[derive(Debug, Default)]
pub struct IkScratch {
    model: Vec<Affine3A>,
    grot: Vec<Quat>,
}

/// Applies `chain` towards `goal` on `local` (in place).
pub fn solve(
    chain: &IkChain,
    goal: &IkGoal,
    skeleton: &Skeleton,
    world: &Transform,
    local: &mut [Transform],
) {
    solve_with(
        chain,
        goal,
        skeleton,
        world,
        local,
        &mut IkScratch::default(),
    );
}

/// [`solve`] with caller-owned buffers (no allocation per call).
pub fn solve_with(
    chain: &IkChain,
    goal: &IkGoal,
    skeleton: &Skeleton,
    world: &Transform,
    local: &mut [Transform],
    scratch: &mut IkScratch,
) {
    let w = goal.weight.clamp(0.0, 1.0);
    if w.is_nan() || w <= 0.0 || !goal.target.is_finite() {
        return;
    }
    let IkScratch { model, grot } = scratch;
    model.resize(local.len(), Affine3A::IDENTITY);
    if local_to_model(skeleton, local, &world.to_affine(), model).is_err() {
        return;
    }
    global_rotations(skeleton, world, local, grot);
    let mut pose = Posed {
        skeleton,
        world,
        local,
        model,
        grot,
    };
    match chain {
        IkChain::TwoBone {
            root,
            mid,
            tip,
            bend_limits,
            ..
        } => pose.two_bone([*root, *mid, *tip], *bend_limits, goal, w),
        IkChain::LookAt {
            joint,
            forward,
            max_angle,
            ..
        } => pose.look_at(*joint, *forward, *max_angle, goal.target, w),
    }
}

/// A local pose with its model matrices and global rotations, as the solvers read and move
/// it (the world transform places the skeleton's roots).
struct Posed<'a> {
    skeleton: &'a Skeleton,
    world: &'a Transform,
    local: &'a mut [Transform],
    model: &'a mut Vec<Affine3A>,
    grot: &'a mut Vec<Quat>,
}

impl Posed<'_> {
    /// Joint `j`'s model-space position.
    #[inline]
    fn pos(&self, j: u16) -> Vec3 {
        Vec3::from(self.model[j as usize].translation)
    }

    /// Model matrices and global rotations of the current local pose.
    fn refresh(&mut self) {
        let _ = local_to_model(
            self.skeleton,
            self.local,
            &self.world.to_affine(),
            self.model,
        );
        global_rotations(self.skeleton, self.world, self.local, self.grot);
    }

    /// Two-bone IK by the law of cosines: the root and middle joints turn about the bend
    /// plane's normal so the chain's reach is the target's distance (the middle joint's
    /// interior angle within `bend_limits`), then the root swings the tip onto the target;
    /// both blended from the animated rotations by `w`.
    fn two_bone(
        &mut self,
        [root, mid, tip]: [u16; 3],
        bend_limits: (f32, f32),
        goal: &IkGoal,
        w: f32,
    ) {
        let (a, b, c, t) = (self.pos(root), self.pos(mid), self.pos(tip), goal.target);
        let (lab, lcb) = ((b - a).length(), (c - b).length());
        if lab < 1e-6 || lcb < 1e-6 {
            return;
        }
        let eps = 1e-4 * (lab + lcb);
        let lat = (t - a)
            .length()
            .clamp((lab - lcb).abs() + eps, lab + lcb - eps);
        let ac_ab_0 = safe_acos((c - a).normalize().dot((b - a).normalize()));
        let ba_bc_0 = safe_acos((a - b).normalize().dot((c - b).normalize()));
        let ac_ab_1 = safe_acos((lcb * lcb - lab * lab - lat * lat) / (-2.0 * lab * lat));
        let mut ba_bc_1 = safe_acos((lat * lat - lab * lab - lcb * lcb) / (-2.0 * lab * lcb));
        ba_bc_1 = ba_bc_1.clamp(bend_limits.0, bend_limits.1);
        // The bend plane: through the pole if given, else the animated one.
        let bend = match goal.pole {
            Some(p) => p - a,
            None => b - a,
        };
        let axis0 = (c - a).cross(bend).normalize_or_zero();
        let axis0 = if axis0 == Vec3::ZERO {
            (c - a).any_orthonormal_vector()
        } else {
            axis0
        };
        let (root, mid) = (root as usize, mid as usize);
        let (ga, gb) = (self.grot[root], self.grot[mid]);
        let r0 = Quat::from_axis_angle(ga.inverse() * axis0, ac_ab_1 - ac_ab_0);
        let r1 = Quat::from_axis_angle(gb.inverse() * axis0, ba_bc_1 - ba_bc_0);
        let (oa, ob) = (self.local[root].rotation, self.local[mid].rotation);
        let (ra, rb) = (oa * r0, ob * r1);
        self.local[root].rotation = ra;
        self.local[mid].rotation = rb;
        // Second step: swing the bent chain so its tip points at the target.
        self.refresh();
        let c1 = self.pos(tip);
        let ga1 = self.grot[root];
        let swing = Quat::from_rotation_arc((c1 - a).normalize(), (t - a).normalize());
        let ra2 = (ga1.inverse() * swing * ga1).normalize();
        self.local[root].rotation = (ra * ra2).normalize();
        self.local[root].rotation = nlerp(oa, self.local[root].rotation, w);
        self.local[mid].rotation = nlerp(ob, self.local[mid].rotation, w);
    }

    /// Look-at: `joint` turns (at most `max_angle`) so its local `forward` axis points at
    /// `target`, blended from the animated rotation by `w`.
    fn look_at(&mut self, joint: u16, forward: Vec3, max_angle: f32, target: Vec3, w: f32) {
        let j = joint as usize;
        let p = self.pos(joint);
        let g = self.grot[j];
        let cur = (g * forward).normalize_or_zero();
        let want = (target - p).normalize_or_zero();
        if cur == Vec3::ZERO || want == Vec3::ZERO {
            return;
        }
        let mut turn = Quat::from_rotation_arc(cur, want);
        let (axis, angle) = turn.to_axis_angle();
        if angle > max_angle {
            turn = Quat::from_axis_angle(axis, max_angle);
        }
        let parent = self.skeleton.parents()[j];
        let pg = if parent == NO_PARENT {
            self.world.rotation
        } else {
            self.grot[parent as usize]
        };
        let new_local = (pg.inverse() * turn * g).normalize();
        self.local[j].rotation = nlerp(self.local[j].rotation, new_local, w);
    }
}

fn nlerp(a: Quat, b: Quat, w: f32) -> Quat {
    let b = if a.dot(b) < 0.0 { -b } else { b };
    a.lerp(b, w).normalize()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rigstream_anim::glam::Affine3A;

    fn leg() -> (Skeleton, Vec<Transform>) {
        let t = |y: f32| Transform {
            translation: Vec3::new(0.0, y, 0.0),
            ..Transform::IDENTITY
        };
        let sk = Skeleton::new(
            vec!["hip".into(), "knee".into(), "ankle".into()],
            vec![NO_PARENT, 0, 1],
            vec![t(1.0), t(-0.5), t(-0.5)],
        )
        .unwrap();
        let mut pose = sk.rest_pose().to_vec();
        // A slight bend so the chain has a plane.
        pose[1].rotation = Quat::from_rotation_x(0.2);
        (sk, pose)
    }

    fn tip(sk: &Skeleton, pose: &[Transform]) -> Vec3 {
        let mut m = vec![Affine3A::IDENTITY; pose.len()];
        local_to_model(sk, pose, &Affine3A::IDENTITY, &mut m).unwrap();
        Vec3::from(m[2].translation)
    }

    fn chain(limits: (f32, f32)) -> IkChain {
        IkChain::TwoBone {
            name: "leg".into(),
            root: 0,
            mid: 1,
            tip: 2,
            bend_limits: limits,
        }
    }

    #[test]
    fn two_bone_reaches_reachable_targets() {
        let (sk, pose) = leg();
        for target in [
            Vec3::new(0.2, 0.3, 0.3),
            Vec3::new(-0.3, 0.5, 0.1),
            Vec3::new(0.0, 0.2, -0.4),
        ] {
            let mut p = pose.clone();
            let goal = IkGoal {
                target,
                pole: Some(Vec3::new(0.0, 0.5, 2.0)),
                weight: 1.0,
            };
            solve(
                &chain((0.0, std::f32::consts::PI)),
                &goal,
                &sk,
                &Transform::IDENTITY,
                &mut p,
            );
            let err = (tip(&sk, &p) - target).length();
            assert!(err < 1e-3, "target {target}: tip off by {err}");
        }
    }

    #[test]
    fn two_bone_clamps_unreachable_targets_to_full_reach() {
        let (sk, pose) = leg();
        let target = Vec3::new(0.0, -2.0, 0.5);
        let mut p = pose.clone();
        solve(
            &chain((0.0, std::f32::consts::PI)),
            &IkGoal {
                target,
                pole: None,
                weight: 1.0,
            },
            &sk,
            &Transform::IDENTITY,
            &mut p,
        );
        let hip = Vec3::new(0.0, 1.0, 0.0);
        let t = tip(&sk, &p);
        assert!(
            ((t - hip).length() - 1.0).abs() < 2e-3,
            "fully extended: {}",
            (t - hip).length()
        );
        let dir = (target - hip).normalize();
        assert!(
            (t - hip).normalize().dot(dir) > 0.9999,
            "points at the target"
        );
    }

    #[test]
    fn knee_limit_is_respected_and_weight_blends() {
        let (sk, pose) = leg();
        let target = Vec3::new(0.0, 0.9, 0.1); // would need a very tight bend
        let min = 1.2;
        let mut p = pose.clone();
        solve(
            &chain((min, std::f32::consts::PI)),
            &IkGoal {
                target,
                pole: None,
                weight: 1.0,
            },
            &sk,
            &Transform::IDENTITY,
            &mut p,
        );
        let mut m = vec![Affine3A::IDENTITY; 3];
        local_to_model(&sk, &p, &Affine3A::IDENTITY, &mut m).unwrap();
        let (a, b, c) = (
            Vec3::from(m[0].translation),
            Vec3::from(m[1].translation),
            Vec3::from(m[2].translation),
        );
        let interior = (a - b)
            .normalize()
            .dot((c - b).normalize())
            .clamp(-1.0, 1.0)
            .acos();
        assert!(
            interior >= min - 1e-3,
            "interior angle {interior} below the limit {min}"
        );
        let mut half = pose.clone();
        solve(
            &chain((0.0, std::f32::consts::PI)),
            &IkGoal {
                target: Vec3::new(0.3, 0.3, 0.3),
                pole: None,
                weight: 0.0,
            },
            &sk,
            &Transform::IDENTITY,
            &mut half,
        );
        assert_eq!(half, pose, "weight 0 leaves the pose");
    }

    #[test]
    fn look_at_turns_towards_the_target_within_its_limit() {
        let sk = Skeleton::new(
            vec!["head".into()],
            vec![NO_PARENT],
            vec![Transform::IDENTITY],
        )
        .unwrap();
        let look = |max: f32, target: Vec3| {
            let mut p = vec![Transform::IDENTITY];
            let chain = IkChain::LookAt {
                name: "look".into(),
                joint: 0,
                forward: Vec3::Z,
                max_angle: max,
            };
            solve(
                &chain,
                &IkGoal {
                    target,
                    pole: None,
                    weight: 1.0,
                },
                &sk,
                &Transform::IDENTITY,
                &mut p,
            );
            p[0].rotation * Vec3::Z
        };
        let t = Vec3::new(1.0, 0.5, 1.0);
        assert!(look(3.0, t).dot(t.normalize()) > 0.9999);
        let limited = look(0.3, Vec3::new(1.0, 0.0, 0.0));
        assert!((limited.angle_between(Vec3::Z) - 0.3).abs() < 1e-4);
    }
}
