//! Servers on one shared PostgreSQL store (a throwaway cluster): real `rigstream serve`
//! processes, killed and stopped for real. A scene's journal outlives the process that
//! wrote it, another process continues it bit for bit, and an owner stopped past its lease
//! cannot write once another has taken the scene.
#![allow(clippy::too_many_lines, reason = "a test reads as one scenario")]

mod common;

use std::process::Command;
use std::time::Duration;

use common::{Server, data_dir};
use rigstream_store::Store;
use rigstream_store::pg_cluster::PgCluster;
use serde_json::json;

const FOX: &str = r#"
tick_rate = 60
[[asset]]
name = "fox"
file = "Fox.glb"
[[character]]
name = "fox"
asset = "fox"
clip = "Walk"
"#;

/// A little longer than the service's lease TTL (`LEASE_TTL_MS`, 3 s).
const PAST_LEASE: Duration = Duration::from_millis(3_600);

fn config(data: &std::path::Path) -> String {
    let cfg = data.join("c.toml");
    std::fs::write(&cfg, "[limits]\nstate_snapshot_every_ticks = 10\n").unwrap();
    cfg.to_str().unwrap().to_owned()
}

/// Another machine's server on the shared store: its own data directory (the operator's
/// token copied in, as an operator would hand it over).
fn another(name: &str, admin: &str, url: &str) -> Server {
    let data = data_dir(name);
    std::fs::write(data.join("admin-token"), format!("{admin}\n")).unwrap();
    let cfg = config(&data);
    Server::start(&data, &["--no-demo", "--config", &cfg, "--store-url", url])
}

fn digest(s: &Server, scene: &str) -> String {
    s.state(&s.admin, scene)["digest"]
        .as_str()
        .unwrap()
        .to_owned()
}

/// The first half of the script: a paused scene at tick 5, a crossfade at tick 20, 30
/// steps, a spawn with an idempotency key. Returns the spawn's answer.
fn first_half(s: &Server, scene: &str) -> serde_json::Value {
    let t = &s.admin;
    s.pause(t, scene, true);
    s.post_ok(
        &format!("/v1/scenes/{scene}/control"),
        t,
        json!({ "seekTick": "5" }),
    );
    s.post_ok(
        &format!("/v1/scenes/{scene}/commands"),
        t,
        json!({ "commands": [{ "characterId": "0", "crossfade": { "clip": "Run", "durationS": 0.5 } }], "atTick": "20" }),
    );
    s.step(t, scene, 30);
    spawn(s, scene)
}

fn spawn(s: &Server, scene: &str) -> serde_json::Value {
    let hash = s.state(&s.admin, scene)["characters"][0]["assetHash"]
        .as_str()
        .unwrap()
        .to_owned();
    s.post_ok(
        &format!("/v1/scenes/{scene}/characters"),
        &s.admin,
        json!({ "assetHash": hash, "clip": "Survey", "world": { "translation": { "x": 3.0 } }, "idempotencyKey": "spawn-1" }),
    )
}

fn second_half(s: &Server, scene: &str) -> String {
    let t = &s.admin;
    s.step(t, scene, 25);
    s.post_ok(
        &format!("/v1/scenes/{scene}/commands"),
        t,
        json!({ "commands": [{ "characterId": "1", "speed": 1.7 }] }),
    );
    s.step(t, scene, 40);
    digest(s, scene)
}

#[test]
fn a_killed_servers_scene_continues_on_another_server_bit_for_bit() {
    // The uninterrupted run, on SQLite.
    let plain = data_dir("pg-plain");
    let cfg = config(&plain);
    let r = Server::start(&plain, &["--no-demo", "--config", &cfg]);
    let scene = r.create_scene(&r.admin, FOX);
    first_half(&r, &scene);
    let expected = second_half(&r, &scene);
    r.stop();

    let pg = PgCluster::start().expect("start a throwaway PostgreSQL");
    let url = pg.create_database("handover").unwrap();
    let a_dir = data_dir("pg-a");
    let cfg = config(&a_dir);
    let a = Server::start(
        &a_dir,
        &["--no-demo", "--config", &cfg, "--store-url", &url],
    );
    let admin = a.admin.clone();
    let scene = a.create_scene(&admin, FOX);
    let spawned = first_half(&a, &scene);
    let before = digest(&a, &scene);
    a.kill9();

    std::thread::sleep(PAST_LEASE);
    let b = another("pg-b", &admin, &url);
    assert_eq!(b.metric("rigstream_scenes_held_elsewhere"), 0.0);
    assert_eq!(
        digest(&b, &scene),
        before,
        "replayed from the shared journal"
    );
    assert_eq!(
        spawn(&b, &scene),
        spawned,
        "the acknowledged spawn is there: its key answers as before"
    );
    assert_eq!(
        second_half(&b, &scene),
        expected,
        "the same run as without the kill"
    );
    let store = Store::connect(&url, &data_dir("pg-reader")).unwrap();
    let lease = store.lease(&scene).unwrap().unwrap();
    assert_eq!(lease.epoch, 2, "the second server took the scene over");
    b.stop();
}

