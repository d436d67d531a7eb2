//! The example scenarios replay to their golden digests, across thread counts and runs; bad
//! files are refused with line and column.
//!
//! A digest mismatch means the simulation's output changed: if the change is intended (a
//! controller fix, a new stage), update the golden values below and say why in the commit;
//! if not, it is a determinism bug (see docs/scenarios.md, "Determinism").

use std::path::{Path, PathBuf};

use rigstream_scenario::{Runner, Scenario, ScenarioError};

fn example(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../examples/scenarios")
        .join(name)
}

/// The tick-digest chain after `ticks` ticks and the pose digest of the last tick.
fn digest(file: &str, ticks: u64, threads: usize) -> (String, String) {
    let s = Scenario::load_with_threads(&example(file), threads).unwrap();
    let mut r = Runner::new(s);
    for _ in 0..ticks {
        r.step();
    }
    assert!(r.refused.is_empty(), "{:?}", r.refused);
    (r.digest_hex(), r.pose_digest_hex())
}

/// (file, ticks, golden tick-digest chain, golden pose digest of the last tick). The chain
/// changed once when rapier's `enhanced-determinism` arrived with the ragdolls (it turns on
/// glam's `libm` and `scalar-math` for the whole workspace, which makes every float result
/// platform-independent and moved the low bits of the walk and the crowd), again when clip
/// sampling chose nlerp or slerp per key interval and the blend-space lerp stopped
/// normalising twice, and once more when the tick digest stopped hashing every pose every
/// tick and hashed each character's state words instead (`rigstream_sim::digest`: hashing
/// 10,000 characters' poses each tick cost more than the tick budget allows on CPUs without
/// SHA instructions; in the same change an arrived ramp came to count by its value alone, a
/// quarter fewer words, to bring the digest of 10,000 layered Foxes near 5 % of a tick). Since then the poses are pinned by the pose digest of the last tick
/// (`World::pose_digest`); its values were taken in the commit that changed the chain, whose
/// pose evaluation had just passed the chain that hashed every pose (with the batched
/// Evaluate stage on). `fox_crowd.toml`'s pose digest changed once more when its Fox got
/// `scale = 0.01` (a 0.75 m fox instead of a 75 m one): every translation is scaled, so the
/// poses differ while the chain, which hashes clip and blend state, stays the same.
const GOLDEN: [(&str, u64, &str, &str); 4] = [
    (
        "walk_run_jab.toml",
        480,
        "2c1d22f9d0850146f8deef5d24dd1383e047a26c83bf5f78ca31bca46d41b4ff",
        "ebbf41decdb1843d338bcf9242f2f4463482bfc01d8e999f73a3cc22f3606cb5",
    ),
    (
        "fox_crowd.toml",
        120,
        "da296cc764b46d89323ee915bd8634dfa8a333cb0e5c2a2b501be01a5ef569a1",
        "e445a6763c6507e49a0ece00078b60f6aedfcfa924e14a6e2c54f7169bf6ee06",
    ),
    (
        "morph_cube.toml",
        300,
        "079eab46cfd79aa14b13a1b2c9849ab4490af4ef766d291ef8a1acb0f7c5d00d",
        "910322384ca7f75fd84a44be9337eb9419f78ea33e052d2e5a0d5a64124a755d",
    ),
    // Saved at tick 270 by the restore test below: mid-ragdoll, so the physics state
    // (rapier's, serialised) must restore bit for bit.
    (
        "ragdoll_hit.toml",
        540,
        "db00b27f1de9552f0c214b2a203b2c92bb9f0e8d7bafc7b43c250b4dc21c71a0",
        "f512f9fb27b8a7128dca323e3a2484f942856cd491b83e266a99dcc33af96643",
    ),
];

#[test]
fn example_scenarios_match_their_golden_digests_on_one_and_two_threads() {
    for (file, ticks, chain, pose) in GOLDEN {
        let one = digest(file, ticks, 1);
        let two = digest(file, ticks, 2);
        assert_eq!(one, two, "{file}: thread count changed the output");
        assert_eq!(one, digest(file, ticks, 1), "{file}: two runs differ");
        assert_eq!(
            (one.0.as_str(), one.1.as_str()),
            (chain, pose),
            "{file}: digest changed (see this file's header)"
        );
    }
}

