//! The ragdoll example scenario: walkers, one is hit and falls, gets up and walks on; the
//! blend back ends exactly on the clip.

use std::path::Path;

use rigstream_anim::glam::Affine3A;
use rigstream_anim::local_to_model;
use rigstream_scenario::{Runner, Scenario};
use rigstream_sim::{EvalScratch, EventKind, PhysicsMode};

fn load() -> Scenario {
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/scenarios/ragdoll_hit.toml");
    Scenario::load_with_threads(&path, 2).unwrap()
}

/// World height of the character's pelvis (its ragdoll's root body joint).
fn pelvis_height(r: &Runner, id: u32) -> f32 {
    let c = r.scenario.world.character(id).unwrap();
    let def = c.asset.ragdoll.as_ref().unwrap();
    let mut m = vec![Affine3A::IDENTITY; c.pose.len()];
    local_to_model(&c.asset.skeleton, &c.pose, &c.world.to_affine(), &mut m).unwrap();
    m[def.bodies[0].lead as usize].translation.y
}

#[test]
fn the_hero_is_hit_falls_lies_gets_up_and_walks_on_while_the_others_walk() {
    let mut r = Runner::new(load());
    let hero = r.scenario.members("hero").unwrap()[0];
    let others = [
        r.scenario.members("left").unwrap()[0],
        r.scenario.members("right").unwrap()[0],
    ];
    let standing = pelvis_height(&r, hero);
    let (mut lowest, mut blended_at, mut weights) = (f32::INFINITY, None, Vec::new());
    let mut world_at_blend = None;
    for tick in 1..=540u64 {
        r.step();
        let c = r.scenario.world.character(hero).unwrap();
        weights.push(c.physics_weight);
        if (150..300).contains(&tick) {
            lowest = lowest.min(pelvis_height(&r, hero));
        }
        for e in r.scenario.world.events() {
            if e.character == hero && e.kind == EventKind::BlendedBack {
                blended_at = Some(tick);
                world_at_blend = Some(c.world.translation);
            }
        }
        for &o in &others {
            let oc = r.scenario.world.character(o).unwrap();
            assert_eq!(oc.physics_weight, 0.0);
            assert_eq!(oc.physics, PhysicsMode::Animated);
        }
        for p in &c.pose {
            assert!(p.is_finite(), "tick {tick}: NaN in the pose");
        }
    }
    assert!(r.refused.is_empty(), "{:?}", r.refused);
    // Animated before the hit (tick 120 = 2 s), fully physical while down.
    assert!(weights[..119].iter().all(|w| *w == 0.0));
    assert!(
        weights[125..295].iter().all(|w| *w == 1.0),
        "ragdoll weight while down"
    );
    // It fell: the pelvis came down from standing height to near the ground.
    assert!(
        lowest < 0.45 * standing,
        "pelvis {lowest} m (standing {standing} m)"
    );
    // Blend back from 5 s over 1 s: the weight goes down smoothly to 0.
    let blend = &weights[300..360];
    assert!(blend.windows(2).all(|w| w[1] <= w[0]), "blend weight rises");
    let at = blended_at.expect("no blended_back event");
    assert!((355..=362).contains(&at), "blended back at tick {at}");
    assert!(weights[at as usize..].iter().all(|w| *w == 0.0));
    // Standing again, then walking on: the root moves after the crossfade.
    let c = r.scenario.world.character(hero).unwrap();
    assert!(pelvis_height(&r, hero) > 0.8 * standing);
    let moved = (c.world.translation - world_at_blend.unwrap()).length();
    assert!(moved > 1.0, "walked {moved} m after getting up");
}

#[test]
fn the_blend_back_ends_exactly_on_the_clip() {
    let mut r = Runner::new(load());
    let hero = r.scenario.members("hero").unwrap()[0];
    for _ in 0..540 {
        r.step();
        let ended = r
            .scenario
            .world
            .events()
            .iter()
            .any(|e| e.character == hero && e.kind == EventKind::BlendedBack);
        if ended {
            let c = r.scenario.world.character(hero).unwrap();
            let mut pose = c.asset.skeleton.rest_pose().to_vec();
            let mut morph = c.asset.skeleton.default_morph_weights();
            c.controller
                .evaluate(&c.asset, &mut EvalScratch::default(), &mut pose, &mut morph)
                .unwrap();
            assert_eq!(c.pose, pose, "the pose left the clip when the blend ended");
            assert_eq!(c.physics_weight, 0.0);
            return;
        }
    }
    panic!("the blend back never ended");
}

