//! Viewer budgets on a real scene (`docs/viewer-budgets.md`): a crowd of Foxes at their
//! real size, viewers with cameras and budgets, the actor driven tick by tick on the test's
//! thread (no scene thread, no sockets), every byte queued to a viewer counted.

#![allow(clippy::too_many_lines, reason = "a test reads as one scenario")]

use std::sync::Arc;

use prost::Message as _;
use rigstream_proto::v1 as pb;

use super::actor::{Actor, SceneSpec};
use crate::config::Limits;
use crate::library::AssetLibrary;
use crate::metrics::Metrics;
use crate::store::Store;

/// 400 Foxes (0.75 m tall) seeded over 40 m × 40 m around the origin, walking, running and
/// surveying.
const CROWD: &str = r#"
seed = 7
tick_rate = 60
[[asset]]
name = "fox"
file = "Fox.glb"
scale = 0.01
[[crowd]]
name = "fox"
asset = "fox"
count = 400
clips = ["Survey", "Walk", "Run"]
area = [40.0, 40.0]
speed = [0.0, 0.0]
"#;

fn actor() -> (Actor, std::path::PathBuf) {
    actor_of(CROWD, &["Fox.glb"])
}

/// An actor on `scenario`, with `files` of the bundled assets in its tenant's library.
fn actor_of(scenario: &str, files: &[&str]) -> (Actor, std::path::PathBuf) {
    use std::sync::atomic::{AtomicU64, Ordering};
    static N: AtomicU64 = AtomicU64::new(0);
    let dir = std::env::temp_dir().join(format!(
        "rigstream-view-test-{}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    ));
    std::fs::create_dir_all(&dir).unwrap();
    let store = Arc::new(Store::open(&dir).unwrap());
    store.create_tenant("t", "t").unwrap();
    let library = Arc::new(AssetLibrary::new(store.clone()));
    for file in files {
        let path = format!("{}/../../assets/{file}", env!("CARGO_MANIFEST_DIR"));
        let bytes = std::fs::read(path).unwrap();
        library
            .upload("t", file, &bytes, 0.0, usize::MAX, u64::MAX)
            .unwrap();
    }
    let spec = SceneSpec {
        id: "s".into(),
        tenant_id: "t".into(),
        name: "s".into(),
        scenario: scenario.into(),
        tick_rate_hz: 0,
    };
    let metrics = Arc::new(Metrics::default());
    let a = Actor::build(&spec, &[], store, library, metrics, Limits::default()).unwrap();
    (a, dir)
}

fn tick(a: &mut Actor) {
    a.sim.step();
    a.after_tick();
}

/// A camera at `eye` (1.2 m up) turned `yaw` radians about +y from looking along -z;
/// 1080 px, 60°.
fn view(eye: [f32; 2], yaw: f32, budget: u32) -> pb::View {
    let (s, c) = (yaw * 0.5).sin_cos();
    pb::View {
        camera: Some(pb::ViewCamera {
            position: Some(pb::Vec3 {
                x: eye[0],
                y: 1.2,
                z: eye[1],
            }),
            orientation: Some(pb::Quat {
                x: 0.0,
                y: s,
                z: 0.0,
                w: c,
            }),
            vfov_rad: std::f32::consts::FRAC_PI_3,
            viewport_height_px: 1080,
            viewport_width_px: 1920,
        }),
        budget_bytes_per_s: budget,
    }
}

fn subscribe(a: &mut Actor, v: pb::View) -> super::Subscription {
    a.add_subscriber(
        &pb::SubscribeRequest {
            view: Some(v),
            ..Default::default()
        },
        "test",
    )
    .unwrap()
}

/// One tick's queued messages to a subscriber: their bytes and the decoded messages.
fn take(s: &mut super::Subscription) -> (usize, Vec<pb::ServerMessage>) {
    let mut bytes = 0;
    let mut out = Vec::new();
    while let Ok(b) = s.rx.try_recv() {
        for m in &b {
            bytes += m.len();
            out.push(pb::ServerMessage::decode(m.as_ref()).unwrap());
        }
    }
    (bytes, out)
}

fn frame_characters(ms: &[pb::ServerMessage]) -> Vec<u64> {
    ms.iter()
        .filter_map(|m| match &m.message {
            Some(pb::server_message::Message::Frame(f)) => Some(f),
            _ => None,
        })
        .flat_map(|f| f.characters.iter().map(|c| c.character_id))
        .collect()
}

fn added(ms: &[pb::ServerMessage]) -> Vec<u64> {
    ms.iter()
        .filter_map(|m| match &m.message {
            Some(pb::server_message::Message::CharacterAdded(c)) => Some(c.character_id),
            _ => None,
        })
        .collect()
}

/// Bytes queued per tick to a viewer from the crowd's edge, looking in (hundreds of Foxes
/// at a few metres to 40 m want far more than the budget), its budget halved at tick 150.
fn halved_budget_run(budget: u32) -> Vec<usize> {
    let (mut a, _dir) = actor();
    let mut s = subscribe(&mut a, view([0.0, 22.0], 0.0, budget));
    let mut per_tick = Vec::new();
    for t in 0..300 {
        if t == 150 {
            s.control
                .offer_view(&view([0.0, 22.0], 0.0, budget / 2))
                .unwrap();
        }
        tick(&mut a);
        per_tick.push(take(&mut s).0);
    }
    per_tick
}

/// The 1 s window of `per_tick` from tick `from`.
fn window(per_tick: &[usize], from: usize) -> f64 {
    per_tick[from..from + 60].iter().sum::<usize>() as f64
}

#[test]
fn a_budget_holds_across_a_halving() {
    let budget = 64_000;
    let per_tick = halved_budget_run(budget);
    // Every 1 s window before the change within 1.25 × the budget, and every one that
    // starts a refresh period (6 ticks) after it within 1.25 × the half.
    for from in (0..=90).step_by(5) {
        let w = window(&per_tick, from);
        let b = f64::from(budget);
        assert!(w <= 1.25 * b, "window at {from}: {w} of {b}");
    }
    for from in (156..=240).step_by(5) {
        let w = window(&per_tick, from);
        let b = f64::from(budget / 2);
        assert!(w <= 1.25 * b, "window at {from}: {w} of {b}");
    }
}

#[test]
fn a_budget_is_mostly_used_while_demand_exceeds_it() {
    let budget = 64_000;
    let per_tick = halved_budget_run(budget);
    // Each budget from its second 1 s window on: the first second of a stream is spent on
    // `CharacterAdded` (about 4.7 kB for the first Fox, its skeleton inside), and the first after the
    // halving on the keyframes of the characters it moved a tier coarser; the characters
    // those one-offs paid for are kept, so the windows after them carry their steady rate.
    for from in (60..=90).step_by(5) {
        let w = window(&per_tick, from);
        assert!(w >= 0.8 * f64::from(budget), "window at {from}: {w}");
    }
    for from in (216..=240).step_by(4) {
        let w = window(&per_tick, from);
        assert!(w >= 0.8 * f64::from(budget / 2), "window at {from}: {w}");
    }
}

#[test]
fn off_screen_characters_cost_nothing_after_the_grace_and_turning_round_brings_them_back() {
    let (mut a, _dir) = actor();
    let mut s = subscribe(&mut a, view([0.0, 30.0], 0.0, 500_000));
    for _ in 0..30 {
        tick(&mut a);
    }
    let (_, ms) = take(&mut s);
    assert!(!frame_characters(&ms).is_empty(), "the crowd is in view");
    // Turn round (look along +z, away from the crowd, which is 10 m and more behind).
    s.control
        .offer_view(&view([0.0, 30.0], std::f32::consts::PI, 500_000))
        .unwrap();
    // Grace: 2 refreshes below the tier (12 ticks), after the next refresh (≤ 6 ticks).
    for _ in 0..18 {
        tick(&mut a);
    }
    let _ = take(&mut s);
    for _ in 0..30 {
        tick(&mut a);
        let (_, ms) = take(&mut s);
        assert!(frame_characters(&ms).is_empty(), "{ms:?}");
        assert!(added(&ms).is_empty());
    }
    // Turn back: within 12 ticks (a refresh period, then the slowest chain's divisor) the
    // nearest Foxes arrive with CharacterAdded and a keyframe that decodes.
    s.control
        .offer_view(&view([0.0, 30.0], 0.0, 500_000))
        .unwrap();
    let mut arrived = Vec::new();
    for _ in 0..12 {
        tick(&mut a);
        let (_, ms) = take(&mut s);
        arrived.extend(added(&ms));
        assert!(
            frame_characters(&ms).iter().all(|id| arrived.contains(id)),
            "every character sent was added first"
        );
    }
    assert!(arrived.len() >= 10, "{} arrived", arrived.len());
}

#[test]
fn viewers_with_overlapping_views_share_chains_and_encodes_are_per_chain() {
    let (mut a, _dir) = actor();
    let mut s1 = subscribe(&mut a, view([0.0, 30.0], 0.0, 50_000_000));
    let mut s2 = subscribe(&mut a, view([1.0, 30.0], 0.05, 50_000_000));
    for _ in 0..30 {
        tick(&mut a);
    }
    let _ = (take(&mut s1), take(&mut s2));
    let before = a.metrics.chains_encoded.get();
    let members = |a: &Actor, i: usize| a.subs[i].state.members.clone();
    let (m1, m2) = (members(&a, 0), members(&a, 1));
    let shared = m1.iter().filter(|(id, k)| m2.get(id) == Some(k)).count();
    assert!(
        shared > 50,
        "{shared} members on the same chain for both of {} and {}",
        m1.len(),
        m2.len()
    );
    // Over one refresh period (every divisor divides it) each chain encodes once per due
    // tick whoever receives it: fewer encodes than per-viewer encoding would make.
    let mut expected = 0u64;
    let mut per_viewer = 0u64;
    for _ in 0..6 {
        tick(&mut a);
        let now = a.sim.tick();
        expected += a
            .chains
            .iter_mut()
            .map(|(_, c)| c.due(now).count() as u64)
            .sum::<u64>();
        per_viewer += (0..2)
            .flat_map(|i| a.subs[i].state.members.values())
            .filter(|k| now.is_multiple_of(u64::from(k.rate_divisor)))
            .count() as u64;
    }
    let encoded = a.metrics.chains_encoded.get() - before;
    assert_eq!(encoded, expected, "one encode per due chain");
    assert!(
        encoded < per_viewer,
        "{encoded} encodes, {per_viewer} per viewer"
    );
    let _ = (take(&mut s1), take(&mut s2));
}

#[test]
fn regression_the_morph_cube_streams_with_a_view_that_sees_it() {
    // The demo scene: the morphing cube (one joint) at (0, 1, -2), the Foxes, CesiumMan and
    // the figure around the origin; a camera 5 m in front of the cube looking at it. The cube
    // is the scene's one asset of a single joint.
    let demo = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../assets/demo.toml"
    ))
    .unwrap();
    let (mut a, _dir) = actor_of(
        &demo,
        &[
            "Fox.glb",
            "CesiumMan.glb",
            "RiggedFigure.glb",
            "AnimatedMorphCube.glb",
        ],
    );
    let cube = a
        .sim
        .runner
        .scenario
        .world
        .characters()
        .iter()
        .find(|c| c.asset.skeleton.joint_count() == 1)
        .map(|c| u64::from(c.id))
        .expect("the demo scene has the cube");
    let mut s = subscribe(&mut a, view([0.0, 3.0], 0.0, 10_000_000));
    let mut sent = Vec::new();
    for _ in 0..12 {
        tick(&mut a);
        sent.extend(frame_characters(&take(&mut s).1));
    }
    let members = &a.subs[0].state.members;
    assert!(
        members.contains_key(&(cube as u32)),
        "the cube {cube} is not among the members {:?}",
        members.keys().collect::<Vec<_>>()
    );
    assert!(sent.contains(&cube), "the cube's frames were sent");
    // Sized by its mesh, it is large on screen: tier 0, every frame.
    assert_eq!(members[&(cube as u32)].rate_divisor, 1);
}

