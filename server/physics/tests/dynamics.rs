//! Ragdolls of real rigs in a rapier world: falls, limits, contacts, hits, partial and
//! powered ragdolls.
#![allow(clippy::too_many_lines, reason = "a test reads as one scenario")]

mod common;

use rigstream_anim::glam::{Quat, Vec3};
use rigstream_anim::{Clip, SamplingCursor, Track, Transform, sample_clip};
use rigstream_physics::{JointLimits, PhysicsConfig, RagdollDef, RagdollWorld, SceneCollider};

/// At 3 s every body is slower than this (m/s) and the whole ragdoll has less than
/// [`REST_ENERGY_J`] of motion left; from there to 5 s nothing moves more than 1 cm.
const REST_SPEED: f32 = 0.1;
/// See [`REST_SPEED`].
const REST_ENERGY_J: f32 = 0.25;

/// How far past a limit any joint may go during a fall (a step at impact), degrees.
const LIMIT_TOLERANCE_DEG: f32 = 8.0;

/// How far past a limit 99 % of (joint, step) samples and every resting joint may be: the
/// solver's steady state under load, which the projection leaves alone
/// (`PROJECTION_RESTING_DEG`).
const REST_TOLERANCE_DEG: f32 = 6.0;

#[test]
fn a_dropped_ragdoll_comes_to_rest_within_3_s_within_its_limits_and_stays() {
    let mut failures = Vec::new();
    for (file, scale) in common::RIGS {
        let (asset, def) = common::rig(file, scale);
        let drop = drop_on_ground(file, &asset, &def);
        eprintln!("{file}: {drop}");
        failures.extend(drop.failures(file));
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// What a ragdoll dropped 1 m onto the ground did.
struct Fall {
    /// How far any body moved from 3 s to 5 s, m.
    drift: f32,
    /// The 99th percentile of every (joint, step)'s excess past its limits, degrees.
    p99: f32,
    /// The largest excess of any joint at any step, degrees.
    worst: f32,
    /// The largest excess of any joint after 3 s, degrees.
    settled: f32,
    /// What broke the rules that hold at every step, or left motion at 3 s.
    broken: Vec<String>,
}

impl Fall {
    /// Every rule the drop broke, each prefixed with `label`.
    fn failures(&self, label: &str) -> Vec<String> {
        let mut out: Vec<String> = self
            .broken
            .iter()
            .map(|b| format!("{label}: {b}"))
            .collect();
        if self.drift >= 0.01 {
            out.push(format!(
                "{label}: moved {} m after coming to rest",
                self.drift
            ));
        }
        if self.p99 > REST_TOLERANCE_DEG {
            out.push(format!(
                "{label}: 1 % of joint samples went over {REST_TOLERANCE_DEG}° past their limits ({}°)",
                self.p99
            ));
        }
        if self.settled > REST_TOLERANCE_DEG {
            out.push(format!(
                "{label}: a resting joint is {}° past its limit",
                self.settled
            ));
        }
        if self.worst > LIMIT_TOLERANCE_DEG {
            out.push(format!(
                "{label}: a joint went {}° past its limit",
                self.worst
            ));
        }
        out
    }
}

impl std::fmt::Display for Fall {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "rest drift {:.5} m, limit excess p99 {:.2}° worst {:.2}° at rest {:.2}°",
            self.drift, self.p99, self.worst, self.settled
        )
    }
}

