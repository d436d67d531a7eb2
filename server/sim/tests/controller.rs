//! Controller operations, event timing, blend-space phase, root motion over loops, morph
//! weights and thread-count determinism, on small synthetic rigs whose clips encode their
//! own playback time (so a pose says exactly where playback is).

#![allow(clippy::too_many_lines, reason = "a test reads as one scenario")]

use std::sync::Arc;

use rigstream_anim::glam::{Quat, Vec3};
use rigstream_anim::{
    Clip, Interpolation, JointMask, LoopMode, NO_PARENT, Skeleton, Track, Transform,
};
use rigstream_sim::{
    BlendSpace, CharacterAsset, Command, Easing, EventKind, LayerDef, LayerKind, LayerOp, Queued,
    World,
};

const HZ: u32 = 60;

/// Root + arm + leg. Clip "spin{d}": the root turns about Y by `rate` rad/s of *normalised*
/// phase × 1 rad (angle = t/d), the arm about X by t rad, and the root moves +x by `step` m per
/// loop. One morph weight ramps 0 → 1 over the clip.
fn asset(root_motion: bool) -> CharacterAsset {
    let rest = vec![
        Transform::IDENTITY,
        Transform {
            translation: Vec3::new(0.0, 0.5, 0.0),
            ..Transform::IDENTITY
        },
        Transform {
            translation: Vec3::new(0.0, -0.5, 0.0),
            ..Transform::IDENTITY
        },
    ];
    let sk = Skeleton::new(
        vec!["root".into(), "arm".into(), "leg".into()],
        vec![NO_PARENT, 0, 0],
        rest,
    )
    .unwrap()
    .with_morph_slots(vec![(0, vec![0.0])])
    .unwrap();
    let clip = |name: &str, d: f32, step: f32| {
        let n = 64;
        let times: Vec<f32> = (0..=n).map(|i| d * i as f32 / n as f32).collect();
        let root_rot: Vec<Quat> = times.iter().map(|t| Quat::from_rotation_y(t / d)).collect();
        let root_pos: Vec<Vec3> = times
            .iter()
            .map(|t| Vec3::new(step * t / d, 0.0, 0.0))
            .collect();
        let arm: Vec<Quat> = times.iter().map(|t| Quat::from_rotation_x(*t)).collect();
        let leg: Vec<Quat> = times.iter().map(|t| Quat::from_rotation_z(t / d)).collect();
        let morph: Vec<f32> = times.iter().map(|t| t / d).collect();
        Clip::new(
            name.into(),
            vec![Track::new(0, Interpolation::Linear, times.clone(), root_pos, 1, "t").unwrap()],
            vec![
                Track::new(0, Interpolation::Linear, times.clone(), root_rot, 1, "r").unwrap(),
                Track::new(1, Interpolation::Linear, times.clone(), arm, 1, "a").unwrap(),
                Track::new(2, Interpolation::Linear, times.clone(), leg, 1, "l").unwrap(),
            ],
            vec![],
            vec![Track::new(0, Interpolation::Linear, times, morph, 1, "m").unwrap()],
            3,
            1,
        )
        .unwrap()
    };
    let clips = vec![
        clip("long", 1.0, 1.0),
        clip("short", 0.5, 0.5),
        clip("twice", 2.0, 0.0),
    ];
    let layers = vec![
        LayerDef {
            name: "base".into(),
            ..Default::default()
        },
        LayerDef {
            name: "arms".into(),
            kind: LayerKind::Override,
            mask: Some(Arc::new(JointMask::from_subtrees(&sk, &["arm"]).unwrap())),
            sync: false,
        },
        LayerDef {
            name: "limp".into(),
            kind: LayerKind::Additive,
            mask: None,
            sync: false,
        },
        LayerDef {
            name: "synced arms".into(),
            mask: Some(Arc::new(JointMask::from_subtrees(&sk, &["arm"]).unwrap())),
            sync: true,
            ..Default::default()
        },
    ];
    let mut a =
        CharacterAsset::new("test".into(), sk, clips, layers, root_motion.then_some(0)).unwrap();
    a.add_marker(0, "mid", 0.25).unwrap();
    a.blend_spaces.push(
        BlendSpace {
            name: "loco".into(),
            dims: 1,
            points: vec![(0, [0.0, 0.0]), (1, [1.0, 0.0])],
        }
        .sorted(),
    );
    a
}