/// 80 Foxes over 16 m × 16 m around the origin, playing at their clips' speed.
const MOVING_CROWD: &str = r#"
seed = 11
tick_rate = 60
[[asset]]
name = "fox"
file = "Fox.glb"
scale = 0.01
[[crowd]]
name = "fox"
asset = "fox"
count = 80
clips = ["Survey", "Walk", "Run"]
area = [16.0, 16.0]
"#;

fn transform_of(t: Option<&pb::Transform>) -> rigstream_anim::Transform {
    use rigstream_anim::glam::{Quat, Vec3};
    let Some(t) = t else {
        return rigstream_anim::Transform::IDENTITY;
    };
    let v = |v: Option<&pb::Vec3>, or: Vec3| v.map_or(or, |v| Vec3::new(v.x, v.y, v.z));
    rigstream_anim::Transform {
        translation: v(t.translation.as_ref(), Vec3::ZERO),
        rotation: t
            .rotation
            .as_ref()
            .map_or(Quat::IDENTITY, |q| Quat::from_xyzw(q.x, q.y, q.z, q.w)),
        scale: v(t.scale.as_ref(), Vec3::ONE),
    }
}

/// What a client holds of one character: its chain's decoder, the skeleton joint of each
/// coded joint, and the rest pose the uncoded joints stay at.
struct Held {
    decoder: rigstream_codec::Decoder,
    coded: Vec<usize>,
    rest: Vec<rigstream_anim::Transform>,
}

