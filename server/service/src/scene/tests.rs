//! Membership and fan-out on a real scene: a SQLite store in a temporary directory, the
//! bundled Fox uploaded to its library, and the actor driven tick by tick on the test's
//! thread (no scene thread, no sockets).

use std::sync::Arc;

use rigstream_codec::{Decoder, Layout};
use rigstream_proto::v1 as pb;

use super::actor::{Actor, SceneSpec};
use crate::config::Limits;
use crate::library::AssetLibrary;
use crate::metrics::Metrics;
use crate::store::Store;

/// Three Foxes on a line at x = 0, 10 and 20 m.
const SCENE: &str = r#"
seed = 1
tick_rate = 60
asset = [{ name = "fox", file = "Fox.glb" }]
character = [
    { name = "a", asset = "fox", clip = "Walk", position = [0.0, 0.0, 0.0] },
    { name = "b", asset = "fox", clip = "Run", position = [10.0, 0.0, 0.0] },
    { name = "c", asset = "fox", clip = "Survey", position = [20.0, 0.0, 0.0] },
]
"#;

fn actor(limits: Limits) -> (Actor, std::path::PathBuf) {
    let dir = std::env::temp_dir().join(format!(
        "rigstream-scene-test-{}-{}",
        std::process::id(),
        rand_suffix()
    ));
    std::fs::create_dir_all(&dir).unwrap();
    let store = Arc::new(Store::open(&dir).unwrap());
    store.create_tenant("t", "t").unwrap();
    let library = Arc::new(AssetLibrary::new(store.clone()));
    let fox = std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/../../assets/Fox.glb")).unwrap();
    library
        .upload("t", "Fox.glb", &fox, 0.0, usize::MAX, u64::MAX)
        .unwrap();
    let spec = SceneSpec {
        id: "s".into(),
        tenant_id: "t".into(),
        name: "s".into(),
        scenario: SCENE.into(),
        tick_rate_hz: 0,
    };
    let metrics = Arc::new(Metrics::default());
    let a = Actor::build(&spec, &[], store, library, metrics, limits).unwrap();
    (a, dir)
}

fn rand_suffix() -> u64 {
    use std::sync::atomic::{AtomicU64, Ordering};
    static N: AtomicU64 = AtomicU64::new(0);
    N.fetch_add(1, Ordering::Relaxed)
}

fn tick(a: &mut Actor) {
    a.sim.step();
    a.after_tick();
}

/// Every batch the subscriber has queued.
fn drain(s: &mut super::Subscription) -> Vec<pb::ServerMessage> {
    let mut out = Vec::new();
    while let Ok(b) = s.rx.try_recv() {
        out.extend(
            b.iter()
                .map(|m| prost::Message::decode(m.as_ref()).expect("a ServerMessage")),
        );
    }
    out
}

fn frames(ms: &[pb::ServerMessage]) -> Vec<&pb::Frame> {
    ms.iter()
        .filter_map(|m| match &m.message {
            Some(pb::server_message::Message::Frame(f)) => Some(f),
            _ => None,
        })
        .collect()
}

fn added(ms: &[pb::ServerMessage]) -> Vec<&pb::CharacterAdded> {
    ms.iter()
        .filter_map(|m| match &m.message {
            Some(pb::server_message::Message::CharacterAdded(c)) => Some(c),
            _ => None,
        })
        .collect()
}

fn ids(f: &pb::Frame) -> Vec<u64> {
    f.characters.iter().map(|c| c.character_id).collect()
}

