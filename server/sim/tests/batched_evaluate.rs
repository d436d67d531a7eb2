//! The batched Evaluate stage on a mixed crowd of real Foxes for 600 ticks: characters that
//! batch (one clip on the base layer), characters that cannot (a blend space, a masked
//! layer), and three that leave a batch and rejoin one (a crossfade to another clip, a
//! ragdoll that blends back, an IK goal). Every tick's digest, events and poses equal the
//! one-at-a-time path's on 1 and 2 threads and with the instruction set capped to the
//! portable copy.

#![allow(clippy::too_many_lines, reason = "a test reads as one scenario")]

use std::path::Path;
use std::sync::Arc;

use rigstream_anim::glam::{Quat, Vec3};
use rigstream_anim::{Isa, JointMask, LoopMode, Transform, max_isa, set_max_isa};
use rigstream_assets::{Limits, import_file};
use rigstream_physics::{Overrides, RagdollDef, RigInput};
use rigstream_sim::{
    BlendSpace, CharacterAsset, Command, Easing, IkChain, LayerDef, LayerOp, RagdollCommand, World,
};

const TICKS: u64 = 600;
/// The three characters that leave a batch and come back: crossfade, ragdoll, IK.
const MOVERS: [usize; 3] = [0, 1, 2];

struct Fox {
    asset: Arc<CharacterAsset>,
    walk: u16,
    run: u16,
    survey: u16,
}

fn fox() -> Fox {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/Fox.glb");
    let imported = import_file(&path, 1.0, &Limits::default()).expect("the Fox imports");
    let clip = |n: &str| imported.find_clip(n).expect("Fox clip") as u16;
    let (walk, run, survey) = (clip("Walk"), clip("Run"), clip("Survey"));
    let sk = &imported.skeleton;
    let neck = sk.find("b_Neck_04").expect("Fox neck");
    let head = sk.find("b_Head_05").expect("Fox head") as u16;
    let root = sk
        .find("b_Root_00")
        .or_else(|| sk.find("b_Hip_01"))
        .unwrap_or(0) as u16;
    let mask = JointMask::from_subtrees(sk, &[sk.names()[neck].as_str()]).unwrap();
    let layers = vec![
        LayerDef {
            name: "base".into(),
            ..Default::default()
        },
        LayerDef {
            name: "head".into(),
            mask: Some(Arc::new(mask)),
            ..Default::default()
        },
    ];
    let mut asset = CharacterAsset::new(
        "fox".into(),
        sk.clone(),
        imported.clips.clone(),
        layers,
        Some(root),
    )
    .unwrap();
    asset.blend_spaces.push(
        BlendSpace {
            name: "gait".into(),
            dims: 1,
            points: vec![(walk, [1.0, 0.0]), (run, [3.0, 0.0])],
        }
        .sorted(),
    );
    asset.ik.push(IkChain::LookAt {
        name: "look".into(),
        joint: head,
        forward: Vec3::Y,
        max_angle: 0.8,
    });
    let input = RigInput {
        candidates: imported.body_candidates(),
        points: imported.rest_vertices(),
        motion: RigInput::sample_motion(sk, &imported.clips, 30),
    };
    let def = RagdollDef::build(sk, &imported.neutral_pose(), &input, &Overrides::default())
        .expect("the Fox has a ragdoll");
    asset.ragdoll = Some(Arc::new(def));
    Fox {
        asset: Arc::new(asset),
        walk,
        run,
        survey,
    }
}

fn layer(layer: u8, op: LayerOp) -> Command {
    Command::Layer { layer, op }
}

fn play(clip: u16, fade: f32) -> LayerOp {
    LayerOp::Play {
        clip,
        fade,
        easing: Easing::Linear,
        mode: LoopMode::Loop,
    }
}