impl Held {
    /// The character a `CharacterAdded` adds; `rests` holds the rest pose of each skeleton
    /// the stream sent in full, by `skeleton_id` (later ones carry only the id).
    fn of(
        c: &pb::CharacterAdded,
        rests: &mut std::collections::HashMap<u32, Vec<rigstream_anim::Transform>>,
    ) -> Self {
        let sk = c.skeleton.as_ref().expect("a skeleton");
        let layout = rigstream_codec::Layout::read(&mut rigstream_codec::bytes::ByteReader::new(
            &sk.codec_layout,
        ))
        .unwrap();
        if !sk.joints.is_empty() {
            let rest = sk.joints.iter().map(|j| transform_of(j.rest.as_ref()));
            rests.insert(sk.skeleton_id, rest.collect());
        }
        let rest = rests
            .get(&sk.skeleton_id)
            .expect("a skeleton sent in full before")
            .clone();
        let coded: Vec<usize> = if c.coded_joints.is_empty() {
            (0..rest.len()).collect()
        } else {
            c.coded_joints.iter().map(|&j| j as usize).collect()
        };
        assert_eq!(coded.len(), layout.joint_count(), "one coded joint a node");
        Self {
            decoder: rigstream_codec::Decoder::new(Arc::new(layout)),
            coded,
            rest,
        }
    }