#[test]
fn members_follow_the_sphere_and_leave_with_a_removal() {
    let (mut a, _dir) = actor(Limits::default());
    let mut near = a
        .add_subscriber(
            &pb::SubscribeRequest {
                interest: Some(pb::Sphere {
                    center: Some(pb::Vec3 {
                        x: 9.0,
                        y: 0.0,
                        z: 0.0,
                    }),
                    radius: 5.0,
                }),
                ..Default::default()
            },
            "test",
        )
        .unwrap();
    tick(&mut a);
    let first = drain(&mut near);
    let b = a.sim.runner.scenario.world.characters()[1].id;
    assert_eq!(
        added(&first)
            .iter()
            .map(|c| c.character_id)
            .collect::<Vec<_>>(),
        vec![u64::from(b)]
    );
    assert_eq!(ids(frames(&first)[0]), vec![u64::from(b)]);
    assert_eq!(a.chains.len(), 1, "only the watched character has chains");

    // `b` walks out of the sphere: it is listed as removed and its chain dropped.
    let now = a.sim.tick();
    let mut away = a.sim.runner.scenario.world.characters()[1].world;
    away.translation.x = 100.0;
    a.sim
        .runner
        .scenario
        .world
        .schedule(now + 1, b, rigstream_sim::Command::Place(away))
        .unwrap();
    tick(&mut a);
    let second = drain(&mut near);
    let f = frames(&second)[0];
    assert!(f.characters.is_empty());
    assert_eq!(f.removed_characters, vec![u64::from(b)]);
    assert_eq!(a.chains.len(), 0, "the last member's chain is released");
}

#[test]
fn subscribers_on_one_key_share_one_encode_and_get_equal_payloads() {
    let (mut a, _dir) = actor(Limits::default());
    let req = pb::SubscribeRequest::default();
    let mut s1 = a.add_subscriber(&req, "test").unwrap();
    let mut s2 = a.add_subscriber(&req, "test").unwrap();
    let exact = pb::SubscribeRequest {
        profile: pb::Profile::Exact as i32,
        ..Default::default()
    };
    let mut s3 = a.add_subscriber(&exact, "test").unwrap();
    for _ in 0..3 {
        tick(&mut a);
    }
    let (m1, m2, m3) = (drain(&mut s1), drain(&mut s2), drain(&mut s3));
    assert_eq!(frames(&m1).len(), 3);
    for (f1, f2) in frames(&m1).iter().zip(frames(&m2)) {
        assert_eq!(ids(f1), ids(f2));
        for (c1, c2) in f1.characters.iter().zip(&f2.characters) {
            assert_eq!(c1.payload, c2.payload, "one chain, the same bytes");
        }
    }
    let last1 = frames(&m1)[2];
    let last3 = frames(&m3)[2];
    assert_ne!(
        last1.characters[0].payload, last3.characters[0].payload,
        "another profile is another chain"
    );
    // Two chains (preview, exact) per character, each encoded once per tick.
    for id in ids(last1) {
        let chains = a.chains.get_mut(id as u32).unwrap();
        assert_eq!(chains.len(), 2);
        for chain in chains.due(3) {
            assert_eq!(chain.frames_encoded, 3, "one encode per tick per chain");
        }
    }
}

#[test]
fn a_full_queue_skips_frames_then_resyncs_with_keyframes_that_decode() {
    let limits = Limits {
        subscriber_queue: 2,
        ..Limits::default()
    };
    let (mut a, _dir) = actor(limits);
    let mut s = a
        .add_subscriber(&pb::SubscribeRequest::default(), "test")
        .unwrap();
    for _ in 0..5 {
        tick(&mut a);
    }
    // Two batches fit; the three ticks after them were skipped.
    let early = drain(&mut s);
    assert_eq!(frames(&early).len(), 2);
    tick(&mut a);
    let late = drain(&mut s);
    let f = frames(&late)[0];
    assert_eq!(f.skipped_ticks, 3, "the frame says how many it skipped");
    assert_eq!(f.tick, 6);
    // The resync frame carries keyframes: a fresh decoder reads them without history.
    let layouts: Vec<Layout> = added(&early)
        .iter()
        .map(|c| {
            let bytes = &c.skeleton.as_ref().unwrap().codec_layout;
            Layout::read(&mut rigstream_codec::bytes::ByteReader::new(bytes)).unwrap()
        })
        .collect();
    for (c, layout) in f.characters.iter().zip(layouts) {
        let mut d = Decoder::new(Arc::new(layout));
        d.decode(f.tick, &c.payload)
            .expect("a resync frame decodes from nothing");
    }
    assert_eq!(a.metrics.resyncs.get(), 1);
    assert_eq!(a.metrics.frames_dropped.get(), 3);
}