fn world_with(asset: CharacterAsset, threads: usize) -> (World, u32) {
    let mut w = World::new(HZ, threads).unwrap();
    let id = w.spawn(Arc::new(asset), Transform::IDENTITY);
    (w, id)
}

fn play(clip: u16, fade: f32, mode: LoopMode) -> Command {
    Command::Layer {
        layer: 0,
        op: LayerOp::Play {
            clip,
            fade,
            easing: Easing::Linear,
            mode,
        },
    }
}

fn arm_angle(w: &World) -> f32 {
    let q = w.characters()[0].pose[1].rotation;
    2.0 * q.x.atan2(q.w)
}

fn root_yaw(w: &World) -> f32 {
    let q = w.characters()[0].pose[0].rotation;
    2.0 * q.y.atan2(q.w)
}

#[test]
fn play_samples_the_clip_at_playback_time_and_seek_and_speed_move_it() {
    let (mut w, id) = world_with(asset(false), 1);
    w.apply(id, play(2, 0.0, LoopMode::Loop)).unwrap();
    for _ in 0..30 {
        w.step();
    }
    assert!(
        (arm_angle(&w) - 0.5).abs() < 1e-4,
        "30 ticks at 60 Hz = 0.5 s: {}",
        arm_angle(&w)
    );
    w.apply(
        id,
        Command::Layer {
            layer: 0,
            op: LayerOp::Seek(1.5),
        },
    )
    .unwrap();
    w.apply(
        id,
        Command::Layer {
            layer: 0,
            op: LayerOp::Speed(2.0),
        },
    )
    .unwrap();
    for _ in 0..6 {
        w.step();
    }
    assert!(
        (arm_angle(&w) - 1.7).abs() < 1e-4,
        "1.5 s + 6 ticks at 2×: {}",
        arm_angle(&w)
    );
}

#[test]
fn crossfade_blends_then_hands_over_with_one_fade_event() {
    let (mut w, id) = world_with(asset(false), 1);
    w.apply(id, play(2, 0.0, LoopMode::Loop)).unwrap();
    w.step();
    w.apply(
        id,
        Command::Layer {
            layer: 0,
            op: LayerOp::Play {
                clip: 0,
                fade: 0.5,
                easing: Easing::Linear,
                mode: LoopMode::Loop,
            },
        },
    )
    .unwrap();
    let mut fades = 0;
    let mut mid_yaw = None;
    for i in 0..60 {
        w.step();
        fades += w
            .events()
            .iter()
            .filter(|e| e.kind == EventKind::FadeFinished && e.clip == 0)
            .count();
        if i == 14 {
            mid_yaw = Some(root_yaw(&w));
        }
    }
    // Clip 2 turns the root by t/2, clip 0 by t: half-way through the fade the root is between.
    let (a, b): (f32, f32) = (16.0 / 60.0 / 2.0, 15.0 / 60.0);
    let y = mid_yaw.unwrap();
    assert!(
        y > a.min(b) - 1e-3 && y < a.max(b) + 1e-3,
        "mid-fade yaw {y} outside [{a}, {b}]"
    );
    assert_eq!(fades, 1);
    // After the fade only clip 0 plays: yaw = t mod 1 for t = 60 ticks into it.
    let e = (60.0f32 / 60.0) % 1.0;
    let d = (root_yaw(&w) - e).rem_euclid(1.0);
    assert!(d.min(1.0 - d) < 2e-3, "{}", root_yaw(&w));
}