/// Drops the fully simulated ragdoll of `asset` from 1 m above the ground (its neutral pose)
/// and runs 5 s at 60 Hz.
fn drop_on_ground(file: &str, asset: &rigstream_assets::Asset, def: &RagdollDef) -> Fall {
    // The Fox is modelled in centimetres.
    let s = if file.contains("Fox") { 0.01 } else { 1.0 };
    let sk = &asset.skeleton;
    let mut world = RagdollWorld::new(PhysicsConfig::default(), 60);
    world
        .add_collider(SceneCollider::Ground { y: 0.0 })
        .unwrap();
    let neutral = asset.neutral_pose();
    let mut place = common::lifted(sk, &neutral, def, 0.0);
    place.translation = place.translation * s + Vec3::Y;
    place.scale = Vec3::splat(s);
    let joints = common::world_joints(sk, &neutral, &place);
    let mut r = world.add_ragdoll(0, def, &joints, s);
    world.set_simulated(&mut r, &vec![true; def.bodies.len()]);
    let g = 9.81;
    let n = def.bodies.len();
    let energy = |w: &RagdollWorld| -> f32 {
        (0..n)
            .map(|b| {
                let m = w.body_mass(&r, b).unwrap();
                let (p, _) = w.body_pose(&r, b).unwrap();
                let (v, _) = w.body_velocity(&r, b).unwrap();
                m * g * p.y + 0.5 * m * v.length_squared()
            })
            .sum()
    };
    let e0 = energy(&world);
    let mut worst = 0.0f32;
    let mut samples: Vec<f32> = Vec::new();
    let mut settled = 0.0f32;
    let mut at_3s = Vec::new();
    let mut broken = Vec::new();
    for step in 1..=300 {
        world.step();
        for b in 0..n {
            let (p, q) = world.body_pose(&r, b).unwrap();
            assert!(p.is_finite() && q.is_finite(), "{file}: NaN at step {step}");
            // Landing, the projection can turn a limb into the ground for a few steps before
            // the contacts push it out; at rest everything is above it.
            assert!(p.y > -0.25, "{file}: body {b} fell through the ground");
            if step > 180 {
                assert!(
                    p.y > -0.03,
                    "{file}: body {b} rests in the ground ({})",
                    p.y
                );
            }
            if let Some(a) = world.joint_angles(&r, def, b) {
                let e = excess(def.bodies[b].limits, a);
                worst = worst.max(e);
                samples.push(e);
                if step > 180 {
                    settled = settled.max(e);
                }
            }
            if let Some(p) = def.bodies[b].parent {
                assert!(
                    !world.touching(&r, b, p as usize),
                    "{file}: jointed bodies {b} and {p} collided"
                );
            }
        }
        // Kinetic + potential energy never grows (the fall only loses it).
        let e = energy(&world);
        assert!(
            e <= e0 + 0.01 * e0.abs() + 0.5,
            "{file}: energy {e} > start {e0}"
        );
        if step == 180 {
            at_3s = (0..n).map(|b| world.body_pose(&r, b).unwrap().0).collect();
            let mut kinetic = 0.0;
            for b in 0..n {
                let (v, _) = world.body_velocity(&r, b).unwrap();
                kinetic += 0.5 * world.body_mass(&r, b).unwrap() * v.length_squared();
                if v.length() >= REST_SPEED {
                    broken.push(format!("body {b} still moving at 3 s: {v}"));
                }
            }
            if kinetic >= REST_ENERGY_J {
                broken.push(format!("{kinetic} J of motion left at 3 s"));
            }
        }
    }
    // Still there two seconds later: no jitter, no creep.
    let drift = (0..n)
        .map(|b| (world.body_pose(&r, b).unwrap().0 - at_3s[b]).length())
        .fold(0.0f32, f32::max);
    samples.sort_by(f32::total_cmp);
    Fall {
        drift,
        p99: samples[(samples.len() - 1) * 99 / 100],
        worst,
        settled,
        broken,
    }
}

/// Degrees past the limits (0 inside).
fn excess(limits: JointLimits, a: [f32; 3]) -> f32 {
    let past = |v: f32, [lo, hi]: [f32; 2]| (lo - v).max(v - hi).max(0.0);
    match limits {
        JointLimits::Spherical {
            twist_deg,
            swing_deg,
        } => past(a[0], twist_deg).max(a[1] - swing_deg).max(0.0),
        JointLimits::Revolute { limits_deg } => past(a[0], limits_deg).max(a[2]),
        JointLimits::Fixed => a.iter().fold(0.0f32, |m, v| m.max(v.abs())),
        JointLimits::Free => 0.0,
    }
}

#[test]
fn a_hit_moves_the_bone_it_hits_first() {
    let (asset, def) = common::rig("bvh/accad_male2_B3_walk.bvh", 0.01);
    let sk = &asset.skeleton;
    for target in ["LeftForeArm", "RightLeg", "Neck"] {
        let mut world = RagdollWorld::new(
            PhysicsConfig {
                gravity: Vec3::ZERO,
                ..Default::default()
            },
            60,
        );
        let joints = common::world_joints(sk, &asset.neutral_pose(), &Transform::IDENTITY);
        let mut r = world.add_ragdoll(0, &def, &joints, 1.0);
        world.set_simulated(&mut r, &vec![true; def.bodies.len()]);
        let b = def.body_for(sk, sk.find(target).unwrap()).unwrap();
        world
            .impulse(&r, &def, b, Vec3::new(0.0, 0.0, 8.0))
            .unwrap();
        world.step();
        let fastest = (0..def.bodies.len())
            .max_by(|x, y| {
                let v = |i| world.body_velocity(&r, i).unwrap().0.length();
                v(*x).total_cmp(&v(*y))
            })
            .unwrap();
        assert_eq!(def.bodies[fastest].name, target, "hit on {target}");
    }
    // An animated (kinematic) bone cannot be pushed: a typed error says what to do.
    let mut world = RagdollWorld::new(PhysicsConfig::default(), 60);
    let joints = common::world_joints(sk, sk.rest_pose(), &Transform::IDENTITY);
    let r = world.add_ragdoll(0, &def, &joints, 1.0);
    let e = world.impulse(&r, &def, 3, Vec3::X).unwrap_err();
    assert!(e.to_string().contains("switch the character"), "{e}");
    let e = world.impulse(&r, &def, 3, Vec3::NAN);
    assert!(e.is_err());
}