#[test]
fn joiners_past_the_frame_byte_budget_wait_and_hold_no_chain() {
    // A budget of 0 bytes: the first joiner always fits, the rest wait (the frame's
    // members already spend the budget, so here they wait for good).
    let limits = Limits {
        max_frame_bytes: 0,
        ..Limits::default()
    };
    let (mut a, _dir) = actor(limits);
    let mut s = a
        .add_subscriber(&pb::SubscribeRequest::default(), "test")
        .unwrap();
    for t in 1..=3u64 {
        tick(&mut a);
        let ms = drain(&mut s);
        let f = frames(&ms)[0];
        assert_eq!(ids(f).len(), 1, "tick {t}: one character in the frame");
        assert_eq!(added(&ms).len(), usize::from(t == 1), "tick {t}");
        assert_eq!(
            a.chains.len(),
            1,
            "tick {t}: deferred joiners release their chain"
        );
    }
}

/// Every batch the subscriber has queued, as the transports get them.
fn drain_raw(s: &mut super::Subscription) -> Vec<prost::bytes::Bytes> {
    let mut out = Vec::new();
    while let Ok(b) = s.rx.try_recv() {
        out.extend(b);
    }
    out
}

#[test]
fn equal_subscribers_share_one_built_frame_and_others_get_their_own() {
    let (mut a, _dir) = actor(Limits::default());
    let all = pb::SubscribeRequest {
        events: true,
        ..Default::default()
    };
    let (mut s1, mut s2) = (
        a.add_subscriber(&all, "test").unwrap(),
        a.add_subscriber(&all, "test").unwrap(),
    );
    let two = pb::SubscribeRequest {
        character_ids: vec![0, 1],
        events: true,
        ..Default::default()
    };
    let mut s3 = a.add_subscriber(&two, "test").unwrap();
    let exact = pb::SubscribeRequest {
        profile: pb::Profile::Exact as i32,
        events: true,
        ..Default::default()
    };
    let mut s4 = a.add_subscriber(&exact, "test").unwrap();
    // The first tick: every subscriber's members are fresh, so each gets its own frame.
    tick(&mut a);
    assert_eq!(a.metrics.frames_built.get(), 4);
    for s in [&mut s1, &mut s2, &mut s3, &mut s4] {
        drain_raw(s);
    }
    for t in 2..=40u64 {
        let before = a.metrics.frames_built.get();
        tick(&mut a);
        // s1 and s2 share one build; s3 (other members) and s4 (other profile) have theirs.
        assert_eq!(a.metrics.frames_built.get() - before, 3, "tick {t}");
        let (r1, r2, r3, r4) = (
            drain_raw(&mut s1),
            drain_raw(&mut s2),
            drain_raw(&mut s3),
            drain_raw(&mut s4),
        );
        assert_eq!((r1.len(), r2.len(), r3.len(), r4.len()), (1, 1, 1, 1));
        assert_eq!(r1[0], r2[0], "tick {t}: equal subscribers, equal bytes");
        assert_eq!(r1[0].as_ptr(), r2[0].as_ptr(), "tick {t}: one buffer");
        assert_ne!(r1[0], r3[0]);
        assert_ne!(r1[0], r4[0]);
        let f: pb::ServerMessage = prost::Message::decode(r1[0].as_ref()).unwrap();
        let f = frames(std::slice::from_ref(&f))[0].clone();
        assert_eq!((f.tick, ids(&f)), (t, vec![0, 1, 2]));
    }
    assert_eq!(a.metrics.frames_sent.get(), 4 * 40);
}