/// The mixed crowd, with every mid-run command scheduled: 40 Foxes on Walk, Run and Survey
/// at their own phases and speeds, one on the gait blend space, one with the masked head
/// layer, and the three movers.
fn crowd(f: &Fox, threads: usize, batched: bool) -> World {
    let mut w = World::new(60, threads).unwrap();
    w.set_batched_evaluate(batched);
    for i in 0..40u32 {
        let place = Transform {
            translation: Vec3::new((i % 8) as f32 * 3.0, 0.0, (i / 8) as f32 * 3.0),
            rotation: Quat::from_rotation_y(i as f32 * 0.41),
            scale: Vec3::ONE,
        };
        let id = w.spawn(f.asset.clone(), place);
        let clip = [f.walk, f.walk, f.run, f.survey][i as usize % 4];
        w.apply(id, layer(0, play(clip, 0.0))).unwrap();
        w.apply(id, layer(0, LayerOp::Seek(i as f32 * 0.071)))
            .unwrap();
        w.apply(id, layer(0, LayerOp::Speed(0.8 + (i % 5) as f32 * 0.1)))
            .unwrap();
    }
    let [fade, rag, ik] = MOVERS.map(|m| w.characters()[m].id);
    // The crossfade: Walk to Survey (another batch) and back.
    w.schedule(100, fade, layer(0, play(f.survey, 0.5)))
        .unwrap();
    w.schedule(300, fade, layer(0, play(f.walk, 0.3))).unwrap();
    // The ragdoll: limp, then blended back onto Walk.
    w.schedule(150, rag, Command::Ragdoll(RagdollCommand::Ragdoll))
        .unwrap();
    let back = RagdollCommand::BlendBack {
        duration: 0.5,
        face_up_clip: f.walk,
        face_down_clip: f.walk,
    };
    w.schedule(260, rag, Command::Ragdoll(back)).unwrap();
    // The IK goal: on, then off.
    let look = |weight: f32| Command::Ik {
        chain: 0,
        target: Vec3::new(1.0, 1.0, 3.0),
        pole: None,
        weight,
        duration: 0.0,
    };
    w.schedule(200, ik, look(1.0)).unwrap();
    w.schedule(400, ik, look(0.0)).unwrap();
    // Never batched: a blend space, and the masked head layer over a clip.
    let space = w.characters()[5].id;
    let space_op = LayerOp::PlaySpace {
        space: 0,
        fade: 0.0,
        easing: Easing::Linear,
        param: [1.5, 0.0],
    };
    w.apply(space, layer(0, space_op)).unwrap();
    let masked = w.characters()[6].id;
    w.apply(masked, layer(1, play(f.survey, 0.0))).unwrap();
    w
}

fn pose_bits(w: &World) -> Vec<u32> {
    let mut bits = Vec::new();
    for c in w.characters() {
        for t in &c.pose {
            let (tr, q, s) = (t.translation, t.rotation, t.scale);
            bits.extend([tr.x, tr.y, tr.z, q.x, q.y, q.z, q.w, s.x, s.y, s.z].map(f32::to_bits));
        }
        bits.extend(c.morph.iter().map(|m| m.to_bits()));
    }
    bits
}

/// Per tick: the chained digest, the poses' bits, and (batched runs) which characters were
/// in a batch and how many lanes there were.
struct Run {
    digests: Vec<[u8; 32]>,
    poses: Vec<Vec<u32>>,
    in_batch: Vec<Vec<bool>>,
    lanes: Vec<usize>,
}

fn run(f: &Fox, threads: usize, batched: bool) -> Run {
    let mut w = crowd(f, threads, batched);
    let mut r = Run {
        digests: Vec::new(),
        poses: Vec::new(),
        in_batch: Vec::new(),
        lanes: Vec::new(),
    };
    let mut d = [0u8; 32];
    for _ in 0..TICKS {
        w.step();
        assert!(w.rejected().is_empty(), "{:?}", w.rejected());
        d = w.digest_tick(&d);
        r.digests.push(d);
        r.poses.push(pose_bits(&w));
        r.in_batch.push(
            (0..w.characters().len())
                .map(|i| w.evaluated_in_batch(i))
                .collect(),
        );
        r.lanes.push(w.batched_lanes());
    }
    r
}

/// Whether `flags` goes true, then false, then true again.
fn left_and_rejoined(flags: impl Iterator<Item = bool>) -> bool {
    let mut phase = 0;
    for f in flags {
        phase = match (phase, f) {
            (0, true) => 1,
            (1, false) => 2,
            (2, true) => return true,
            _ => phase,
        };
    }
    false
}

#[test]
fn a_mixed_crowd_batched_equals_one_at_a_time_for_600_ticks() {
    let f = fox();
    let reference = run(&f, 1, false);
    assert!(reference.lanes.iter().all(|&l| l == 0), "batching off");
    let before = max_isa();
    for (threads, isa) in [(1, before), (2, before), (2, Isa::Portable)] {
        set_max_isa(isa);
        let got = run(&f, threads, true);
        set_max_isa(before);
        for t in 0..TICKS as usize {
            let at = format!("{threads} threads, {isa:?}, tick {}", t + 1);
            assert!(got.lanes[t] > 0, "{at}: no batched lanes");
            assert_eq!(got.poses[t], reference.poses[t], "{at}: poses differ");
            assert_eq!(got.digests[t], reference.digests[t], "{at}: digests differ");
        }
        for m in MOVERS {
            assert!(
                left_and_rejoined(got.in_batch.iter().map(|b| b[m])),
                "{threads} threads, {isa:?}: character {m} never left a batch and rejoined one"
            );
        }
        for never in [5, 6] {
            assert!(got.in_batch.iter().all(|b| !b[never]), "character {never}");
        }
    }
}
