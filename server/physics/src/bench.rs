//! Ragdoll benchmarks (`rigstream bench ragdoll`, `cargo bench -p rigstream-physics`): a
//! grid of ragdolls dropped onto the ground, stepped through a [`RagdollWorld`] (twist
//! joints, joint projection, contact filter hook) and through a plain rapier world of the
//! same bodies and joints (box limits, no hook, no projection) in the same run.

use std::time::Instant;

use rapier3d::prelude::*;
use rigstream_anim::glam::{Affine3A, Vec3};

use crate::profile::JointLimits;
use crate::ragdoll_def::RagdollDef;
use crate::ragdoll_world::{PhysicsConfig, Ragdoll, RagdollWorld, SceneCollider};

/// Step times of one run.
#[derive(Debug, Clone)]
pub struct StepTimes {
    /// Milliseconds per step, sorted.
    pub sorted_ms: Vec<f64>,
    /// Wall seconds for all steps.
    pub wall_s: f64,
    /// Fewest ragdolls with an awake body over the run's steps.
    pub min_awake: usize,
}

impl StepTimes {
    /// A percentile (0..=1) in milliseconds.
    pub fn pct(&self, p: f64) -> f64 {
        let v = &self.sorted_ms;
        if v.is_empty() {
            return 0.0;
        }
        v[((v.len() - 1) as f64 * p).round() as usize]
    }

    /// Steps per second.
    pub fn steps_per_s(&self) -> f64 {
        self.sorted_ms.len() as f64 / self.wall_s.max(1e-9)
    }
}

fn grid_place(joints: &[Affine3A], def: &RagdollDef, i: usize, count: usize) -> Vec<Affine3A> {
    let side = (count as f64).sqrt().ceil() as usize;
    let (gx, gz) = ((i % side) as f32, (i / side) as f32);
    let low = def
        .bodies
        .iter()
        .map(|b| joints[b.lead as usize].translation.y)
        .fold(f32::INFINITY, f32::min);
    let shift = Affine3A::from_translation(Vec3::new(gx * 2.0, 0.5 - low, gz * 2.0));
    joints.iter().map(|m| shift * *m).collect()
}

/// `count` full ragdolls of `def` in the pose `joints` (model-space joint transforms),
/// 2 m apart, 0.5 m above a ground plane.
pub fn ragdoll_grid(
    def: &RagdollDef,
    joints: &[Affine3A],
    count: usize,
) -> (RagdollWorld, Vec<Ragdoll>) {
    let mut world = RagdollWorld::new(PhysicsConfig::default(), 60);
    let _ = world.add_collider(SceneCollider::Ground { y: 0.0 });
    let all = vec![true; def.bodies.len()];
    let ragdolls = (0..count)
        .map(|i| {
            let placed = grid_place(joints, def, i, count);
            let mut r = world.add_ragdoll(i as u32, def, &placed, 1.0);
            world.set_simulated(&mut r, &all);
            r
        })
        .collect();
    (world, ragdolls)
}

/// Times `steps` calls of `step`, counting awake ragdolls with `awake` after each.
fn timed(steps: usize, mut step: impl FnMut(), mut awake: impl FnMut() -> usize) -> StepTimes {
    let mut ms = Vec::with_capacity(steps);
    let mut min_awake = usize::MAX;
    let start = Instant::now();
    for _ in 0..steps {
        let t = Instant::now();
        step();
        ms.push(t.elapsed().as_secs_f64() * 1e3);
        min_awake = min_awake.min(awake());
    }
    let wall_s = start.elapsed().as_secs_f64();
    ms.sort_by(f64::total_cmp);
    StepTimes {
        sorted_ms: ms,
        wall_s,
        min_awake: if steps == 0 { 0 } else { min_awake },
    }
}

/// Steps a [`RagdollWorld`] grid `steps` times.
pub fn run_ragdolls(world: &mut RagdollWorld, ragdolls: &[Ragdoll], steps: usize) -> StepTimes {
    let world = std::cell::RefCell::new(world);
    timed(
        steps,
        || {
            world.borrow_mut().step();
        },
        || {
            let w = world.borrow();
            ragdolls.iter().filter(|r| !w.is_resting(r)).count()
        },
    )
}

