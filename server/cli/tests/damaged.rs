//! Restores on a real server over real sockets: a scene whose stored state cannot be read
//! is listed damaged with its reason (not dropped), refused with 409 and deletable; a scene
//! that went through every command kind restores from its state snapshot, not by a replay
//! from tick 0; a long step runs in slices between which the scene answers reads.

#![allow(clippy::too_many_lines, reason = "a test reads as one scenario")]

mod common;

use std::path::Path;
use std::time::{Duration, Instant};

use common::{Server, data_dir};
use serde_json::{Value, json};

/// Runs SQL on a stopped server's database (rusqlite, the server's own SQLite).
fn sql(db: &Path, statement: &str) {
    let c = rusqlite::Connection::open(db).expect("the stopped server's database opens");
    c.execute_batch(statement)
        .unwrap_or_else(|e| panic!("{statement}: {e}"));
}

/// One Fox walking.
const FOX: &str = "[[asset]]\nname = \"fox\"\nfile = \"Fox.glb\"\n\n[[character]]\nname = \"a\"\nasset = \"fox\"\nclip = \"Walk\"\n";

/// The scene's entry in `GET /v1/scenes`.
fn listed(s: &Server, token: &str, id: &str) -> Value {
    let v = s.get_ok("/v1/scenes", token);
    v["scenes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|x| x["id"] == id)
        .unwrap_or_else(|| panic!("scene {id} is not listed: {v}"))
        .clone()
}

#[test]
fn a_scene_whose_stored_state_cannot_be_read_is_listed_damaged_refused_and_deletable() {
    let data = data_dir("damaged");
    let s = Server::start(&data, &["--no-demo"]);
    let t = s.admin.clone();
    let snapshot_row = s.create_scene(&t, FOX);
    let journal_row = s.create_scene(&t, FOX);
    let good = s.create_scene(&t, FOX);
    for id in [&snapshot_row, &journal_row, &good] {
        s.pause(&t, id, true);
        s.post_ok(
            &format!("/v1/scenes/{id}/commands"),
            &t,
            json!({ "commands": [{ "characterId": "0", "speed": 1.5 }] }),
        );
        s.step(&t, id, 3);
    }
    let good_digest = s.state(&t, &good)["digest"].clone();
    assert_eq!(s.stop(), Some(0));

    // A state snapshot row SQLite no longer reads as bytes; a journal row that no longer
    // decodes, with no snapshot covering it.
    let db = data.join("rigstream.db");
    sql(
        &db,
        &format!(
            "UPDATE state_snapshots SET state = 'not bytes' WHERE scene_id = '{snapshot_row}'"
        ),
    );
    sql(
        &db,
        &format!(
            "DELETE FROM state_snapshots WHERE scene_id = '{journal_row}'; \
             UPDATE journal SET body = X'ffffffff' WHERE scene_id = '{journal_row}'"
        ),
    );

    let s = Server::start(&data, &["--no-demo"]);
    let (st, v) = s.http("GET", "/readyz", None, None);
    assert_eq!(st, 200, "the other scenes serve: {v}");
    for id in [&snapshot_row, &journal_row] {
        let l = listed(&s, &t, id);
        assert_eq!(l["status"], "SCENE_STATUS_DAMAGED", "{l}");
        assert!(!l["damageReason"].as_str().unwrap().is_empty(), "{l}");
        let one = s.get_ok(&format!("/v1/scenes/{id}"), &t);
        assert_eq!(one["status"], "SCENE_STATUS_DAMAGED", "{one}");
        for (method, path, body) in [
            ("GET", format!("/v1/scenes/{id}/state"), None),
            (
                "POST",
                format!("/v1/scenes/{id}/control"),
                Some(json!({ "step": 1 })),
            ),
        ] {
            let body = body.map(|b| b.to_string());
            let (st, v) = s.http(method, &path, Some(&t), body.as_deref().map(str::as_bytes));
            assert_eq!(st, 409, "{method} {path}: {v}");
            assert_eq!(v["error"]["status"], "FAILED_PRECONDITION", "{v}");
            let m = v["error"]["message"].as_str().unwrap();
            assert!(m.contains("damaged") && m.contains("delete"), "{m}");
        }
    }
    let reason = listed(&s, &t, &snapshot_row)["damageReason"].clone();
    assert!(
        reason.as_str().unwrap().contains("snapshot"),
        "the reason names the unreadable row: {reason}"
    );
    let l = listed(&s, &t, &good);
    assert_eq!(l["status"], "SCENE_STATUS_RUNNING", "{l}");
    assert_eq!(s.state(&t, &good)["digest"], good_digest);
    assert_eq!(s.metric("rigstream_scenes_damaged"), 2.0);

    let (st, v) = s.http(
        "DELETE",
        &format!("/v1/scenes/{snapshot_row}"),
        Some(&t),
        None,
    );
    assert_eq!(st, 200, "{v}");
    assert_eq!(s.metric("rigstream_scenes_damaged"), 1.0);
    let (st, _) = s.http("GET", &format!("/v1/scenes/{snapshot_row}"), Some(&t), None);
    assert_eq!(st, 404);
    let (st, v) = s.http(
        "DELETE",
        &format!("/v1/scenes/{journal_row}"),
        Some(&t),
        None,
    );
    assert_eq!(st, 200, "{v}");
    assert_eq!(s.metric("rigstream_scenes_damaged"), 0.0);
    assert_eq!(s.stop(), Some(0));

    // Deleted for good: a restart lists the good scene alone.
    let s = Server::start(&data, &["--no-demo"]);
    let v = s.get_ok("/v1/scenes", &t);
    assert_eq!(v["scenes"].as_array().unwrap().len(), 1, "{v}");
    assert_eq!(s.metric("rigstream_scenes_damaged"), 0.0);
}

/// A Fox with layers, a blend space and a look-at stage, a morphing cube and a walker with a
/// ragdoll on the ground: every command kind has a character to act on.
const EVERY_KIND: &str = r#"
tick_rate = 60
[[collider]]
kind = "ground"
[[asset]]
name = "fox"
file = "Fox.glb"
scale = 0.01
layers = [{ name = "base" }, { name = "head", mask = ["b_Neck_04"] }]
blend_spaces = [{ name = "gait", points = [{ clip = "Walk", at = [1.0] }, { clip = "Run", at = [3.0] }] }]
ik = [{ name = "look", kind = "look_at", joint = "b_Head_05", forward = [0.0, 1.0, 0.0], max_angle_deg = 45.0 }]
[[asset]]
name = "cube"
file = "AnimatedMorphCube.glb"
[[asset]]
name = "accad"
file = "accad_male2_B3_walk.bvh"
unit_scale = 0.01
[[character]]
name = "fox"
asset = "fox"
clip = "Survey"
[[character]]
name = "cube"
asset = "cube"
clip = "Square"
position = [3.0, 0.0, 0.0]
[[character]]
name = "hero"
asset = "accad"
clip = "accad_male2_B3_walk"
position = [-3.0, 0.0, 0.0]
"#;

#[test]
fn a_scene_through_every_command_kind_restarts_from_its_state_snapshot_not_from_tick_0() {
    let data = data_dir("every-kind");
    let s = Server::start(&data, &["--no-demo"]);
    let t = s.admin.clone();
    let id = s.create_scene(&t, "tick_rate = 60\n");
    let at = |p: &str| format!("/v1/scenes/{id}/{p}");
    s.post_ok(&at("scenario"), &t, json!({ "scenario": EVERY_KIND }));
    s.pause(&t, &id, true);
    let commands = |list: Value| {
        s.post_ok(&at("commands"), &t, json!({ "commands": list }));
    };
    commands(json!([
        { "characterId": "0", "play": { "clip": "Walk", "fadeInS": 0.2, "easing": "EASING_SMOOTHSTEP", "loopMode": "LOOP_MODE_PING_PONG" } },
        { "characterId": "0", "layer": 1, "layerWeight": { "weight": 0.5, "rampS": 0.3 } },
        { "characterId": "0", "ikTarget": { "stage": "look", "target": { "x": 1.0, "y": 0.5, "z": 2.0 }, "weight": 0.8 } },
        { "characterId": "1", "morphWeight": { "target": "0", "weight": 0.7, "rampS": 0.2 } },
        { "characterId": "2", "ragdoll": { "action": "ACTION_POWER", "stiffness": 40.0, "damping": 4.0 } },
    ]));
    s.step(&t, &id, 20);
    commands(json!([
        { "characterId": "0", "crossfade": { "clip": "Run", "durationS": 0.4, "loopMode": "LOOP_MODE_LOOP" } },
        { "characterId": "0", "queue": { "clip": "Walk", "fadeS": 0.3 } },
        { "characterId": "0", "speed": 1.25 },
        { "characterId": "0", "seekS": 0.1 },
        { "characterId": "0", "world": { "translation": { "x": 0.5, "y": 0.0, "z": -1.0 }, "rotation": { "x": 0.0, "y": 0.38268343, "z": 0.0, "w": 0.9238795 }, "scale": { "x": 1.0, "y": 1.0, "z": 1.0 } } },
        { "characterId": "2", "ragdoll": { "action": "ACTION_UNPOWER" } },
        { "characterId": "2", "ragdoll": { "action": "ACTION_PARTIAL", "joint": "Spine1" } },
    ]));
    s.step(&t, &id, 20);
    let fox_hash = s.state(&t, &id)["characters"][0]["assetHash"].clone();
    let spawned = s.post_ok(
        &at("characters"),
        &t,
        json!({ "assetHash": fox_hash, "clip": "Walk", "world": { "translation": { "x": 0.0, "y": 0.0, "z": 4.0 } } }),
    )["characterId"]
        .clone();
    commands(json!([
        { "characterId": "0", "playSpace": { "space": "gait", "fadeInS": 0.1, "x": 1.5 } },
        { "characterId": "0", "setParam": { "x": 2.5, "durationS": 0.3, "easing": "EASING_QUAD_IN_OUT" } },
        { "characterId": "0", "layer": 1, "stop": { "fadeOutS": 0.2 } },
        { "characterId": "2", "ragdoll": { "action": "ACTION_RAGDOLL" } },
        { "characterId": "2", "ragdoll": { "action": "ACTION_IMPULSE", "joint": "Spine1", "impulse": { "x": 0.0, "y": 0.0, "z": -30.0 } } },
    ]));
    s.step(&t, &id, 30);
    commands(json!([
        { "characterId": "2", "ragdoll": { "action": "ACTION_BLEND_BACK", "clip": "accad_male2_B3_walk", "durationS": 0.4 } },
    ]));
    let (st, v) = s.http(
        "DELETE",
        &format!("/v1/scenes/{id}/characters/{}", spawned.as_str().unwrap()),
        Some(&t),
        None,
    );
    assert_eq!(st, 200, "{v}");
    s.post_ok(&at("control"), &t, json!({ "seekTick": "120" }));
    s.post_ok(&at("control"), &t, json!({ "seekTick": "90" }));
    s.post_ok(&at("control"), &t, json!({ "tickRateHz": 30 }));
    s.step(&t, &id, 15);
    commands(json!([{ "characterId": "2", "ragdoll": { "action": "ACTION_ANIMATE" } }]));
    s.step(&t, &id, 5);
    let before = s.state(&t, &id);
    assert_eq!(s.stop(), Some(0));

    let s = Server::start(&data, &["--no-demo"]);
    let (_, text) = s.http("GET", "/metrics", None, None);
    assert!(
        text.as_str()
            .unwrap()
            .contains("rigstream_replayed_ticks_total"),
        "the restart counts the ticks it replayed"
    );
    assert_eq!(s.metric("rigstream_state_snapshot_restores_total"), 1.0);
    assert_eq!(
        s.metric("rigstream_replayed_ticks_total"),
        0.0,
        "restored from the state snapshot written at the stop, nothing replayed"
    );
    assert_eq!(s.metric("rigstream_replay_mismatches_total"), 0.0);
    let after = s.state(&t, &id);
    assert_eq!(after["tick"], before["tick"]);
    assert_eq!(after["digest"], before["digest"]);
    assert_eq!(after["characters"], before["characters"]);
}

/// A hundred Foxes, walking and running.
const CROWD: &str = "tick_rate = 60\n[[asset]]\nname = \"fox\"\nfile = \"Fox.glb\"\nscale = 0.01\n\n[[crowd]]\nname = \"fox\"\nasset = \"fox\"\ncount = 100\nclips = [\"Walk\", \"Run\"]\narea = [30.0, 30.0]\n";

#[test]
fn a_long_step_runs_in_slices_and_the_scene_answers_reads_meanwhile() {
    let data = data_dir("sliced-step");
    // A cap above the default, so that a step of unwatched Foxes (whose poses are not
    // evaluated) lasts seconds in any build.
    let config = data.join("limits.toml");
    std::fs::write(
        &config,
        "[limits]\nmax_jump_ticks = 1000000\nmax_character_ticks_per_call = 100000000\n",
    )
    .unwrap();
    let s = Server::start(&data, &["--no-demo", "--config", config.to_str().unwrap()]);
    let t = s.admin.clone();
    let sliced = s.create_scene(&t, CROWD);
    let pieces = s.create_scene(&t, CROWD);
    for id in [&sliced, &pieces] {
        // Paused wherever the clock was, then both back to tick 0.
        s.pause(&t, id, true);
        s.post_ok(
            &format!("/v1/scenes/{id}/control"),
            &t,
            json!({ "seekTick": "0" }),
        );
    }
    // Size the long step to about 4 s of this build's ticks (a longer one if it ends before
    // three reads: other tests share the CPUs).
    let t0 = Instant::now();
    s.step(&t, &sliced, 1000);
    let per_tick = t0.elapsed().as_secs_f64() / 1000.0;
    let mut stepped = 1000;
    let mut n = ((4.0 / per_tick) as u32).clamp(1000, 200_000);
    let mut reads = Vec::new();
    for _ in 0..3 {
        let step_s;
        (step_s, reads) = std::thread::scope(|scope| {
            let long = scope.spawn(|| {
                let t0 = Instant::now();
                s.step(&t, &sliced, n);
                t0.elapsed()
            });
            let mut reads = Vec::new();
            std::thread::sleep(Duration::from_millis(50));
            while !long.is_finished() {
                let t0 = Instant::now();
                let (st, v) = s.http("GET", &format!("/v1/scenes/{sliced}/state"), Some(&t), None);
                reads.push((st, t0.elapsed(), v["tick"].clone()));
                std::thread::sleep(Duration::from_millis(100));
            }
            (long.join().unwrap(), reads)
        });
        stepped += n;
        eprintln!(
            "step {n} ticks of 100 Foxes: {step_s:?} ({:.2} ms a tick before); {} reads meanwhile",
            per_tick * 1e3,
            reads.len()
        );
        // Enough reads, or one that waited (the failure this test is for): no longer step.
        if reads.len() >= 3 || reads.iter().any(|r| r.1 >= Duration::from_secs(1)) {
            break;
        }
        n = n.saturating_mul(4).min(1_000_000);
    }
    assert!(
        reads.len() >= 3,
        "reads answered while the step ran: {reads:?}"
    );
    for (st, took, tick) in &reads {
        assert_eq!(*st, 200, "GET /state during the step: {tick}");
        assert!(
            *took < Duration::from_secs(1),
            "GET /state took {took:?} during the step"
        );
    }
    // The sliced steps computed what steps of at most 500 ticks compute.
    let mut left = stepped;
    while left > 0 {
        let k = left.min(500);
        s.step(&t, &pieces, k);
        left -= k;
    }
    let a = s.state(&t, &sliced);
    let b = s.state(&t, &pieces);
    assert_eq!(a["tick"], b["tick"]);
    assert_eq!(a["digest"], b["digest"]);
}

#[test]
fn a_scene_row_that_cannot_be_read_is_listed_damaged_and_the_others_start() {
    let data = data_dir("damaged-rows");
    let s = Server::start(&data, &["--no-demo"]);
    let t = s.admin.clone();
    let no_revision = s.create_scene(&t, FOX);
    let bad_name = s.create_scene(&t, FOX);
    let good = s.create_scene(&t, FOX);
    assert_eq!(s.stop(), Some(0));
    let db = data.join("rigstream.db");
    sql(
        &db,
        &format!(
            "DELETE FROM scenario_revisions WHERE scene_id = '{no_revision}'; \
             UPDATE scenes SET name = X'00ff' WHERE id = '{bad_name}'"
        ),
    );
    let s = Server::start(&data, &["--no-demo"]);
    for (id, says) in [(&no_revision, "scenario"), (&bad_name, "name")] {
        let l = listed(&s, &t, id);
        assert_eq!(l["status"], "SCENE_STATUS_DAMAGED", "{l}");
        let reason = l["damageReason"].as_str().unwrap();
        assert!(reason.contains(says), "{reason}");
    }
    assert_eq!(listed(&s, &t, &good)["status"], "SCENE_STATUS_RUNNING");
    assert_eq!(s.metric("rigstream_scenes_damaged"), 2.0);
    for id in [&no_revision, &bad_name] {
        let (st, v) = s.http("DELETE", &format!("/v1/scenes/{id}"), Some(&t), None);
        assert_eq!(st, 200, "{v}");
    }
    assert_eq!(s.metric("rigstream_scenes_damaged"), 0.0);
}