/// The ACCAD walk sampled at `t` and its world joints.
fn walk_pose(
    asset: &rigstream_assets::Asset,
    t: f32,
    place: &Transform,
    cursor: &mut SamplingCursor,
) -> (Vec<Transform>, Vec<rigstream_anim::glam::Affine3A>) {
    let sk = &asset.skeleton;
    let mut pose = sk.rest_pose().to_vec();
    let mut morph = vec![];
    let clip = &asset.clips[0];
    sample_clip(clip, sk, t % clip.duration(), cursor, &mut pose, &mut morph).unwrap();
    // Hold the root in place (no root motion here).
    pose[0].translation = sk.rest_pose()[0].translation;
    let joints = common::world_joints(sk, &pose, place);
    (pose, joints)
}

#[test]
fn a_partial_ragdoll_leaves_every_other_joint_exactly_on_the_animation() {
    let (asset, def) = common::rig("bvh/accad_male2_B3_walk.bvh", 0.01);
    let sk = &asset.skeleton;
    let mut world = RagdollWorld::new(PhysicsConfig::default(), 60);
    let place = Transform {
        translation: Vec3::new(0.0, 1.0, 0.0),
        ..Transform::IDENTITY
    };
    let mut cursor = SamplingCursor::new(&asset.clips[0]);
    let (_, joints) = walk_pose(&asset, 0.0, &place, &mut cursor);
    let mut r = world.add_ragdoll(0, &def, &joints, 1.0);
    let arm = def.body_for(sk, sk.find("LeftArm").unwrap()).unwrap();
    let limp = def.subtree(arm);
    world.set_simulated(&mut r, &limp);
    let mut moved = 0.0f32;
    for step in 1..=120 {
        let (anim, joints) = walk_pose(&asset, step as f32 / 60.0, &place, &mut cursor);
        world.drive(&r, &def, &joints);
        world.step();
        let mut pose = anim.clone();
        world.write_back(&r, &def, sk, &place, &mut pose);
        for j in 0..sk.joint_count() {
            let in_arm = def.body_of_joint[j].is_some_and(|b| limp[b as usize]);
            let lead = def.bodies.iter().any(|b| b.lead as usize == j);
            if in_arm && lead {
                moved = moved.max(pose[j].rotation.angle_between(anim[j].rotation));
            } else {
                assert_eq!(
                    pose[j],
                    anim[j],
                    "joint {} left the animation",
                    sk.names()[j]
                );
            }
        }
    }
    assert!(
        moved.to_degrees() > 5.0,
        "the limp arm should hang, not follow ({moved})"
    );
}