fn load_text(text: &str) -> Result<Scenario, ScenarioError> {
    Scenario::from_str(text, &example("inline.toml"), 1)
}

fn position(e: ScenarioError) -> (usize, usize, String) {
    match e {
        ScenarioError::Invalid {
            line,
            column,
            message,
            ..
        } => (line, column, message),
        other => panic!("expected a positioned error, got {other}"),
    }
}

const ASSET: &str = "[[asset]]\nname = \"cube\"\nfile = \"../../assets/AnimatedMorphCube.glb\"\n";

#[test]
fn bad_files_are_refused_with_line_and_column() {
    let cases: [(&str, usize, usize, &str); 7] = [
        ("seed = [1\n", 1, 10, ""),
        ("sed = 1\n", 1, 1, "unknown field"),
        (
            "[[character]]\nname = \"a\"\nasset = \"nope\"\n",
            3,
            9,
            "no asset `nope`",
        ),
        (
            &format!("{ASSET}[[character]]\nname = \"a\"\nasset = \"cube\"\nclip = \"Wave\"\n"),
            7,
            8,
            "no clip `Wave`",
        ),
        (
            &format!("{ASSET}layers = [{{ name = \"b\", mask = [\"Spine\"] }}]\n"),
            4,
            33,
            "no joint `Spine`",
        ),
        (
            &format!(
                "{ASSET}[[character]]\nname = \"a\"\nasset = \"cube\"\n[[timeline]]\nat = 2.0\ncharacter = \"a\"\ndo = \"stop\"\n[[timeline]]\nat = 1.0\ncharacter = \"a\"\ndo = \"stop\"\n"
            ),
            12,
            6,
            "out of order",
        ),
        (
            &format!(
                "{ASSET}[[character]]\nname = \"a\"\nasset = \"cube\"\n[[timeline]]\nat = 1.0\ncharacter = \"a\"\ndo = \"dance\"\n"
            ),
            10,
            6,
            "unknown command",
        ),
    ];
    for (text, line, col, needle) in cases {
        let (l, c, m) = position(load_text(text).expect_err(text));
        assert_eq!((l, c), (line, col), "{text}\n→ {m}");
        assert!(m.contains(needle), "{m}");
    }
}

#[test]
fn a_handler_reacts_on_the_next_tick() {
    // morph_cube ramps target0 when its clip loops: the fade finishes later, after the loop.
    let s = Scenario::load_with_threads(&example("morph_cube.toml"), 1).unwrap();
    let mut r = Runner::new(s);
    let mut looped = None;
    let mut ramped = None;
    for _ in 0..200 {
        r.step();
        let w = &r.scenario.world;
        if looped.is_none()
            && w.events()
                .iter()
                .any(|e| e.kind == rigstream_sim::EventKind::ClipLooped)
        {
            looped = Some(w.tick());
        }
        if let Some(t) = looped
            && w.tick() == t + 1
        {
            ramped = Some(w.characters()[0].controller.morph_override[0].is_some());
        }
    }
    assert!(looped.is_some());
    assert_eq!(
        ramped,
        Some(true),
        "the clip_looped handler set target0 on the next tick"
    );
}

#[test]
fn the_authored_limp_adds_its_offset_to_the_walk() {
    use rigstream_anim::{SamplingCursor, Transform, sample_clip};
    let s = Scenario::load_with_threads(&example("walk_run_jab.toml"), 1).unwrap();
    let mut r = Runner::new(s);
    for _ in 0..90 {
        r.step();
    }
    let hero = &r.scenario.world.characters()[0];
    let a = &hero.asset;
    let leg = a.skeleton.find("LeftLeg").unwrap();
    // The walk alone at the same time (90 ticks = 1.5 s, root held in place as the world does).
    let mut pose = vec![Transform::IDENTITY; a.skeleton.joint_count()];
    let mut morph = vec![];
    sample_clip(
        &a.clips[0],
        &a.skeleton,
        1.5,
        &mut SamplingCursor::new(&a.clips[0]),
        &mut pose,
        &mut morph,
    )
    .unwrap();
    let delta = (pose[leg].rotation.conjugate() * hero.pose[leg].rotation).normalize();
    let deg = 2.0 * delta.xyz().length().atan2(delta.w.abs()).to_degrees();
    assert!(
        (deg - 12.0).abs() < 0.5,
        "LeftLeg offset {deg}° (authored 12°)"
    );
    let hips = a.skeleton.find("Spine").unwrap();
    assert!(
        (pose[hips].rotation.dot(hero.pose[hips].rotation).abs() - 1.0).abs() < 1e-5,
        "outside the mask nothing changes"
    );
}