#[test]
fn an_owner_stopped_past_its_lease_cannot_write_and_steps_down() {
    let pg = PgCluster::start().expect("start a throwaway PostgreSQL");
    let url = pg.create_database("fencing").unwrap();
    let a_dir = data_dir("pg-fence-a");
    let cfg = config(&a_dir);
    let a = Server::start(
        &a_dir,
        &["--no-demo", "--config", &cfg, "--store-url", &url],
    );
    let admin = a.admin.clone();
    let scene = a.create_scene(&admin, FOX);
    let command = json!({ "commands": [{ "characterId": "0", "speed": 1.5 }] });
    let path = format!("/v1/scenes/{scene}/commands");
    a.post_ok(&path, &admin, command.clone());

    // A second server while the first runs: the scene is not started twice.
    let watcher = another("pg-fence-w", &admin, &url);
    assert_eq!(watcher.metric("rigstream_scenes_held_elsewhere"), 1.0);
    watcher.stop();

    let pid = a.child.id().to_string();
    assert!(
        Command::new("kill")
            .args(["-STOP", &pid])
            .status()
            .unwrap()
            .success()
    );
    std::thread::sleep(PAST_LEASE);
    let c = another("pg-fence-c", &admin, &url);
    let store = Store::connect(&url, &data_dir("pg-fence-reader")).unwrap();
    let lease = store.lease(&scene).unwrap().unwrap();
    assert_eq!(lease.epoch, 2, "the new owner took the lease");
    assert!(
        Command::new("kill")
            .args(["-CONT", &pid])
            .status()
            .unwrap()
            .success()
    );

    // The old owner's write is refused, and it stops serving the scene.
    let (status, body) = a.http(
        "POST",
        &path,
        Some(&admin),
        Some(command.to_string().as_bytes()),
    );
    assert_ne!(status, 200, "the old owner acknowledged a write: {body}");
    let mut stepped_down = 0.0;
    for _ in 0..50 {
        stepped_down = a.metric("rigstream_lease_step_downs_total");
        if stepped_down > 0.0 {
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    assert_eq!(stepped_down, 1.0, "the old owner stepped down");
    let rows = store.journal(&scene).unwrap();
    assert_eq!(
        rows.len(),
        1,
        "only the command acknowledged before the takeover"
    );
    c.post_ok(&path, &admin, command);
    assert_eq!(
        store.journal(&scene).unwrap().len(),
        2,
        "the new owner writes"
    );
    a.stop();
    c.stop();
}

#[test]
fn a_tokens_rate_limit_holds_across_servers_on_one_store() {
    let pg = PgCluster::start().expect("start a throwaway PostgreSQL");
    let url = pg.create_database("rates").unwrap();
    let limited = |name: &str, admin: Option<&str>| {
        let data = data_dir(name);
        if let Some(a) = admin {
            std::fs::write(data.join("admin-token"), format!("{a}\n")).unwrap();
        }
        let cfg = data.join("c.toml");
        // 5 a second, bursts of 10: per server, 8 calls pass.
        std::fs::write(&cfg, "[limits]\ncontrol_per_s = 5\n").unwrap();
        let cfg = cfg.to_str().unwrap().to_owned();
        Server::start(&data, &["--no-demo", "--config", &cfg, "--store-url", &url])
    };
    let a = limited("rates-a", None);
    let b = limited("rates-b", Some(&a.admin));
    // 8 calls on each within one second: 16 against the token's 10 in a second.
    let start = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap();
    std::thread::sleep(Duration::from_millis(
        1_010 - u64::from(start.subsec_millis()),
    ));
    let mut refused = 0;
    for _ in 0..8 {
        for s in [&a, &b] {
            let (status, _) = s.http("GET", "/v1/scenes", Some(&a.admin), None);
            assert!(status == 200 || status == 429, "{status}");
            refused += usize::from(status == 429);
        }
    }
    assert!(
        refused >= 6,
        "only {refused} of 16 calls refused: the limit is per server"
    );
}