#[test]
fn a_powered_ragdoll_tracks_the_animation_when_undisturbed() {
    let (asset, def) = common::rig("bvh/accad_male2_B3_walk.bvh", 0.01);
    let mut world = RagdollWorld::new(PhysicsConfig::default(), 60);
    let place = Transform {
        translation: Vec3::new(0.0, 1.5, 0.0),
        ..Transform::IDENTITY
    };
    let mut cursor = SamplingCursor::new(&asset.clips[0]);
    let (_, joints) = walk_pose(&asset, 0.0, &place, &mut cursor);
    let mut r = world.add_ragdoll(0, &def, &joints, 1.0);
    world.set_simulated(&mut r, &vec![true; def.bodies.len()]);
    world
        .set_powered(&mut r, &def, Some([200_000.0, 900.0]))
        .unwrap();
    let mut all = Vec::new();
    let mut hinge_free = Vec::new();
    for step in 1..=240 {
        let (_, joints) = walk_pose(&asset, step as f32 / 60.0, &place, &mut cursor);
        world.drive(&r, &def, &joints);
        world.step();
        if step > 30 {
            for (b, body) in def.bodies.iter().enumerate() {
                let (_, q) = world.body_pose(&r, b).unwrap();
                let want = joints[body.lead as usize]
                    .to_scale_rotation_translation()
                    .1
                    .normalize();
                let a = q.angle_between(want).to_degrees();
                all.push(a);
                // Bodies at or below a hinge: the clip bends ACCAD's knees and elbows off
                // any single axis (up to 26°), which a revolute joint cannot follow.
                let mut below_hinge = false;
                let mut c = Some(b as u16);
                while let Some(i) = c {
                    below_hinge |=
                        matches!(def.bodies[i as usize].limits, JointLimits::Revolute { .. });
                    c = def.bodies[i as usize].parent;
                }
                if !below_hinge {
                    hinge_free.push(a);
                }
            }
        }
    }
    let stats = |v: &mut Vec<f32>| {
        v.sort_by(f32::total_cmp);
        let mean = v.iter().sum::<f32>() / v.len() as f32;
        (mean, v[(v.len() - 1) * 99 / 100], v[v.len() - 1])
    };
    let (mean, p99, worst) = stats(&mut all);
    let (hf_mean, hf_p99, hf_worst) = stats(&mut hinge_free);
    eprintln!(
        "powered tracking: all bodies mean {mean:.2}° p99 {p99:.2}° worst {worst:.2}°; above the hinges mean {hf_mean:.2}° p99 {hf_p99:.2}° worst {hf_worst:.2}°"
    );
    assert!(
        mean < 5.0 && p99 < 25.0 && worst < 30.0,
        "{mean} {p99} {worst}"
    );
    assert!(hf_worst < POWERED_TOLERANCE_DEG, "{hf_worst}");
}

/// How far a powered ragdoll's bodies may lag the walk they track, degrees.
const POWERED_TOLERANCE_DEG: f32 = 10.0;

#[test]
fn soft_limits_give_where_hard_limits_hold() {
    let worst = |soft: Option<[f32; 2]>| {
        let overrides = rigstream_physics::Overrides {
            soft_limits: soft,
            ..Default::default()
        };
        let (asset, def) = common::rig_with("bvh/accad_male2_B3_walk.bvh", 0.01, &overrides);
        let pose = asset.neutral_pose();
        let mut world = RagdollWorld::new(
            PhysicsConfig {
                gravity: Vec3::ZERO,
                ..Default::default()
            },
            60,
        );
        let joints = common::world_joints(&asset.skeleton, &pose, &Transform::IDENTITY);
        let mut r = world.add_ragdoll(0, &def, &joints, 1.0);
        world.set_simulated(&mut r, &vec![true; def.bodies.len()]);
        let head = def
            .body_for(&asset.skeleton, asset.skeleton.find("Neck").unwrap())
            .unwrap();
        world
            .impulse(&r, &def, head, Vec3::new(0.0, 0.0, 40.0))
            .unwrap();
        let mut worst = 0.0f32;
        for _ in 0..60 {
            world.step();
            worst = worst.max(excess(
                def.bodies[head].limits,
                world.joint_angles(&r, &def, head).unwrap(),
            ));
        }
        worst
    };
    let hard = worst(None);
    let soft = worst(Some([2.0, 0.5]));
    eprintln!("neck past its limit after a 40 N·s shove: hard {hard:.2}°, soft (2 Hz) {soft:.2}°");
    assert!(hard <= LIMIT_TOLERANCE_DEG, "hard limit went {hard}° past");
    assert!(
        soft > hard + 5.0,
        "a soft limit should give more (soft {soft}°, hard {hard}°)"
    );
}

/// How far a fitted limit may move when every clip key moves by up to 1e-7, degrees.
const FIT_LIMIT_MOVE_DEG: f32 = 0.01;

/// How far a fitted joint frame may turn when every clip key moves by up to 1e-7, degrees.
const FIT_FRAME_MOVE_DEG: f32 = 0.01;