#[test]
fn end_of_clip_event_fires_once_on_the_crossing_tick_at_the_right_sub_tick() {
    let (mut w, id) = world_with(asset(false), 1);
    // 0.5 s clip at speed 0.7: ends at 0.714… s = tick 42.857: during tick 43, 0.857 of the way.
    w.apply(id, play(1, 0.0, LoopMode::Once)).unwrap();
    w.apply(
        id,
        Command::Layer {
            layer: 0,
            op: LayerOp::Speed(0.7),
        },
    )
    .unwrap();
    let mut ended = Vec::new();
    for _ in 0..120 {
        w.step();
        for e in w.events().iter().filter(|e| e.kind == EventKind::ClipEnded) {
            ended.push((e.tick, e.sub_tick));
        }
    }
    assert_eq!(ended.len(), 1, "{ended:?}");
    let (tick, sub) = ended[0];
    let exact: f32 = 0.5 / 0.7 * 60.0;
    assert_eq!(tick, exact.ceil() as u64);
    assert!(
        ((tick as f32 - 1.0 + sub) - exact).abs() < 1e-3,
        "sub-tick {sub}"
    );
}

#[test]
fn loops_and_markers_fire_with_sub_tick_times() {
    let (mut w, id) = world_with(asset(false), 1);
    w.apply(id, play(0, 0.0, LoopMode::Loop)).unwrap();
    let mut loops = Vec::new();
    let mut marks = Vec::new();
    for _ in 0..150 {
        w.step();
        for e in w.events() {
            let t = (e.tick as f32 - 1.0 + e.sub_tick) / 60.0;
            match e.kind {
                EventKind::ClipLooped => loops.push(t),
                EventKind::MarkerReached => marks.push(t),
                _ => {}
            }
        }
    }
    assert_eq!(loops.len(), 2);
    assert!(
        (loops[0] - 1.0).abs() < 1e-4 && (loops[1] - 2.0).abs() < 1e-4,
        "{loops:?}"
    );
    assert_eq!(marks.len(), 3, "{marks:?}");
    for (k, m) in marks.iter().enumerate() {
        assert!((m - (0.25 + k as f32)).abs() < 1e-4, "{marks:?}");
    }
}

#[test]
fn queued_clip_starts_exactly_where_the_current_one_ends_or_at_a_marker() {
    let (mut w, id) = world_with(asset(false), 1);
    w.apply(id, play(1, 0.0, LoopMode::Once)).unwrap();
    w.apply(
        id,
        Command::Layer {
            layer: 0,
            op: LayerOp::Queue(Queued {
                clip: 2,
                fade: 0.0,
                easing: Easing::Linear,
                mode: LoopMode::Loop,
                at_marker: None,
            }),
        },
    )
    .unwrap();
    let mut started = Vec::new();
    for _ in 0..45 {
        w.step();
        started.extend(
            w.events()
                .iter()
                .filter(|e| e.kind == EventKind::ClipStarted && e.clip == 2)
                .map(|e| e.tick),
        );
    }
    assert_eq!(started, vec![30], "0.5 s clip ends on tick 30");
    // 15 ticks into clip 2 (arm angle = t): 0.25 s.
    assert!((arm_angle(&w) - 0.25).abs() < 1e-4, "{}", arm_angle(&w));
    // At a marker: clip 0's marker "mid" (0.25 s).
    let (mut w, id) = world_with(asset(false), 1);
    w.apply(id, play(0, 0.0, LoopMode::Loop)).unwrap();
    w.apply(
        id,
        Command::Layer {
            layer: 0,
            op: LayerOp::Queue(Queued {
                clip: 1,
                fade: 0.1,
                easing: Easing::QuadInOut,
                mode: LoopMode::Loop,
                at_marker: Some(0),
            }),
        },
    )
    .unwrap();
    let mut at = None;
    for _ in 0..30 {
        w.step();
        if let Some(e) = w
            .events()
            .iter()
            .find(|e| e.kind == EventKind::ClipStarted && e.clip == 1)
        {
            at = Some(e.tick);
        }
    }
    assert_eq!(at, Some(15));
}

#[test]
fn stop_fades_the_layer_out() {
    let (mut w, id) = world_with(asset(false), 1);
    w.apply(id, play(2, 0.0, LoopMode::Loop)).unwrap();
    w.step();
    w.apply(
        id,
        Command::Layer {
            layer: 0,
            op: LayerOp::Stop {
                fade: 0.1,
                easing: Easing::Linear,
            },
        },
    )
    .unwrap();
    for _ in 0..7 {
        w.step();
    }
    assert!(!w.characters()[0].controller.is_playing(0));
    assert_eq!(
        w.characters()[0].pose,
        w.characters()[0].asset.skeleton.rest_pose()
    );
}