/// A scenario from text, with assets resolved against `tests/assets`.
fn inline(text: &str) -> Runner {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/assets/inline.toml");
    Runner::new(Scenario::from_str(text, &path, 1).unwrap())
}

#[test]
fn a_marker_and_a_hard_landing_trigger_ragdoll_actions() {
    let mut r = inline(
        r#"
tick_rate = 60
[physics]
impact_threshold_n = 400.0
[[collider]]
kind = "ground"
[[asset]]
name = "accad"
file = "bvh/accad_male2_B3_walk.bvh"
unit_scale = 0.01
markers = [{ clip = "accad_male2_B3_walk", name = "trip", time = 0.5 }]
[[character]]
name = "hero"
asset = "accad"
clip = "accad_male2_B3_walk"
[[on]]
event = "marker"
marker = "trip"
then = [{ do = "ragdoll" }]
[[on]]
event = "impact"
then = [{ do = "power", stiffness = 50000.0 }]
"#,
    );
    let (mut limp_at, mut impact_at, mut powered_at) = (None, None, None);
    for tick in 1..=240u64 {
        r.step();
        let c = r.scenario.world.character(0).unwrap();
        if limp_at.is_none() && c.physics == PhysicsMode::Ragdoll {
            limp_at = Some(tick);
        }
        if impact_at.is_none()
            && r.scenario
                .world
                .events()
                .iter()
                .any(|e| e.kind == EventKind::Impact)
        {
            impact_at = Some(tick);
        }
        if powered_at.is_none() && matches!(c.physics, PhysicsMode::Powered { .. }) {
            powered_at = Some(tick);
        }
    }
    assert!(r.refused.is_empty(), "{:?}", r.refused);
    // The marker at 0.5 s fires on tick 30; its action runs on the next tick.
    assert_eq!(limp_at, Some(31));
    let impact = impact_at.expect("the fall never hit hard enough");
    assert!(impact > 31, "impact at {impact}");
    assert_eq!(
        powered_at,
        Some(impact + 1),
        "the impact handler powers the ragdoll"
    );
}

#[test]
fn per_asset_overrides_come_from_a_file_next_to_the_scenario() {
    let s = load();
    let def = s.assets["accad"].ragdoll.clone().unwrap();
    let knee = def.bodies.iter().find(|b| b.name == "LeftLeg").unwrap();
    assert_eq!(
        knee.limits,
        rigstream_sim::rigstream_physics::JointLimits::Revolute {
            limits_deg: [-5.0, 135.0]
        }
    );
    let mass: f32 = def.bodies.iter().map(|b| b.mass).sum();
    assert!((mass - 75.0).abs() < 1e-3, "{mass}");
    // A scenario that did not come from disk (the service's) cannot name a file.
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/scenarios/ragdoll_hit.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let resolve = |f: &str, u: f32| {
        rigstream_assets::import_file(&path.parent().unwrap().join(f), u, &Default::default())
            .map_err(|e| e.to_string())
    };
    let e = Scenario::from_str_with(&text, &path, 1, &resolve)
        .unwrap_err()
        .to_string();
    assert!(e.contains("inline it") && e.contains(":36:"), "{e}");
    // A bad key in the file is reported with the file's name.
    let bad = text.replace("../ragdolls/accad.toml", "../scenarios/fox_crowd.toml");
    let e = Scenario::from_str(&bad, &path, 1).unwrap_err().to_string();
    assert!(
        e.contains("fox_crowd.toml") && e.contains("unknown field"),
        "{e}"
    );
}

#[test]
fn a_world_caps_its_ragdolls() {
    let mut r = inline(
        r#"
[[asset]]
name = "accad"
file = "bvh/accad_male2_B3_walk.bvh"
unit_scale = 0.01
[[crowd]]
name = "c"
asset = "accad"
count = 257
clips = ["accad_male2_B3_walk"]
area = [40.0, 40.0]
"#,
    );
    let w = &mut r.scenario.world;
    let animate = rigstream_sim::Command::Ragdoll(rigstream_sim::RagdollCommand::Animate);
    for id in 0..rigstream_sim::ragdoll::MAX_RAGDOLLS as u32 {
        w.apply(id, animate).unwrap();
    }
    let e = w.apply(256, animate).unwrap_err().to_string();
    assert!(e.contains("at most 256 ragdolls"), "{e}");
    // One that already has its ragdoll can still switch modes.
    w.apply(
        3,
        rigstream_sim::Command::Ragdoll(rigstream_sim::RagdollCommand::Ragdoll),
    )
    .unwrap();
}
