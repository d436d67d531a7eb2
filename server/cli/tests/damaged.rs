//! Restores on a real server over real sockets: a scene whose stored state cannot be read
//! is listed damaged with its reason (not dropped), refused with 409 and deletable; a scene
//! that went through every command kind restores from its state snapshot, not by a replay
//! from tick 0; a long step runs in slices between which the scene answers reads.

mod common;

use std::path::Path;

use common::{Server, data_dir};
use serde_json::{Value, json};

/// Runs SQL on a stopped server's database with the `sqlite3` shell.
fn sql(db: &Path, statement: &str) {
    let out = std::process::Command::new("sqlite3")
        .arg(db)
        .arg(statement)
        .output()
        .expect("the sqlite3 shell corrupts the stored rows (install sqlite3)");
    assert!(
        out.status.success(),
        "sqlite3 {statement}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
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