#[test]
fn masked_overlay_moves_only_its_subtree_and_layer_weight_ramps() {
    let (mut w, id) = world_with(asset(false), 1);
    w.apply(id, play(2, 0.0, LoopMode::Loop)).unwrap();
    w.apply(
        id,
        Command::Layer {
            layer: 1,
            op: LayerOp::Play {
                clip: 0,
                fade: 0.0,
                easing: Easing::Linear,
                mode: LoopMode::Loop,
            },
        },
    )
    .unwrap();
    w.apply(
        id,
        Command::Layer {
            layer: 1,
            op: LayerOp::Weight {
                weight: 0.0,
                duration: 0.0,
                easing: Easing::Linear,
            },
        },
    )
    .unwrap();
    w.apply(
        id,
        Command::Layer {
            layer: 1,
            op: LayerOp::Weight {
                weight: 1.0,
                duration: 0.5,
                easing: Easing::Smoothstep,
            },
        },
    )
    .unwrap();
    let mut finished = 0;
    for _ in 0..30 {
        w.step();
        finished += w
            .events()
            .iter()
            .filter(|e| e.kind == EventKind::FadeFinished && e.layer == 1)
            .count();
    }
    assert_eq!(finished, 1);
    // Both clips turn the arm by t; the leg follows only the base (t/2), the root too.
    let c = &w.characters()[0];
    let leg = 2.0 * c.pose[2].rotation.z.atan2(c.pose[2].rotation.w);
    assert!((leg - 0.25).abs() < 1e-4, "leg from the base: {leg}");
    assert!((root_yaw(&w) - 0.25).abs() < 1e-4);
}

#[test]
fn additive_layer_adds_its_offset_from_the_first_frame() {
    let (mut w, id) = world_with(asset(false), 1);
    w.apply(id, play(2, 0.0, LoopMode::Loop)).unwrap();
    w.apply(
        id,
        Command::Layer {
            layer: 2,
            op: LayerOp::Play {
                clip: 0,
                fade: 0.0,
                easing: Easing::Linear,
                mode: LoopMode::Loop,
            },
        },
    )
    .unwrap();
    w.apply(
        id,
        Command::Layer {
            layer: 2,
            op: LayerOp::Weight {
                weight: 0.5,
                duration: 0.0,
                easing: Easing::Linear,
            },
        },
    )
    .unwrap();
    for _ in 0..30 {
        w.step();
    }
    // Base leg t/2 = 0.25; the additive adds half of clip 0's leg offset (t/1 − 0) = 0.25.
    let q = w.characters()[0].pose[2].rotation;
    let leg = 2.0 * q.z.atan2(q.w);
    assert!((leg - 0.5).abs() < 2e-3, "{leg}");
}

#[test]
fn blend_space_keeps_clips_of_different_lengths_in_phase() {
    let (mut w, id) = world_with(asset(false), 1);
    // Both clips turn the root by the *normalised* phase; in phase, any blend gives the same.
    w.apply(
        id,
        Command::Layer {
            layer: 0,
            op: LayerOp::PlaySpace {
                space: 0,
                fade: 0.0,
                easing: Easing::Linear,
                param: [0.5, 0.0],
            },
        },
    )
    .unwrap();
    let mut transitions = 0;
    for i in 0..40 {
        if i == 10 {
            w.apply(
                id,
                Command::Layer {
                    layer: 0,
                    op: LayerOp::SetParam {
                        param: [0.9, 0.0],
                        duration: 0.1,
                        easing: Easing::Linear,
                    },
                },
            )
            .unwrap();
        }
        w.step();
        transitions += w
            .events()
            .iter()
            .filter(|e| e.kind == EventKind::BlendTransition)
            .count();
    }
    // Period at 0.9: 0.1·1 + 0.9·0.5 = 0.55 s. The phase is the integral of dt / period.
    let yaw = root_yaw(&w);
    let expected = {
        let mut phase = 0.0f32;
        for i in 0..40 {
            let p = if i < 10 {
                0.5
            } else {
                (0.5 + 0.4 * ((i - 9) as f32 / 6.0).min(1.0)).min(0.9)
            };
            phase += (1.0 / 60.0) / ((1.0 - p) * 1.0 + p * 0.5);
        }
        phase.fract()
    };
    assert!(
        (yaw - expected).abs() < 0.02,
        "in phase: yaw {yaw} vs phase {expected}"
    );
    assert_eq!(
        transitions, 1,
        "dominant clip changed once (to the short clip)"
    );
}