    /// The held pose as a client shows it: the world transform and the local pose, the
    /// joints the chain does not code at rest.
    fn shown(&self) -> (rigstream_anim::Transform, Vec<rigstream_anim::Transform>) {
        let mut p = rigstream_codec::DecodedPose::new(self.decoder.layout());
        self.decoder.pose(&mut p).unwrap();
        let mut local = self.rest.clone();
        for (&j, t) in self.coded.iter().zip(&p.local) {
            local[j] = *t;
        }
        (p.world, local)
    }
}

/// World-space joint positions of `local` under `world` (FK, parents first).
fn joint_positions(
    skeleton: &rigstream_anim::Skeleton,
    world: &rigstream_anim::Transform,
    local: &[rigstream_anim::Transform],
) -> Vec<rigstream_anim::glam::Vec3> {
    let mut model = vec![rigstream_anim::glam::Affine3A::IDENTITY; local.len()];
    rigstream_anim::local_to_model(skeleton, local, &world.to_affine(), &mut model).unwrap();
    model.iter().map(|m| m.translation.into()).collect()
}

/// The eye of a camera that holds 3 m from the crowd's near edge (z = 8), dollies back to
/// 60 m over 3 s, holds, and comes back over 3 s: the Foxes go from tier 0 to tier 1 (and
/// some to 2) and back.
fn dolly_z(tick: u64) -> f32 {
    let (near, far) = (11.0, 68.0);
    let t = tick as f32;
    match tick {
        0..60 => near,
        60..240 => near + (far - near) * (t - 60.0) / 180.0,
        240..300 => far,
        300..480 => far - (far - near) * (t - 300.0) / 180.0,
        _ => near,
    }
}