/// A 1e-7 change in every clip key (five seeds) moves no fitted limit and no joint frame by
/// more than [`FIT_LIMIT_MOVE_DEG`] and [`FIT_FRAME_MOVE_DEG`]: the fit is a continuous
/// function of the clips (measured: at most 0.0003° over 20 seeds). The drop itself is not
/// checked here: a fall onto the ground is chaotic, so any change in the ragdoll or its start
/// pose, however small, lands it differently.
#[test]
fn a_1e_7_change_in_every_clip_key_barely_moves_the_fitted_limits_and_frames() {
    let mut failures = Vec::new();
    for (file, scale) in common::RIGS {
        let (asset, def) = common::rig(file, scale);
        for seed in 1..=5u64 {
            let mut moved = asset.clone();
            moved.clips = perturbed_clips(&asset, seed, 1e-7);
            let fitted = common::build(&moved, &rigstream_physics::Overrides::default());
            let (limits, frames) = fit_change(&def, &fitted);
            if limits > FIT_LIMIT_MOVE_DEG || frames > FIT_FRAME_MOVE_DEG {
                failures.push(format!(
                    "{file} (seed {seed}): the fit moved, limits by {limits}°, frames by {frames}°"
                ));
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// The angle of the rotation from `p` to `q`, degrees: from the sine of the half angle,
/// which keeps small angles exact (the cosine of `Quat::angle_between` rounds anything under
/// 0.04° to 0 or 0.04°).
fn turn_deg(p: Quat, q: Quat) -> f32 {
    let d = p.inverse() * q;
    (2.0 * Vec3::new(d.x, d.y, d.z).length().min(1.0).asin()).to_degrees()
}

/// SplitMix64: a seeded stream of well-mixed 64-bit values.
struct SplitMix64(u64);

impl SplitMix64 {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [-1, 1).
    fn signed_unit(&mut self) -> f32 {
        (self.next() >> 40) as f32 / (1u64 << 23) as f32 - 1.0
    }
}

/// The asset's clips with every key value (translations, rotations, scales) moved by a
/// uniform random amount up to `amount` (relative to the value where it is over 1).
fn perturbed_clips(asset: &rigstream_assets::Asset, seed: u64, amount: f32) -> Vec<Clip> {
    let mut rng = SplitMix64(seed);
    let mut nudge = |v: f32| v + amount * rng.signed_unit() * v.abs().max(1.0);
    asset
        .clips
        .iter()
        .map(|clip| {
            let mut vec3 = |tracks: &[Track<Vec3>]| -> Vec<Track<Vec3>> {
                tracks
                    .iter()
                    .map(|t| {
                        let values = t
                            .values()
                            .iter()
                            .map(|v| Vec3::new(nudge(v.x), nudge(v.y), nudge(v.z)))
                            .collect();
                        Track::new(
                            t.target(),
                            t.interpolation(),
                            t.times().to_vec(),
                            values,
                            t.width(),
                            "perturbed",
                        )
                        .unwrap()
                    })
                    .collect()
            };
            let translations = vec3(clip.translations());
            let scales = vec3(clip.scales());
            let rotations = clip
                .rotations()
                .iter()
                .map(|t| {
                    let values = t
                        .values()
                        .iter()
                        .map(|q| Quat::from_xyzw(nudge(q.x), nudge(q.y), nudge(q.z), nudge(q.w)))
                        .collect();
                    Track::new(
                        t.target(),
                        t.interpolation(),
                        t.times().to_vec(),
                        values,
                        t.width(),
                        "perturbed",
                    )
                    .unwrap()
                })
                .collect();
            let mut out = Clip::new(
                clip.name.clone(),
                translations,
                rotations,
                scales,
                clip.morph_weights().to_vec(),
                asset.skeleton.joint_count(),
                asset.skeleton.morph_slots().len(),
            )
            .unwrap();
            out.markers.clone_from(&clip.markers);
            out
        })
        .collect()
}

/// How far the fitted limits (degrees) and joint frames (degrees of rotation) of `b` are
/// from those of `a`, the largest over all bodies.
fn fit_change(a: &RagdollDef, b: &RagdollDef) -> (f32, f32) {
    assert_eq!(a.bodies.len(), b.bodies.len(), "the bodies changed");
    let mut limits = 0.0f32;
    let mut frames = 0.0f32;
    for (x, y) in a.bodies.iter().zip(&b.bodies) {
        let range = match (x.limits, y.limits) {
            (JointLimits::Revolute { limits_deg: p }, JointLimits::Revolute { limits_deg: q }) => {
                (p[0] - q[0]).abs().max((p[1] - q[1]).abs())
            }
            (
                JointLimits::Spherical {
                    twist_deg: p,
                    swing_deg: s,
                },
                JointLimits::Spherical {
                    twist_deg: q,
                    swing_deg: t,
                },
            ) => (p[0] - q[0])
                .abs()
                .max((p[1] - q[1]).abs())
                .max((s - t).abs()),
            (p, q) if p == q => 0.0,
            _ => f32::INFINITY,
        };
        limits = limits.max(range);
        for (p, q) in [
            (x.frame_parent, y.frame_parent),
            (x.frame_child, y.frame_child),
            (x.joint_frame, y.joint_frame),
        ] {
            frames = frames.max(turn_deg(p, q));
        }
    }
    (limits, frames)
}