#[test]
fn root_motion_moves_the_character_over_loops_and_holds_the_root_in_place() {
    let (mut w, id) = world_with(asset(true), 1);
    // "twice": no translation, so use "long" (1 m per 1 s loop), looping, for 3.5 s.
    w.apply(id, play(0, 0.0, LoopMode::Loop)).unwrap();
    for _ in 0..210 {
        w.step();
    }
    let c = &w.characters()[0];
    // The root turns by 1 rad per loop while moving +x in its start frame: the path is a
    // polyline; compare with the composition of the clip's own motion.
    let mut expected = Transform::IDENTITY;
    // Within one loop the root is at x = u, yaw = u (u = clip time); each loop starts in the
    // frame where the previous one ended.
    let mut go = |from: f32, to: f32| {
        let d = Quat::from_rotation_y(-from) * Vec3::new(to - from, 0.0, 0.0);
        expected.translation += expected.rotation * d;
        expected.rotation *= Quat::from_rotation_y(to - from);
    };
    let dt = 1.0f64 / 60.0;
    for i in 0..210 {
        let (t0, t1) = (i as f64 * dt, (i + 1) as f64 * dt);
        let (k0, k1) = (t0.floor(), t1.floor());
        if k1 > k0 {
            go((t0 - k0) as f32, 1.0);
            go(0.0, (t1 - k1) as f32);
        } else {
            go((t0 - k0) as f32, (t1 - k0) as f32);
        }
    }
    let err = (c.world.translation - expected.translation).length();
    assert!(
        err < 2e-3,
        "world {:?} vs expected {:?}",
        c.world.translation,
        expected.translation
    );
    assert!(c.world.translation.length() > 1.5, "it moved");
    // In place: the root's own translation stays at the clip start.
    assert!(c.pose[0].translation.x.abs() < 1e-5 && root_yaw(&w).abs() < 1e-4);
}

#[test]
fn morph_weights_follow_the_clip_until_a_command_ramps_them() {
    let (mut w, id) = world_with(asset(false), 1);
    w.apply(id, play(2, 0.0, LoopMode::Loop)).unwrap();
    for _ in 0..30 {
        w.step();
    }
    assert!((w.characters()[0].morph[0] - 0.25).abs() < 1e-4);
    w.apply(
        id,
        Command::Morph {
            index: 0,
            target: Some((1.0, 0.5, Easing::SineInOut)),
        },
    )
    .unwrap();
    let mut done = 0;
    for _ in 0..30 {
        w.step();
        done += w
            .events()
            .iter()
            .filter(|e| e.kind == EventKind::FadeFinished && e.layer == u8::MAX)
            .count();
    }
    assert_eq!(w.characters()[0].morph[0], 1.0);
    assert_eq!(done, 1);
    w.apply(
        id,
        Command::Morph {
            index: 0,
            target: None,
        },
    )
    .unwrap();
    w.step();
    assert!(
        (w.characters()[0].morph[0] - (61.0 / 60.0 / 2.0)).abs() < 1e-3,
        "{}",
        w.characters()[0].morph[0]
    );
    assert!(
        w.apply(
            id,
            Command::Morph {
                index: 3,
                target: Some((1.0, 0.0, Easing::Linear))
            }
        )
        .is_err()
    );
}

#[test]
fn bad_commands_are_typed_errors_and_change_nothing() {
    let (mut w, id) = world_with(asset(false), 1);
    assert!(w.apply(id, play(9, 0.0, LoopMode::Loop)).is_err());
    assert!(w.apply(id, play(0, -1.0, LoopMode::Loop)).is_err());
    assert!(
        w.apply(
            id,
            Command::Layer {
                layer: 7,
                op: LayerOp::Speed(1.0)
            }
        )
        .is_err()
    );
    assert!(
        w.apply(
            id,
            Command::Layer {
                layer: 0,
                op: LayerOp::Speed(f32::NAN)
            }
        )
        .is_err()
    );
    assert!(w.apply(99, play(0, 0.0, LoopMode::Loop)).is_err());
    assert!(
        w.schedule(0, id, play(0, 0.0, LoopMode::Loop)).is_err(),
        "tick 0 is in the past"
    );
    assert!(!w.characters()[0].controller.is_playing(0));
}