#[test]
fn a_joint_list_that_names_no_joint_is_refused() {
    let (mut a, _dir) = actor(Limits::default());
    let bad = pb::SubscribeRequest {
        joints: vec!["no_such_joint".into(), "nor_this".into()],
        ..Default::default()
    };
    let e = a.add_subscriber(&bad, "test").unwrap_err().to_string();
    assert!(e.contains("no_such_joint"), "{e}");
    assert!(a.subs.is_empty(), "nothing was added");
    let head = pb::SubscribeRequest {
        joints: vec!["b_Head_05".into(), "no_such_joint".into()],
        ..Default::default()
    };
    a.add_subscriber(&head, "test")
        .expect("one name that is a joint is enough");
}

#[test]
fn watching_changes_nothing_and_a_skipped_character_joins_with_its_true_pose() {
    let (mut alone, _d1) = actor(Limits::default());
    let (mut watched, _d2) = actor(Limits::default());
    let ids = |v: Vec<u64>| pb::SubscribeRequest {
        character_ids: v,
        events: true,
        ..Default::default()
    };
    let _subs = [
        watched
            .add_subscriber(&pb::SubscribeRequest::default(), "test")
            .unwrap(),
        watched.add_subscriber(&ids(vec![1]), "test").unwrap(),
        watched.add_subscriber(&ids(vec![2]), "test").unwrap(),
    ];
    for t in 1..=90u64 {
        tick(&mut alone);
        tick(&mut watched);
        let (a, w) = (&alone.sim.runner, &watched.sim.runner);
        assert_eq!(a.digest_hex(), w.digest_hex(), "tick {t}");
        assert_eq!(
            a.scenario.world.events(),
            w.scenario.world.events(),
            "tick {t}"
        );
    }
    let (ea, ew) = (
        alone.metrics.evaluated_characters.get(),
        watched.metrics.evaluated_characters.get(),
    );
    assert_eq!(ew, 3 * 90, "every watched character every tick");
    assert!(ea < ew / 10, "the unwatched scene evaluated {ea} poses");
    // Character 2, never evaluated in `alone` since its first tick, is watched from now on.
    let mut late = alone.add_subscriber(&ids(vec![2]), "test").unwrap();
    tick(&mut alone);
    tick(&mut watched);
    let c = |a: &Actor| {
        a.sim
            .runner
            .scenario
            .world
            .character(2)
            .unwrap()
            .pose
            .clone()
    };
    let (mine, truth) = (c(&alone), c(&watched));
    let bits = |p: &[rigstream_anim::Transform]| {
        p.iter()
            .flat_map(|t| {
                t.rotation
                    .to_array()
                    .into_iter()
                    .chain(t.translation.to_array())
            })
            .map(f32::to_bits)
            .collect::<Vec<_>>()
    };
    assert_eq!(
        bits(&mine),
        bits(&truth),
        "the pose an always-evaluated run has"
    );
    let ms = drain(&mut late);
    let layout = {
        let bytes = &added(&ms)[0].skeleton.as_ref().unwrap().codec_layout;
        Layout::read(&mut rigstream_codec::bytes::ByteReader::new(bytes)).unwrap()
    };
    let f = frames(&ms)[0];
    let mut d = Decoder::new(Arc::new(layout));
    d.decode(f.tick, &f.characters[0].payload).unwrap();
    let mut p = rigstream_codec::DecodedPose::new(d.layout());
    d.pose(&mut p).unwrap();
    for (j, (got, want)) in p.local.iter().zip(&truth).enumerate() {
        let angle = got.rotation.angle_between(want.rotation);
        assert!(
            angle < 0.01,
            "joint {j}: decoded {angle} rad from the true pose"
        );
    }
}