/// A camera dollying back from the crowd and returning moves every Fox from tier 0 to a
/// coarser tier and back (each change a new `CharacterAdded` that replaces the client's
/// decoder, and the new chain's keyframe); every frame is decoded as a client does (joints
/// the chain does not code at rest) and every on-screen joint position is compared with
/// the world's exact pose of that tick, in pixels of the camera the viewer last sent.
/// Views land one tick after the viewer's refresh, so its tiers lag the camera by the
/// longest the refresh period allows (5 ticks).
#[test]
fn tier_changes_keep_decoded_poses_within_a_pixel() {
    let (mut a, _dir) = actor_of(MOVING_CROWD, &["Fox.glb"]);
    let mut s = subscribe(&mut a, view([0.0, dolly_z(0)], 0.0, 50_000_000));
    let mut held: std::collections::HashMap<u64, Held> = std::collections::HashMap::new();
    let mut rests = std::collections::HashMap::new();
    let (mut replaced, mut checked, mut subset_frames) = (0usize, 0usize, 0usize);
    let mut replaced_ids = std::collections::HashMap::<u64, u32>::new();
    // The worst error in pixels: (px, tick, character, joint, metres, distance).
    let mut worst = (0f32, 0u64, 0u64, 0usize, 0f32, 0f32);
    // The worst of the frames of a joint subset (tiers that drop joints).
    let mut worst_subset = 0f32;
    let mut camera = rigstream_api::view(&view([0.0, dolly_z(0)], 0.0, 50_000_000)).camera;
    for t in 0..540u64 {
        // The camera moves 10 times a second, as the browser viewer sends it. The view goes
        // in as the scene takes a subscription's pending one: the transport's rate limit
        // counts wall-clock time, and this test runs ticks faster than real time.
        if t % 6 == 0 {
            let v = rigstream_api::view(&view([0.0, dolly_z(t)], 0.0, 50_000_000));
            a.subs[0].options.view = Some(v);
            camera = v.camera;
        }
        tick(&mut a);
        let frustum = rigstream_view::Frustum::new(&camera, 10_000.0);
        let (_, ms) = take(&mut s);
        for m in &ms {
            match &m.message {
                Some(pb::server_message::Message::CharacterAdded(c)) => {
                    // A second one for a known id is a tier change: a new chain.
                    let known = held
                        .insert(c.character_id, Held::of(c, &mut rests))
                        .is_some();
                    if known {
                        replaced += 1;
                        *replaced_ids.entry(c.character_id).or_default() += 1;
                    }
                }
                Some(pb::server_message::Message::Frame(f)) => {
                    for id in &f.removed_characters {
                        held.remove(id);
                    }
                    assert_eq!(f.tick, a.sim.tick(), "this tick's frame");
                    for cf in &f.characters {
                        let h = held.get_mut(&cf.character_id).expect("added first");
                        h.decoder.decode(f.tick, &cf.payload).unwrap();
                        let c = a
                            .sim
                            .runner
                            .scenario
                            .world
                            .character(cf.character_id as u32);
                        let c = c.expect("a live character");
                        assert_eq!(c.pose_tick, f.tick, "the exact pose is this tick's");
                        subset_frames += usize::from(h.coded.len() < h.rest.len());
                        let (world, local) = h.shown();
                        let exact = joint_positions(&c.asset.skeleton, &c.world, &c.pose);
                        let shown = joint_positions(&c.asset.skeleton, &world, &local);
                        for (j, (e, d)) in exact.iter().zip(&shown).enumerate() {
                            // Only what is on screen is displayed.
                            if !frustum.intersects_sphere(*e, 0.0) {
                                continue;
                            }
                            let dist = e.distance(camera.position);
                            let err = e.distance(*d);
                            let px = err / frustum.metres_per_px(dist);
                            checked += 1;
                            if h.coded.len() < h.rest.len() {
                                worst_subset = worst_subset.max(px);
                            }
                            if px > worst.0 {
                                worst = (px, f.tick, cf.character_id, j, err, dist);
                            }
                        }
                    }
                }
                _ => {}
            }
        }
    }
    let there_and_back = replaced_ids.values().filter(|&&n| n >= 2).count();
    let changes = a.metrics.viewer_tier_changes.get();
    eprintln!(
        "{checked} on-screen joint positions, {subset_frames} frames of a joint subset; \
         {replaced} decoders replaced ({there_and_back} characters at least twice), \
         {changes} tier changes; worst (px, tick, character, joint, error m, distance m) \
         {worst:?}, of a joint subset {worst_subset} px"
    );
    assert!(
        there_and_back >= 10,
        "{there_and_back} characters changed tier there and back"
    );
    assert!(changes >= 2, "{changes} tier changes");
    assert!(
        subset_frames > 1_000,
        "{subset_frames} frames of a joint subset (uncoded joints at rest)"
    );
    assert!(checked > 10_000, "{checked} joint positions checked");
    let (px, tick, id, joint, err, dist) = worst;
    assert!(
        px <= 1.0,
        "character {id} joint {joint} at tick {tick}: {px} px ({err} m at {dist} m)"
    );
}