#[test]
fn output_is_identical_whatever_the_thread_count() {
    let run = |threads: usize| {
        let mut w = World::new(HZ, threads).unwrap();
        let a = Arc::new(asset(true));
        for i in 0..64 {
            let id = w.spawn(
                a.clone(),
                Transform {
                    translation: Vec3::new(i as f32, 0.0, 0.0),
                    ..Transform::IDENTITY
                },
            );
            w.apply(id, play((i % 3) as u16, 0.0, LoopMode::Loop))
                .unwrap();
            w.schedule(
                10 + i as u64,
                id,
                Command::Layer {
                    layer: 1,
                    op: LayerOp::Play {
                        clip: 2,
                        fade: 0.2,
                        easing: Easing::CubicInOut,
                        mode: LoopMode::Loop,
                    },
                },
            )
            .unwrap();
        }
        let mut digest = [0u8; 32];
        for _ in 0..120 {
            w.step();
            digest = w.digest_tick(&digest);
        }
        digest
    };
    let one = run(1);
    assert_eq!(one, run(2));
    assert_eq!(one, run(1), "and across runs");
}

#[test]
fn a_synced_layer_follows_the_base_phase_across_clip_lengths() {
    let (mut w, id) = world_with(asset(false), 1);
    // Base: the 1 s clip at 0.8× speed; synced overlay: the 2 s clip (arm angle = its time).
    w.apply(id, play(0, 0.0, LoopMode::Loop)).unwrap();
    w.apply(
        id,
        Command::Layer {
            layer: 0,
            op: LayerOp::Speed(0.8),
        },
    )
    .unwrap();
    w.apply(
        id,
        Command::Layer {
            layer: 3,
            op: LayerOp::Play {
                clip: 2,
                fade: 0.0,
                easing: Easing::Linear,
                mode: LoopMode::Loop,
            },
        },
    )
    .unwrap();
    let mut loops = Vec::new();
    for _ in 0..90 {
        w.step();
        loops.extend(
            w.events()
                .iter()
                .filter(|e| e.kind == EventKind::ClipLooped)
                .map(|e| (e.layer, e.tick)),
        );
    }
    // 90 ticks × 0.8 = 1.2 base cycles → the 2 s clip is at 0.2 × 2 = 0.4 s.
    assert!((arm_angle(&w) - 0.4).abs() < 1e-3, "{}", arm_angle(&w));
    // Both layers wrap on the same tick.
    let base: Vec<u64> = loops
        .iter()
        .filter(|(l, _)| *l == 0)
        .map(|(_, t)| *t)
        .collect();
    let synced: Vec<u64> = loops
        .iter()
        .filter(|(l, _)| *l == 3)
        .map(|(_, t)| *t)
        .collect();
    assert_eq!(base, synced);
    assert_eq!(base.len(), 1);
}

#[test]
fn ping_pong_turns_at_each_end_and_plays_backwards_between() {
    let (mut w, id) = world_with(asset(false), 1);
    w.apply(id, play(0, 0.0, LoopMode::PingPong)).unwrap();
    let mut turns = Vec::new();
    for _ in 0..150 {
        w.step();
        turns.extend(
            w.events()
                .iter()
                .filter(|e| e.kind == EventKind::ClipLooped)
                .map(|e| (e.tick as f32 - 1.0 + e.sub_tick) / 60.0),
        );
    }
    assert_eq!(turns.len(), 2, "{turns:?}");
    assert!((turns[0] - 1.0).abs() < 1e-4 && (turns[1] - 2.0).abs() < 1e-4);
    // 2.5 s: half-way back up again → clip time 0.5 (arm angle = clip time).
    assert!((arm_angle(&w) - 0.5).abs() < 1e-3, "{}", arm_angle(&w));
}