#[test]
fn a_revision_records_what_its_files_resolved_to_and_a_shadowing_upload_is_found() {
    use crate::store::{PUBLIC_TENANT, SceneRow};
    let dir = std::env::temp_dir().join(format!(
        "rigstream-revision-test-{}-{}",
        std::process::id(),
        rand_suffix()
    ));
    std::fs::create_dir_all(&dir).unwrap();
    let store = Arc::new(Store::open(&dir).unwrap());
    store.create_tenant("t", "t").unwrap();
    let library = Arc::new(AssetLibrary::new(store.clone()));
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../../assets/");
    let fox = std::fs::read(format!("{root}Fox.glb")).unwrap();
    let bundled = library
        .upload(PUBLIC_TENANT, "Fox.glb", &fox, 0.0, usize::MAX, u64::MAX)
        .unwrap();
    let row = SceneRow {
        id: "s".into(),
        tenant_id: "t".into(),
        name: "s".into(),
        tick_rate_hz: 60,
        scenario: SCENE.into(),
    };
    store.insert_scene(&row, None).unwrap();
    let spec = SceneSpec {
        id: "s".into(),
        tenant_id: "t".into(),
        name: "s".into(),
        scenario: SCENE.into(),
        tick_rate_hz: 0,
    };
    let build = || {
        let metrics = Arc::new(Metrics::default());
        Actor::build(
            &spec,
            &[],
            store.clone(),
            library.clone(),
            metrics,
            Limits::default(),
        )
        .unwrap()
    };
    let first = build();
    let recorded = store.revision_assets("s").unwrap();
    assert_eq!(
        recorded,
        vec![("Fox.glb".to_owned(), bundled.row.hash.clone())]
    );
    assert!(super::actor::check_revision_assets("s", &first.sim, &store).is_empty());
    // The tenant uploads other bytes under the bundled file's name: the scenario now resolves
    // to them, which the check names.
    let man = std::fs::read(format!("{root}CesiumMan.glb")).unwrap();
    library
        .upload("t", "Fox.glb", &man, 0.0, usize::MAX, u64::MAX)
        .unwrap();
    let man_scene = "seed = 1\ntick_rate = 60\nasset = [{ name = \"fox\", file = \"Fox.glb\" }]\ncharacter = [{ name = \"a\", asset = \"fox\", clip = \"0\" }]\n";
    let spec2 = SceneSpec {
        scenario: man_scene.into(),
        ..spec.clone()
    };
    let metrics = Arc::new(Metrics::default());
    let second = Actor::build(
        &spec2,
        &[],
        store.clone(),
        library.clone(),
        metrics,
        Limits::default(),
    )
    .unwrap();
    assert_eq!(
        super::actor::check_revision_assets("s", &second.sim, &store),
        vec!["Fox.glb".to_owned()]
    );
}

/// Decodes every character frame of `ms` with decoders made from its `CharacterAdded`
/// layouts (kept in `decoders` across calls); the ticks of the frames.
fn decode_all(
    ms: &[pb::ServerMessage],
    decoders: &mut std::collections::HashMap<u64, Decoder>,
) -> Vec<u64> {
    let mut ticks = Vec::new();
    for m in ms {
        match &m.message {
            Some(pb::server_message::Message::CharacterAdded(c)) => {
                let bytes = &c.skeleton.as_ref().unwrap().codec_layout;
                let layout =
                    Layout::read(&mut rigstream_codec::bytes::ByteReader::new(bytes)).unwrap();
                decoders.insert(c.character_id, Decoder::new(Arc::new(layout)));
            }
            Some(pb::server_message::Message::Frame(f)) => {
                for c in &f.characters {
                    let d = decoders
                        .get_mut(&c.character_id)
                        .expect("added before its frame");
                    d.decode(f.tick, &c.payload).unwrap_or_else(|e| {
                        panic!("character {} at tick {}: {e}", c.character_id, f.tick)
                    });
                }
                ticks.push(f.tick);
            }
            _ => {}
        }
    }
    ticks
}