/// A runner saved mid-run (through JSON), restored into a freshly loaded copy of the same
/// scenario, continues tick for tick with the same digests as the uninterrupted run — for
/// each example (crossfades, additive layers, handlers, blend spaces, IK, morph ramps).
#[test]
fn a_saved_runner_restored_into_a_fresh_load_continues_bit_for_bit() {
    for (file, ticks, ..) in GOLDEN {
        let load = || Scenario::load_with_threads(&example(file), 2).unwrap();
        let mut a = Runner::new(load());
        for _ in 0..ticks / 2 {
            a.step();
        }
        let names: Vec<(String, std::sync::Arc<rigstream_sim::CharacterAsset>)> = a
            .scenario
            .assets
            .iter()
            .map(|(n, x)| (n.clone(), x.clone()))
            .collect();
        let saved = a.save(|x| {
            names
                .iter()
                .find(|(_, y)| std::sync::Arc::ptr_eq(x, y))
                .map(|(n, _)| n.clone())
                .unwrap()
        });
        let json = serde_json::to_string(&saved).unwrap();
        let mut b = Runner::new(load());
        let fresh = b.scenario.assets.clone();
        b.restore(serde_json::from_str(&json).unwrap(), |k| {
            fresh.get(k).cloned()
        })
        .unwrap();
        assert_eq!(b.digest_hex(), a.digest_hex(), "{file}");
        assert_eq!(
            b.pose_digest_hex(),
            a.pose_digest_hex(),
            "{file}: re-derived poses"
        );
        for t in 0..ticks / 2 {
            a.step();
            b.step();
            assert_eq!(
                (b.digest_hex(), b.pose_digest_hex()),
                (a.digest_hex(), a.pose_digest_hex()),
                "{file}: tick {t} after the restore"
            );
        }
    }
}

/// Watching changes nothing: each example run with every pose evaluated and with none asked
/// for (only what a rule reads: ragdolls, IK goals; commands evaluate their character's pose
/// first) gives the same tick digests and events every tick, and, once the skipped poses are
/// evaluated on demand, the same poses; the second run evaluates fewer characters.
#[test]
fn skipping_unwatched_poses_changes_no_digest_event_or_pose() {
    for (file, ticks, ..) in GOLDEN {
        let mut all = Runner::new(Scenario::load_with_threads(&example(file), 2).unwrap());
        let mut none = Runner::new(Scenario::load_with_threads(&example(file), 1).unwrap());
        none.scenario
            .world
            .set_pose_demand(rigstream_sim::PoseDemand::only(Vec::new()));
        let (mut evaluated_all, mut evaluated_none) = (0, 0);
        for t in 1..=ticks {
            all.step();
            none.step();
            assert_eq!(none.digest_hex(), all.digest_hex(), "{file}: tick {t}");
            assert_eq!(
                none.scenario.world.events(),
                all.scenario.world.events(),
                "{file}: tick {t}"
            );
            evaluated_all += all.scenario.world.evaluated_characters();
            evaluated_none += none.scenario.world.evaluated_characters();
        }
        assert!(
            evaluated_none < evaluated_all,
            "{file}: {evaluated_none} evaluations skipping, {evaluated_all} without"
        );
        none.scenario.world.ensure_all_poses();
        assert_eq!(none.pose_digest_hex(), all.pose_digest_hex(), "{file}");
    }
}