/// The same ragdolls in a plain rapier world: the same capsules, masses, anchors and limit
/// frames, box limits on a spherical or revolute joint, contacts off between jointed bodies,
/// no hook, no projection, rapier's default solver settings.
pub struct PlainWorld {
    world: PhysicsWorld,
    ragdolls: Vec<Vec<RigidBodyHandle>>,
}

/// Builds [`PlainWorld`] for the same grid as [`ragdoll_grid`].
pub fn plain_grid(def: &RagdollDef, joints: &[Affine3A], count: usize) -> PlainWorld {
    let mut world = PhysicsWorld::new();
    world.colliders.insert(
        ColliderBuilder::cuboid(1.0e3, 1.0, 1.0e3)
            .translation(Vec3::new(0.0, -1.0, 0.0))
            .build(),
    );
    let pose_of = |m: &Affine3A| {
        let (_, r, t) = m.to_scale_rotation_translation();
        Pose::from_parts(t, r.normalize())
    };
    let mut ragdolls = Vec::with_capacity(count);
    for i in 0..count {
        let placed = grid_place(joints, def, i, count);
        let mut bodies = Vec::with_capacity(def.bodies.len());
        for b in &def.bodies {
            let h = world.bodies.insert(
                RigidBodyBuilder::dynamic()
                    .pose(pose_of(&placed[b.lead as usize]))
                    .build(),
            );
            let r = b.radius;
            let volume = std::f32::consts::PI * r * r * 2.0 * b.half_height
                + 4.0 / 3.0 * std::f32::consts::PI * r.powi(3);
            let c = ColliderBuilder::capsule_y(b.half_height, r)
                .position(Pose::from_parts(b.shape_offset, b.shape_rotation))
                .density(b.mass / volume.max(1e-12))
                .build();
            world.colliders.insert_with_parent(c, h, &mut world.bodies);
            bodies.push(h);
        }
        for (k, b) in def.bodies.iter().enumerate() {
            let Some(p) = b.parent else { continue };
            let parent = pose_of(&placed[def.bodies[p as usize].lead as usize]);
            let anchor =
                parent.inverse_transform_point(pose_of(&placed[b.lead as usize]).translation);
            let deg2 = |d: [f32; 2]| [d[0].to_radians(), d[1].to_radians()];
            let builder = match b.limits {
                JointLimits::Revolute { limits_deg } => {
                    GenericJointBuilder::new(JointAxesMask::LOCKED_REVOLUTE_AXES)
                        .limits(JointAxis::AngX, deg2(limits_deg))
                }
                JointLimits::Spherical {
                    twist_deg,
                    swing_deg,
                } => GenericJointBuilder::new(JointAxesMask::LOCKED_SPHERICAL_AXES)
                    .limits(JointAxis::AngX, deg2(twist_deg))
                    .limits(
                        JointAxis::AngY,
                        [-swing_deg.to_radians(), swing_deg.to_radians()],
                    )
                    .limits(
                        JointAxis::AngZ,
                        [-swing_deg.to_radians(), swing_deg.to_radians()],
                    ),
                JointLimits::Fixed => GenericJointBuilder::new(JointAxesMask::LOCKED_FIXED_AXES),
                JointLimits::Free => continue,
            };
            let joint = builder
                .local_frame1(Pose::from_parts(anchor, b.frame_parent))
                .local_frame2(Pose::from_parts(Vec3::ZERO, b.frame_child))
                .contacts_enabled(false)
                .build();
            world
                .impulse_joints
                .insert(bodies[p as usize], bodies[k], joint, true);
        }
        ragdolls.push(bodies);
    }
    PlainWorld { world, ragdolls }
}

/// Steps a [`PlainWorld`] `steps` times.
pub fn run_plain(p: &mut PlainWorld, steps: usize) -> StepTimes {
    let p = std::cell::RefCell::new(p);
    timed(
        steps,
        || p.borrow_mut().world.step(),
        || {
            let p = p.borrow();
            p.ragdolls
                .iter()
                .filter(|r| {
                    r.iter()
                        .any(|h| p.world.bodies.get(*h).is_some_and(|b| !b.is_sleeping()))
                })
                .count()
        },
    )
}