#[test]
fn joiners_of_a_scene_paused_off_their_rate_grid_decode_on_when_it_steps() {
    let (mut a, _dir) = actor(Limits::default());
    let third = pb::SubscribeRequest {
        rate_divisor: 3,
        ..Default::default()
    };
    // An early every-third-tick subscriber: its chains encode ticks 3, 6, 9 …
    let mut early = a.add_subscriber(&third, "test").unwrap();
    for _ in 0..4 {
        tick(&mut a);
    }
    a.sim.paused = true;
    // Paused at tick 4: a joiner on the early one's chains gets their tick-3 keyframes, a
    // joiner on new chains (another profile) keyframes of tick 4, which no grid tick has.
    let mut shared = a.add_subscriber(&third, "test").unwrap();
    a.join_paused();
    let exact = pb::SubscribeRequest {
        rate_divisor: 3,
        profile: pb::Profile::Exact as i32,
        ..Default::default()
    };
    let mut own = a.add_subscriber(&exact, "test").unwrap();
    a.join_paused();
    a.sim.paused = false;
    for _ in 0..8 {
        tick(&mut a);
    }
    let (mut d_early, mut d_shared, mut d_own) = Default::default();
    assert_eq!(decode_all(&drain(&mut early), &mut d_early), [3, 6, 9, 12]);
    assert_eq!(
        decode_all(&drain(&mut shared), &mut d_shared),
        [3, 6, 9, 12]
    );
    assert_eq!(decode_all(&drain(&mut own), &mut d_own), [4, 6, 9, 12]);
    assert_eq!(d_own.len(), 3, "every character joined the new chains");
}

#[test]
fn a_subscriber_gets_each_skeleton_in_full_once_and_again_after_the_world_is_rebuilt() {
    let (mut a, _dir) = actor(Limits::default());
    let mut s = a
        .add_subscriber(&pb::SubscribeRequest::default(), "test")
        .unwrap();
    tick(&mut a);
    let first = drain(&mut s);
    let sk: Vec<&pb::SkeletonDescription> = added(&first)
        .iter()
        .map(|c| c.skeleton.as_ref().unwrap())
        .collect();
    assert_eq!(sk.len(), 3, "three Foxes");
    let id = sk[0].skeleton_id;
    assert_ne!(id, 0, "a stream names its skeletons");
    assert!(!sk[0].joints.is_empty(), "the first in full");
    for later in &sk[1..] {
        assert_eq!(later.skeleton_id, id, "one asset, one id");
        assert!(
            later.joints.is_empty() && later.skins.is_empty() && later.morph_sets.is_empty(),
            "later ones carry only the id"
        );
        assert_eq!(later.asset_hash, sk[0].asset_hash);
        assert!(
            !later.codec_layout.is_empty(),
            "each its own chain's layout"
        );
    }
    // A later one is its codec layout and a few bytes of ids.
    let full = prost::Message::encoded_len(sk[0]);
    let stub = prost::Message::encoded_len(sk[1]);
    assert!(
        stub < sk[1].codec_layout.len() + 96 && stub * 2 < full,
        "{stub} B against {full} B in full"
    );
    // A second subscriber gets its own full copy.
    let mut other = a
        .add_subscriber(&pb::SubscribeRequest::default(), "test")
        .unwrap();
    tick(&mut a);
    let theirs = drain(&mut other);
    let full_ones = added(&theirs)
        .iter()
        .filter(|c| !c.skeleton.as_ref().unwrap().joints.is_empty())
        .count();
    assert_eq!(full_ones, 1);
    // A new epoch (the world rebuilt): the ids may name other assets, so the full
    // description comes again.
    drain(&mut s);
    a.sim.epoch += 1;
    a.chains.clear();
    tick(&mut a);
    let again = drain(&mut s);
    let full_ones = added(&again)
        .iter()
        .filter(|c| !c.skeleton.as_ref().unwrap().joints.is_empty())
        .count();
    assert_eq!(added(&again).len(), 3);
    assert_eq!(full_ones, 1, "in full once more after the rebuild");
}
