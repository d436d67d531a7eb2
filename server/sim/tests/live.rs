//! Live takes in the world: pushed samples replace the controller's pose at their tick
//! through the causal filter, a tick without one holds, bad samples are refused without
//! losing the take, and a world saved mid-take and restored goes on with the same bits.

use std::sync::Arc;

use rigstream_anim::glam::{Quat, Vec3};
use rigstream_anim::{Clip, Interpolation, NO_PARENT, Skeleton, Track, Transform};
use rigstream_mocap::LiveFilterSpec;
use rigstream_sim::live::{LiveCommand, LiveSample};
use rigstream_sim::{CharacterAsset, Command, LayerDef, World};

/// Root + arm, with a clip that swings the arm (what the controller would show).
fn asset() -> Arc<CharacterAsset> {
    let sk = Skeleton::new(
        vec!["root".into(), "arm".into()],
        vec![NO_PARENT, 0],
        vec![
            Transform::IDENTITY,
            Transform {
                translation: Vec3::Y,
                ..Transform::IDENTITY
            },
        ],
    )
    .unwrap();
    let times = vec![0.0, 1.0];
    let arm = vec![Quat::IDENTITY, Quat::from_rotation_x(1.0)];
    let clip = Clip::new(
        "swing".into(),
        vec![],
        vec![Track::new(1, Interpolation::Linear, times, arm, 1, "a").unwrap()],
        vec![],
        vec![],
        2,
        0,
    )
    .unwrap();
    let layers = vec![LayerDef {
        name: "base".into(),
        ..Default::default()
    }];
    Arc::new(CharacterAsset::new("live".into(), sk, vec![clip], layers, None).unwrap())
}

fn sample(sequence: u64, angle: f32) -> LiveCommand {
    LiveCommand::Sample(LiveSample {
        sequence,
        rotations: vec![
            Quat::from_rotation_y(angle * 0.5),
            Quat::from_rotation_z(angle),
        ],
        root_translation: Some(Vec3::new(angle, 0.9, 0.0)),
        sent_unix_ns: 0,
    })
}

fn world(filter: LiveFilterSpec) -> (World, u32) {
    let mut w = World::new(120, 1).unwrap();
    let a = asset();
    let id = w.spawn(a, Transform::IDENTITY);
    w.apply(id, Command::play_looping(0)).unwrap();
    w.schedule_live(
        1,
        id,
        LiveCommand::Start {
            filter,
            rate_hz: 120.0,
            root: 0,
        },
    )
    .unwrap();
    (w, id)
}

#[test]
fn samples_drive_the_pose_at_their_tick_and_a_tick_without_one_holds() {
    let (mut w, id) = world(LiveFilterSpec::None);
    w.schedule_live(1, id, sample(1, 0.3)).unwrap();
    // Two samples at one tick: both applied in order, the second shown.
    w.schedule_live(2, id, sample(2, 0.4)).unwrap();
    w.schedule_live(2, id, sample(3, 0.5)).unwrap();
    w.step();
    let c = w.character(id).unwrap();
    assert!(
        c.pose[1].rotation.angle_between(Quat::from_rotation_z(0.3)) < 1e-6,
        "the sample, not the clip's swing"
    );
    assert_eq!(c.pose[0].translation, Vec3::new(0.3, 0.9, 0.0));
    assert_eq!(
        c.pose[1].translation,
        Vec3::Y,
        "joints keep their rest translation"
    );
    w.step();
    let c = w.character(id).unwrap();
    assert!(c.pose[1].rotation.angle_between(Quat::from_rotation_z(0.5)) < 1e-6);
    assert_eq!(c.live.as_ref().unwrap().sequence, 3);
    assert_eq!(c.live.as_ref().unwrap().samples, 3);
    let held = c.pose.clone();
    w.step();
    assert_eq!(
        w.character(id).unwrap().pose,
        held,
        "no sample: the pose holds"
    );
    // End: back to the controller's clip.
    w.schedule_live(w.tick() + 1, id, LiveCommand::End).unwrap();
    w.step();
    let c = w.character(id).unwrap();
    assert!(c.live.is_none());
    assert!(c.pose[1].rotation.angle_between(Quat::IDENTITY) > 1e-3);
}

#[test]
fn a_bad_sample_is_refused_and_the_take_goes_on() {
    let (mut w, id) = world(LiveFilterSpec::None);
    w.schedule_live(1, id, sample(5, 0.3)).unwrap();
    w.step();
    let nan = LiveCommand::Sample(LiveSample {
        sequence: 6,
        rotations: vec![Quat::IDENTITY, Quat::from_xyzw(f32::NAN, 0.0, 0.0, 1.0)],
        root_translation: None,
        sent_unix_ns: 0,
    });
    let short = LiveCommand::Sample(LiveSample {
        sequence: 7,
        rotations: vec![Quat::IDENTITY],
        root_translation: None,
        sent_unix_ns: 0,
    });
    for bad in [nan, short, sample(5, 0.9)] {
        w.schedule_live(w.tick() + 1, id, bad).unwrap();
        w.step();
        assert_eq!(w.rejected().len(), 1, "{:?}", w.rejected());
        let c = w.character(id).unwrap();
        assert_eq!(c.live.as_ref().unwrap().sequence, 5, "the take is kept");
        assert!(c.pose[1].rotation.angle_between(Quat::from_rotation_z(0.3)) < 1e-6);
    }
    w.schedule_live(w.tick() + 1, id, sample(8, 0.6)).unwrap();
    w.step();
    assert!(w.rejected().is_empty());
    assert_eq!(w.character(id).unwrap().live.as_ref().unwrap().sequence, 8);
}

#[test]
fn a_world_saved_mid_take_goes_on_with_the_same_bits() {
    let filter = LiveFilterSpec::Butterworth {
        cutoff_hz: 6.0,
        order: 4,
    };
    let angle = |i: u64| (i as f32 * 0.05).sin() + 0.02 * ((i * 7919) % 5) as f32;
    let run = |save_at: Option<u64>| {
        let (mut w, id) = world(filter);
        let mut poses = Vec::new();
        for i in 1..=120u64 {
            w.schedule_live(i, id, sample(i, angle(i))).unwrap();
        }
        for t in 1..=120u64 {
            if save_at == Some(t) {
                let state = w.save_state(|_| "live".into());
                let json = serde_json::to_string(&state).unwrap();
                let mut fresh = World::new(120, 2).unwrap();
                let a = w.character(id).unwrap().asset.clone();
                fresh
                    .restore_state(serde_json::from_str(&json).unwrap(), |_| Some(a.clone()))
                    .unwrap();
                w = fresh;
            }
            w.step();
            poses.push(w.character(id).unwrap().pose.clone());
        }
        poses
    };
    let straight = run(None);
    assert_eq!(run(Some(60)), straight);
    // The filter smooths: the shown arm lags the raw sample.
    let last = straight[119][1].rotation;
    assert!(last.angle_between(Quat::from_rotation_z(angle(120))) > 1e-4);
}

#[test]
fn the_next_push_follows_what_is_scheduled() {
    let (mut w, id) = world(LiveFilterSpec::None);
    assert_eq!(
        w.live_sequence_scheduled(id),
        Some(0),
        "started, no sample yet"
    );
    w.schedule_live(1, id, sample(4, 0.1)).unwrap();
    assert_eq!(w.live_sequence_scheduled(id), Some(4));
    w.step();
    assert_eq!(w.live_sequence_scheduled(id), Some(4));
    w.schedule_live(2, id, LiveCommand::End).unwrap();
    assert_eq!(w.live_sequence_scheduled(id), None);
}
