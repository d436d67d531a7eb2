//! A cluster on this machine: a 3-node NATS cluster (real `nats-server` processes), a
//! throwaway PostgreSQL, 2 `rigstream sim` and 2 `rigstream edge` processes, clients over
//! real sockets. What a client sees on an edge is what `serve` would show it; a sim killed
//! with `kill -9` hands its scenes to the other, bit for bit.
#![allow(clippy::too_many_lines, reason = "a test reads as one scenario")]

mod common;

use std::io::{Read, Write};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use common::{Decoders, Server, data_dir};
use rigstream_proto::v1 as pb;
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
[[character]]
name = "fox2"
asset = "fox"
clip = "Run"
position = [2.0, 0.0, 0.0]
"#;

/// The `nats-server` binary: `RIGSTREAM_NATS_SERVER`, else where `./test.sh` installs it.
fn nats_server_bin() -> PathBuf {
    if let Ok(p) = std::env::var("RIGSTREAM_NATS_SERVER") {
        return p.into();
    }
    let home = std::env::var("HOME").unwrap_or_else(|_| "/root".into());
    let p = PathBuf::from(home).join(".cache/rigstream-tools/bin/nats-server");
    assert!(
        p.exists(),
        "nats-server is not installed at {}: ./test.sh installs it (tests/tools.sh), or set \
         RIGSTREAM_NATS_SERVER",
        p.display()
    );
    p
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A NATS cluster of real `nats-server` processes on loopback.
struct Nats {
    nodes: Vec<Option<Child>>,
    urls: Vec<String>,
    monitors: Vec<u16>,
}

impl Nats {
    fn start(n: usize, dir: &std::path::Path) -> Nats {
        Self::start_on(n, dir, "127.0.0.1")
    }

    /// [`Nats::start`] listening for clients on `addr` (e.g. `0.0.0.0`, for a client in a
    /// test's own network namespace).
    fn start_on(n: usize, dir: &std::path::Path, addr: &str) -> Nats {
        let bin = nats_server_bin();
        // All held open while they are chosen, so no two are the same.
        let held: Vec<std::net::TcpListener> = (0..3 * n)
            .map(|_| std::net::TcpListener::bind("127.0.0.1:0").unwrap())
            .collect();
        let p: Vec<u16> = held
            .iter()
            .map(|l| l.local_addr().unwrap().port())
            .collect();
        drop(held);
        let ports: Vec<(u16, u16, u16)> = (0..n)
            .map(|i| (p[3 * i], p[3 * i + 1], p[3 * i + 2]))
            .collect();
        let mut nodes = Vec::new();
        for (i, (client, route, monitor)) in ports.iter().enumerate() {
            let routes: Vec<String> = ports
                .iter()
                .enumerate()
                .filter(|(j, _)| *j != i)
                .map(|(_, (_, r, _))| format!("nats://127.0.0.1:{r}"))
                .collect();
            let log = std::fs::File::create(dir.join(format!("nats-{i}.log"))).unwrap();
            let child = Command::new(&bin)
                .args([
                    "-a",
                    addr,
                    "-p",
                    &client.to_string(),
                    "-m",
                    &monitor.to_string(),
                ])
                .args(["-n", &format!("n{i}"), "--cluster_name", "rigstream-test"])
                .args(["--cluster", &format!("nats://127.0.0.1:{route}")])
                .args(["--routes", &routes.join(",")])
                .stdout(Stdio::null())
                .stderr(log)
                .spawn()
                .expect("start nats-server");
            nodes.push(Some(child));
        }
        let nats = Nats {
            nodes,
            urls: ports
                .iter()
                .map(|(c, _, _)| format!("nats://127.0.0.1:{c}"))
                .collect(),
            monitors: ports.iter().map(|(_, _, m)| *m).collect(),
        };
        nats.wait_routed();
        nats
    }

    /// Waits until every node routes to every other.
    fn wait_routed(&self) {
        let peers = self.nodes.len() - 1;
        // Generous: on a loaded 2-core machine the routes settle in seconds.
        let deadline = Instant::now() + Duration::from_secs(45);
        for m in &self.monitors {
            loop {
                assert!(Instant::now() < deadline, "NATS routes did not form");
                // Each peer's name appears once per pooled route; count the distinct ones.
                let routed = http_get(*m, "/routez").map_or(0, |b| {
                    let names: std::collections::BTreeSet<&str> = b
                        .split("\"remote_name\": \"")
                        .skip(1)
                        .filter_map(|r| r.split('"').next())
                        .collect();
                    names.len()
                });
                if routed >= peers {
                    break;
                }
                std::thread::sleep(Duration::from_millis(50));
            }
        }
    }

    fn all(&self) -> String {
        self.urls.join(",")
    }

    fn kill(&mut self, i: usize) {
        if let Some(mut c) = self.nodes[i].take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

impl Drop for Nats {
    fn drop(&mut self) {
        for i in 0..self.nodes.len() {
            self.kill(i);
        }
    }
}

fn http_get(port: u16, path: &str) -> Option<String> {
    let mut s = std::net::TcpStream::connect(("127.0.0.1", port)).ok()?;
    s.set_read_timeout(Some(Duration::from_secs(2))).ok()?;
    write!(s, "GET {path} HTTP/1.0\r\nHost: 127.0.0.1\r\n\r\n").ok()?;
    let mut out = String::new();
    s.read_to_string(&mut out).ok()?;
    Some(out)
}

/// The whole cluster.
struct Cluster {
    _pg: PgCluster,
    url: String,
    nats: Nats,
    sims: Vec<Option<Server>>,
    edges: Vec<Option<Server>>,
    admin: String,
    name: String,
}

impl Cluster {
    fn start(name: &str) -> Cluster {
        let pg = PgCluster::start().expect("start a throwaway PostgreSQL");
        let url = pg.create_database(name).unwrap();
        let dir = data_dir(&format!("{name}-nats"));
        let nats = Nats::start(3, &dir);
        let mut c = Cluster {
            _pg: pg,
            url,
            nats,
            sims: Vec::new(),
            edges: Vec::new(),
            admin: String::new(),
            name: name.to_owned(),
        };
        // The first process on the empty store makes the operator's token.
        let first = c.spawn("sim", 0, &c.nats.all());
        c.admin = first.admin.clone();
        c.sims.push(Some(first));
        let s2 = c.spawn("sim", 1, &c.nats.all());
        c.sims.push(Some(s2));
        for i in 0..2 {
            let e = c.spawn("edge", i, &c.nats.all());
            c.edges.push(Some(e));
        }
        c
    }

    fn spawn(&self, role: &str, i: usize, nats: &str) -> Server {
        let data = data_dir(&format!("{}-{role}-{i}", self.name));
        if !self.admin.is_empty() {
            std::fs::write(data.join("admin-token"), format!("{}\n", self.admin)).unwrap();
        }
        let log = std::fs::File::create(data.join("log")).unwrap();
        Server::spawn_role(
            role,
            &data,
            &["--no-demo", "--store-url", &self.url, "--nats", nats],
            &[("RIGSTREAM_LOG", "info")],
            Stdio::from(log),
        )
    }

    fn edge(&self, i: usize) -> &Server {
        self.edges[i].as_ref().unwrap()
    }

    fn store(&self) -> Store {
        Store::connect(&self.url, &data_dir(&format!("{}-reader", self.name))).unwrap()
    }

    /// The index of the sim that owns `scene` (by the lease's owner, `host/pid/salt`).
    fn owner(&self, scene: &str) -> (usize, u64) {
        let lease = self
            .store()
            .lease(scene)
            .unwrap()
            .expect("the scene has a lease");
        let pid: u32 = lease.owner.split('/').nth(1).unwrap().parse().unwrap();
        let i = self
            .sims
            .iter()
            .position(|s| s.as_ref().is_some_and(|s| s.child.id() == pid))
            .unwrap_or_else(|| panic!("no running sim is {}", lease.owner));
        (i, lease.epoch)
    }
}

fn subscribe_all(scene: &str) -> pb::SubscribeRequest {
    pb::SubscribeRequest {
        scene_id: scene.into(),
        ..Default::default()
    }
}

/// A WebSocket client decoding everything it gets on a task; the latest state is shared.
struct Viewer {
    decoded: Arc<Mutex<Decoders>>,
    /// How the stream ended, once it did (the close code and reason, if any).
    ended: Arc<Mutex<Option<Ending>>>,
}

/// How a stream ended: its close code and reason, if it sent one.
type Ending = Option<(u16, String)>;

impl Viewer {
    fn open(rt: &tokio::runtime::Runtime, on: &Server, scene: &str, token: &str) -> Viewer {
        let mut ws = rt.block_on(on.ws(scene, token, subscribe_all(scene)));
        let decoded = Arc::new(Mutex::new(Decoders::default()));
        let ended = Arc::new(Mutex::new(None));
        let (d, e) = (decoded.clone(), ended.clone());
        rt.spawn(async move {
            let end = loop {
                // No deadline of its own: a paused scene may be silent while a step crosses a
                // slow network; the waits (`until`) bound the test.
                match next_message(&mut ws).await {
                    Ok(pb::ServerMessage {
                        message: Some(pb::server_message::Message::Close(c)),
                    }) => break Some((c.code as u16, c.reason)),
                    Ok(m) => d.lock().unwrap().apply(&m),
                    Err(close) => break close,
                }
            };
            *e.lock().unwrap() = Some(end);
        });
        Viewer { decoded, ended }
    }

    /// Waits until it decoded the frame of `tick`.
    fn until(&self, tick: u64) {
        let deadline = Instant::now() + Duration::from_secs(30);
        loop {
            if self.decoded.lock().unwrap().frames.contains(&tick) {
                return;
            }
            if let Some(end) = self.ended.lock().unwrap().clone() {
                panic!("the stream ended before tick {tick}: {end:?}");
            }
            assert!(Instant::now() < deadline, "tick {tick} did not arrive");
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    fn pose(&self, id: u64) -> String {
        format!("{:?}", self.decoded.lock().unwrap().pose(id).local)
    }
}

fn tick_of(s: &Server, scene: &str) -> u64 {
    s.state(&s.admin, scene)["tick"]
        .as_str()
        .unwrap()
        .parse()
        .unwrap()
}

#[test]
fn two_edges_watch_one_scene_and_either_reaches_its_owner() {
    let c = Cluster::start("edges");
    let rt = tokio::runtime::Runtime::new().unwrap();
    let (e1, e2) = (c.edge(0), c.edge(1));
    let scene = e1.create_scene(&c.admin, FOX);
    e1.pause(&c.admin, &scene, true);
    let v1 = Viewer::open(&rt, e1, &scene, &c.admin);
    let v2 = Viewer::open(&rt, e2, &scene, &c.admin);
    let t0 = tick_of(e2, &scene);
    // A command through one edge, steps through the other: both reach the owner.
    e1.post_ok(
        &format!("/v1/scenes/{scene}/commands"),
        &c.admin,
        json!({ "commands": [{ "characterId": "0", "crossfade": { "clip": "Run", "durationS": 0.2 } }] }),
    );
    e2.step(&c.admin, &scene, 20);
    assert_eq!(
        tick_of(e1, &scene),
        t0 + 20,
        "both edges see the owner's tick"
    );
    v1.until(t0 + 20);
    v2.until(t0 + 20);
    for id in [0, 1] {
        assert_eq!(
            v1.pose(id),
            v2.pose(id),
            "character {id}: the same pose on both edges"
        );
    }
    // A token made through one edge works on the other; a ticket issued by one opens a
    // stream on the other, once.
    let made = e1.post_ok(
        "/v1/tenants/default/tokens",
        &c.admin,
        json!({ "scopes": ["SCOPE_VIEW"] }),
    );
    let viewer_token = made["secret"].as_str().unwrap().to_owned();
    assert_eq!(
        e2.http("GET", "/v1/scenes", Some(&viewer_token), None).0,
        200
    );
    let ticket = e1.post_ok(&format!("/v1/scenes/{scene}/tickets"), &c.admin, json!({}))["ticket"]
        .as_str()
        .unwrap()
        .to_owned();
    let with_ticket = |on: &Server| {
        let mut r = tokio_tungstenite::tungstenite::client::IntoClientRequest::into_client_request(
            format!("ws://{}/v1/scenes/{scene}/stream?ticket={ticket}", on.http),
        )
        .unwrap();
        r.headers_mut()
            .insert("origin", "http://localhost:5173".parse().unwrap());
        r
    };
    assert!(
        rt.block_on(tokio_tungstenite::connect_async(with_ticket(e2)))
            .is_ok(),
        "redeemed on the other edge"
    );
    assert!(
        rt.block_on(tokio_tungstenite::connect_async(with_ticket(e1)))
            .is_err(),
        "and only once"
    );
    // A frame rendered through an edge is drawn by the owning sim: the same picture as
    // `serve` draws of the same scene at the same tick.
    let plain = data_dir("edges-plain");
    let r = Server::start(&plain, &["--no-demo"]);
    let at = |s: &Server, token: &str, scene: &str| {
        s.post_ok(
            &format!("/v1/scenes/{scene}/control"),
            token,
            json!({ "seekTick": "40" }),
        );
        let (code, png) = s.http_raw(
            "GET",
            &format!("/v1/scenes/{scene}/frame.png?width=96&height=64"),
            Some(token),
            None,
            &[],
        );
        assert_eq!(code, 200, "{}", String::from_utf8_lossy(&png));
        rigstream_render::Image::from_png(&png).unwrap()
    };
    let ref_scene = r.create_scene(&r.admin, FOX);
    r.pause(&r.admin, &ref_scene, true);
    let want = at(&r, &r.admin, &ref_scene);
    let fresh = e1.create_scene(&c.admin, FOX);
    e1.pause(&c.admin, &fresh, true);
    let got = at(e2, &c.admin, &fresh);
    assert_eq!((got.width, got.height), (96, 64));
    let differ = (0..got.height)
        .flat_map(|y| (0..got.width).map(move |x| (x, y)))
        .filter(|&(x, y)| {
            let (a, b) = (want.pixel(x, y), got.pixel(x, y));
            (0..3).any(|k| (i32::from(a[k]) - i32::from(b[k])).abs() > 8)
        })
        .count();
    assert!(
        differ * 100 <= (96 * 64),
        "{differ} of {} pixels differ from serve's render",
        96 * 64
    );
    assert!(
        forwarded(e2, "forwarded_render") >= 1.0,
        "the edge forwarded the render to the owner"
    );
    let (owner, epoch) = c.owner(&scene);
    assert_eq!(epoch, 1);
    let sim = c.sims[owner].as_ref().unwrap();
    assert!(
        sim.metric("rigstream_cluster_calls_total") > 0.0 || sim.metric("rigstream_scenes") >= 1.0
    );
}

/// The first half of a script on any server (paused, seek, crossfade at tick 20, 30 steps,
/// a spawn with an idempotency key): the spawn's answer.
fn first_half(s: &Server, admin: &str, scene: &str) -> serde_json::Value {
    s.pause(admin, scene, true);
    s.post_ok(
        &format!("/v1/scenes/{scene}/control"),
        admin,
        json!({ "seekTick": "5" }),
    );
    s.post_ok(
        &format!("/v1/scenes/{scene}/commands"),
        admin,
        json!({ "commands": [{ "characterId": "0", "crossfade": { "clip": "Run", "durationS": 0.5 } }], "atTick": "20" }),
    );
    s.step(admin, scene, 30);
    spawn(s, admin, scene)
}

fn spawn(s: &Server, admin: &str, scene: &str) -> serde_json::Value {
    let hash = s.state(admin, scene)["characters"][0]["assetHash"]
        .as_str()
        .unwrap()
        .to_owned();
    s.post_ok(
        &format!("/v1/scenes/{scene}/characters"),
        admin,
        json!({ "assetHash": hash, "clip": "Survey", "world": { "translation": { "x": 3.0 } }, "idempotencyKey": "spawn-1" }),
    )
}

fn second_half(s: &Server, admin: &str, scene: &str) -> String {
    s.step(admin, scene, 25);
    s.post_ok(
        &format!("/v1/scenes/{scene}/commands"),
        admin,
        json!({ "commands": [{ "characterId": "1", "speed": 1.7 }] }),
    );
    s.step(admin, scene, 40);
    s.state(admin, scene)["digest"].as_str().unwrap().to_owned()
}

#[test]
fn a_sim_killed_mid_script_hands_its_scene_to_the_other_bit_for_bit() {
    // The uninterrupted run, on `serve` alone.
    let plain = data_dir("cluster-plain");
    let r = Server::start(&plain, &["--no-demo"]);
    let scene = r.create_scene(&r.admin, FOX);
    first_half(&r, &r.admin, &scene);
    let expected = second_half(&r, &r.admin, &scene);
    r.stop();

    let mut c = Cluster::start("failover");
    let rt = tokio::runtime::Runtime::new().unwrap();
    let admin = c.admin.clone();
    let scene = c.edge(0).create_scene(&admin, FOX);
    let spawned = first_half(c.edge(0), &admin, &scene);
    let v1 = Viewer::open(&rt, c.edge(0), &scene, &admin);
    let v2 = Viewer::open(&rt, c.edge(1), &scene, &admin);
    let at = tick_of(c.edge(1), &scene);
    v1.until(at);
    v2.until(at);

    let (owner, epoch) = c.owner(&scene);
    let t0 = Instant::now();
    c.sims[owner].take().unwrap().kill9();
    // The other sim takes the scene once the lease runs out.
    let (new_owner, new_epoch) = loop {
        if let Some(l) = c.store().lease(&scene).unwrap()
            && l.epoch > epoch
        {
            break c.owner(&scene);
        }
        assert!(
            t0.elapsed() < Duration::from_secs(15),
            "no sim took the scene over"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    let takeover = t0.elapsed();
    eprintln!("takeover after kill -9: {:.2} s", takeover.as_secs_f64());
    assert_ne!(new_owner, owner, "the owner changed");
    assert_eq!(new_epoch, epoch + 1, "the lease epoch went up");
    assert!(
        takeover < Duration::from_secs(8),
        "taken over in {takeover:?}; bound 8 s"
    );

    // Every acknowledged command is there: the key answers as before, through the other edge.
    assert_eq!(spawn(c.edge(1), &admin, &scene), spawned);
    let digest = second_half(c.edge(1), &admin, &scene);
    assert_eq!(digest, expected, "the same run as without the kill");
    let end = tick_of(c.edge(0), &scene);
    // Both viewers went on: resynced onto the new owner and decoded to the end.
    v1.until(end);
    v2.until(end);
    for id in [0, 1, 2] {
        assert_eq!(
            v1.pose(id),
            v2.pose(id),
            "character {id} after the failover"
        );
    }
    let moved: f64 = (0..2)
        .map(|i| c.edge(i).metric("rigstream_cluster_resubscribes_total"))
        .sum();
    assert!(
        moved >= 2.0,
        "both subscriptions moved to the new owner ({moved})"
    );
}

#[test]
fn an_edge_without_nats_is_not_ready_and_says_why() {
    let pg = PgCluster::start().expect("start a throwaway PostgreSQL");
    let url = pg.create_database("nonats").unwrap();
    let data = data_dir("edge-nonats");
    let dead = format!("nats://127.0.0.1:{}", free_port());
    let log = std::fs::File::create(data.join("log")).unwrap();
    let e = Server::spawn_role(
        "edge",
        &data,
        &["--no-demo", "--store-url", &url, "--nats", &dead],
        &[],
        Stdio::from(log),
    );
    let (status, body) = e.http("GET", "/readyz", None, None);
    assert_eq!(status, 503, "{body}");
    assert!(body.to_string().contains("NATS is not reachable"), "{body}");
}

#[test]
fn malformed_bus_messages_are_dropped_and_counted_and_reach_no_client() {
    let c = Cluster::start("malformed");
    let rt = tokio::runtime::Runtime::new().unwrap();
    let admin = c.admin.clone();
    let scene = c.edge(0).create_scene(&admin, FOX);
    let v = Viewer::open(&rt, c.edge(1), &scene, &admin);
    let t = tick_of(c.edge(1), &scene);
    v.until(t + 1);
    let (owner, _) = c.owner(&scene);
    let tenant = "default";
    rt.block_on(async {
        let bus = async_nats::connect(c.nats.urls[0].clone()).await.unwrap();
        let calls = format!("rs1.{tenant}.{scene}.call");
        let info = format!("rs1.{tenant}.{scene}.info");
        let good = rigstream_cluster::wire::envelope(
            tenant,
            &scene,
            rigstream_cluster::wire::Body::State(0),
        );
        let truncated = good[..good.len() - 2].to_vec();
        let other_tenant = rigstream_cluster::wire::envelope(
            "someone-else",
            &scene,
            rigstream_cluster::wire::Body::State(0),
        );
        let mut v2 = prost::Message::decode(good.as_slice())
            .map(|e: rigstream_cluster::wire::Envelope| e)
            .unwrap();
        v2.version = 2;
        let other_version = prost::Message::encode_to_vec(&v2);
        for bad in [
            truncated.clone(),
            other_tenant,
            other_version,
            b"\xff\x00junk".to_vec(),
        ] {
            let inbox = bus.new_inbox();
            bus.publish_with_reply(calls.clone(), inbox, bad.clone().into())
                .await
                .unwrap();
            bus.publish(info.clone(), bad.into()).await.unwrap();
        }
        bus.flush().await.unwrap();
    });
    std::thread::sleep(Duration::from_millis(500));
    let sim = c.sims[owner].as_ref().unwrap();
    for reason in ["malformed", "wrong_scene", "version"] {
        let n = dropped(sim, reason);
        assert!(n >= 1.0, "the sim counted {reason}: {n}");
        let e = dropped(c.edge(1), reason);
        assert!(e >= 1.0, "the edge counted {reason}: {e}");
    }
    // Both still serve, and the viewer still streams.
    let t = tick_of(c.edge(0), &scene);
    v.until(t + 2);
    assert_eq!(c.edge(1).http("GET", "/readyz", None, None).0, 200);
    assert_eq!(sim.http("GET", "/readyz", None, None).0, 200);
}

/// `rigstream_cluster_dropped_total{reason}` of a process.
fn dropped(s: &Server, reason: &str) -> f64 {
    let (_, v) = s.http("GET", "/metrics", None, None);
    let label = format!("rigstream_cluster_dropped_total{{reason=\"{reason}\"}} ");
    v.as_str()
        .unwrap()
        .lines()
        .filter_map(|l| l.strip_prefix(&label)?.trim().parse::<f64>().ok())
        .sum()
}

/// A little longer than the service's lease TTL (`LEASE_TTL_MS`, 3 s).
const PAST_LEASE: Duration = Duration::from_millis(3_600);

fn wait_for(what: &str, within: Duration, mut done: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !done() {
        assert!(t0.elapsed() < within, "{what}: not within {within:?}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn a_sim_stopped_past_its_lease_cannot_write_and_steps_down() {
    let c = Cluster::start("fencing");
    let rt = tokio::runtime::Runtime::new().unwrap();
    let admin = c.admin.clone();
    let scene = c.edge(0).create_scene(&admin, FOX);
    let path = format!("/v1/scenes/{scene}/commands");
    let command = json!({ "commands": [{ "characterId": "0", "speed": 1.5 }] });
    c.edge(0).post_ok(&path, &admin, command.clone());
    let v = Viewer::open(&rt, c.edge(1), &scene, &admin);
    let (owner, epoch) = c.owner(&scene);
    let old = c.sims[owner].as_ref().unwrap();
    let pid = old.child.id().to_string();
    assert!(
        Command::new("kill")
            .args(["-STOP", &pid])
            .status()
            .unwrap()
            .success()
    );
    std::thread::sleep(PAST_LEASE);
    let store = c.store();
    wait_for(
        "the other sim takes the scene",
        Duration::from_secs(5),
        || store.lease(&scene).unwrap().unwrap().epoch > epoch,
    );
    // While the old owner is stopped, the edges reach the new one.
    c.edge(0).post_ok(&path, &admin, command.clone());
    assert!(
        Command::new("kill")
            .args(["-CONT", &pid])
            .status()
            .unwrap()
            .success()
    );
    wait_for("the old owner steps down", Duration::from_secs(5), || {
        old.metric("rigstream_lease_step_downs_total") == 1.0
    });
    // Commands after it resumed are answered by the new owner only, once each.
    for _ in 0..5 {
        c.edge(1).post_ok(&path, &admin, command.clone());
    }
    assert_eq!(
        store.journal(&scene).unwrap().len(),
        7,
        "exactly the 7 acknowledged commands are journaled"
    );
    let (new_owner, new_epoch) = c.owner(&scene);
    assert_ne!(new_owner, owner);
    assert_eq!(new_epoch, epoch + 1);
    let t = tick_of(c.edge(1), &scene);
    v.until(t + 5);
}

#[test]
fn streams_go_on_through_the_other_nats_nodes_when_one_dies() {
    let mut c = Cluster::start("natsnode");
    let rt = tokio::runtime::Runtime::new().unwrap();
    let admin = c.admin.clone();
    let scene = c.edge(0).create_scene(&admin, FOX);
    let v0 = Viewer::open(&rt, c.edge(0), &scene, &admin);
    let v1 = Viewer::open(&rt, c.edge(1), &scene, &admin);
    let t = tick_of(c.edge(0), &scene);
    v0.until(t + 5);
    v1.until(t + 5);
    // Every process was given all three nodes; the first is where clients connect first.
    c.nats.kill(0);
    let path = format!("/v1/scenes/{scene}/commands");
    let command = json!({ "commands": [{ "characterId": "0", "speed": 1.2 }] });
    // A call may meet the reconnection (503, retry); none may crash anything.
    wait_for(
        "a command is acknowledged again",
        Duration::from_secs(15),
        || {
            c.edge(1)
                .http(
                    "POST",
                    &path,
                    Some(&admin),
                    Some(command.to_string().as_bytes()),
                )
                .0
                == 200
        },
    );
    let t = tick_of(c.edge(0), &scene);
    v0.until(t + 30);
    v1.until(t + 30);
    for s in c.sims.iter_mut().chain(c.edges.iter_mut()).flatten() {
        assert!(s.child.try_wait().unwrap().is_none(), "a process exited");
    }
}

/// A stand-in for the Agones SDK sidecar's REST gateway: answers 200 `{}` to everything and
/// records each request's method, path and body.
fn agones_stand_in() -> (u16, Arc<Mutex<Vec<String>>>) {
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = l.local_addr().unwrap().port();
    let seen = Arc::new(Mutex::new(Vec::new()));
    let s = seen.clone();
    std::thread::spawn(move || {
        for conn in l.incoming() {
            let Ok(mut c) = conn else { continue };
            let mut buf = Vec::new();
            let mut chunk = [0u8; 4096];
            // Headers, then the body its Content-Length names.
            let (head, body) = loop {
                let Ok(n) = c.read(&mut chunk) else {
                    break (String::new(), String::new());
                };
                if n == 0 {
                    break (String::new(), String::new());
                }
                buf.extend_from_slice(&chunk[..n]);
                let text = String::from_utf8_lossy(&buf).to_string();
                if let Some(i) = text.find("\r\n\r\n") {
                    let head = text[..i].to_owned();
                    let len: usize = head
                        .lines()
                        .find_map(|l| {
                            l.to_ascii_lowercase()
                                .strip_prefix("content-length:")
                                .map(|v| v.trim().parse().unwrap_or(0))
                        })
                        .unwrap_or(0);
                    if text.len() >= i + 4 + len {
                        break (head, text[i + 4..i + 4 + len].to_owned());
                    }
                }
            };
            let line = head.lines().next().unwrap_or("").to_owned();
            s.lock().unwrap().push(format!("{line} {body}"));
            let _ = c.write_all(b"HTTP/1.1 200 OK\r\ncontent-type: application/json\r\ncontent-length: 2\r\nconnection: close\r\n\r\n{}");
        }
    });
    (port, seen)
}

#[test]
fn a_sim_under_agones_is_ready_healthy_and_counts_its_scenes() {
    let pg = PgCluster::start().expect("start a throwaway PostgreSQL");
    let url = pg.create_database("agones").unwrap();
    let dir = data_dir("agones-nats");
    let nats = Nats::start(1, &dir);
    let (port, seen) = agones_stand_in();
    let data = data_dir("agones-sim");
    let log = std::fs::File::create(data.join("log")).unwrap();
    let sim = Server::spawn_role(
        "sim",
        &data,
        &["--no-demo", "--store-url", &url, "--nats", &nats.all()],
        &[("AGONES_SDK_HTTP_PORT", &port.to_string())],
        Stdio::from(log),
    );
    let scene = sim.create_scene(&sim.admin, FOX);
    assert!(!scene.is_empty());
    wait_for(
        "Ready, health pings and the scenes counter",
        Duration::from_secs(15),
        || {
            let s = seen.lock().unwrap();
            s.iter().any(|r| r.starts_with("POST /ready "))
                && s.iter().filter(|r| r.starts_with("POST /health ")).count() >= 2
                && s.iter().any(|r| {
                    r.starts_with("PATCH /v1beta1/counters/scenes ") && r.ends_with("{\"count\":1}")
                })
                // Running a scene, it is allocated: a scale-down does not remove it.
                && s.iter().any(|r| r.starts_with("POST /allocate "))
        },
    );
    let s = seen.lock().unwrap();
    let ready = s
        .iter()
        .position(|r| r.starts_with("POST /ready "))
        .unwrap();
    let health = s
        .iter()
        .position(|r| r.starts_with("POST /health "))
        .unwrap();
    assert!(ready < health, "Ready before the first health ping: {s:?}");
    let allocated = s
        .iter()
        .position(|r| r.starts_with("POST /allocate "))
        .unwrap();
    assert!(ready < allocated, "allocated after it was Ready: {s:?}");
}

/// The failover figures of docs/benchmarks.md, not a check: 10 times, `kill -9` the sim that
/// owns a scene watched on both edges, and time the takeover (the lease's epoch goes up) and
/// the viewers' first frame from the new owner; the killed sim is started again each time.
///
///     cargo test -p rigstream-cli --test cluster failover_figures -- --ignored --nocapture
#[test]
#[ignore = "a measurement for docs/benchmarks.md (10 kills, about a minute)"]
fn failover_figures() {
    let mut c = Cluster::start("figures");
    let rt = tokio::runtime::Runtime::new().unwrap();
    let admin = c.admin.clone();
    let (mut takeover, mut resumed) = (Vec::new(), Vec::new());
    for round in 0..10 {
        let scene = c.edge(0).create_scene(&admin, FOX);
        let v = Viewer::open(&rt, c.edge(1), &scene, &admin);
        let t = tick_of(c.edge(1), &scene);
        v.until(t + 2);
        let (owner, epoch) = c.owner(&scene);
        let t0 = Instant::now();
        c.sims[owner].take().unwrap().kill9();
        let store = c.store();
        wait_for("takeover", Duration::from_secs(15), || {
            store
                .lease(&scene)
                .unwrap()
                .is_some_and(|l| l.epoch > epoch)
        });
        takeover.push(t0.elapsed().as_secs_f64());
        let moved = c.edge(1).metric("rigstream_cluster_resubscribes_total");
        wait_for(
            "the viewer's first frame from the new owner",
            Duration::from_secs(15),
            || {
                c.edge(1).metric("rigstream_cluster_resubscribes_total") > moved
                    && v.decoded.lock().unwrap().frames.len() > 5
            },
        );
        let seen = v.decoded.lock().unwrap().frames.len();
        wait_for("frames again", Duration::from_secs(15), || {
            v.decoded.lock().unwrap().frames.len() > seen
        });
        resumed.push(t0.elapsed().as_secs_f64());
        c.sims[owner] = Some(c.spawn("sim", 10 + round, &c.nats.all()));
    }
    let stats = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        (v[v.len() / 2], v[v.len() - 1])
    };
    let (tp50, tmax) = stats(&mut takeover);
    let (rp50, rmax) = stats(&mut resumed);
    println!(
        "failover over 10 kills: takeover p50 {tp50:.2} s, max {tmax:.2} s; viewer resumed p50 {rp50:.2} s, max {rmax:.2} s"
    );
}

#[test]
fn a_sim_that_cannot_reach_the_store_takes_no_scenes_and_says_so() {
    let pg = PgCluster::start().expect("start a throwaway PostgreSQL");
    let url = pg.create_database("nostore").unwrap();
    let dir = data_dir("nostore-nats");
    let nats = Nats::start(1, &dir);
    let data = data_dir("nostore-sim");
    let log_path = data.join("log");
    let log = std::fs::File::create(&log_path).unwrap();
    let sim = Server::spawn_role(
        "sim",
        &data,
        &["--no-demo", "--store-url", &url, "--nats", &nats.all()],
        &[("RIGSTREAM_LOG", "info")],
        Stdio::from(log),
    );
    pg.stop().unwrap();
    wait_for(
        "the sim counts placement passes without the store",
        Duration::from_secs(30),
        || sim.metric("rigstream_cluster_store_errors_total") >= 2.0,
    );
    let logged = std::fs::read_to_string(&log_path).unwrap();
    assert!(
        logged.contains("no scenes are taken"),
        "the log says why: {logged}"
    );
    assert_eq!(sim.metric("rigstream_scenes"), 0.0);
    pg.restart().unwrap();
    // With the store back it takes scenes again: a scene created through it runs.
    wait_for(
        "the store is reachable again",
        Duration::from_secs(30),
        || sim.http("GET", "/v1/scenes", Some(&sim.admin), None).0 == 200,
    );
    let scene = sim.create_scene(&sim.admin, FOX);
    wait_for("the new scene runs", Duration::from_secs(15), || {
        tick_of(&sim, &scene) > 0
    });
}

/// A network namespace of the test's own with a veth pair to this machine: the host end
/// `10.201.<k>.1`, the namespace's `10.201.<k>.2`. Removed on drop.
struct Netns {
    name: String,
    host_ip: String,
    ns_ip: String,
    veth: String,
    host_veth: String,
}

fn run(cmd: &[&str]) {
    let out = Command::new(cmd[0]).args(&cmd[1..]).output().expect(cmd[0]);
    assert!(
        out.status.success(),
        "{}: {}",
        cmd.join(" "),
        String::from_utf8_lossy(&out.stderr)
    );
}

impl Netns {
    fn new() -> Netns {
        assert!(
            Command::new("id")
                .arg("-u")
                .output()
                .is_ok_and(|o| o.stdout.starts_with(b"0")),
            "the partition test makes a network namespace: it runs as root (CI does)"
        );
        let k = std::process::id() % 200 + 20;
        let name = format!("rs-part-{k}");
        let (host, ns) = (format!("rsh{k}"), format!("rsn{k}"));
        // What an earlier run left, if it was killed.
        let _ = Command::new("ip").args(["netns", "del", &name]).output();
        let _ = Command::new("ip").args(["link", "del", &host]).output();
        run(&["ip", "netns", "add", &name]);
        // Made now, so everything after is undone on drop, also when a step fails.
        let netns = Netns {
            name,
            host_ip: format!("10.201.{k}.1"),
            ns_ip: format!("10.201.{k}.2"),
            veth: ns.clone(),
            host_veth: host.clone(),
        };
        run(&[
            "ip", "link", "add", &host, "type", "veth", "peer", "name", &ns,
        ]);
        run(&["ip", "link", "set", &ns, "netns", &netns.name]);
        run(&[
            "ip",
            "addr",
            "add",
            &format!("{}/24", netns.host_ip),
            "dev",
            &host,
        ]);
        run(&["ip", "link", "set", &host, "up"]);
        netns.exec(&[
            "ip",
            "addr",
            "add",
            &format!("{}/24", netns.ns_ip),
            "dev",
            &ns,
        ]);
        netns.exec(&["ip", "link", "set", &ns, "up"]);
        netns.exec(&["ip", "link", "set", "lo", "up"]);
        netns
    }

    fn exec(&self, args: &[&str]) {
        let mut v = vec!["ip", "netns", "exec", self.name.as_str()];
        v.extend_from_slice(args);
        run(&v);
    }

    /// Drops `percent` % of the packets in and out of the namespace's veth (nftables).
    fn lose(&self, percent: u32) {
        let p = percent.to_string();
        self.exec(&["nft", "add", "table", "inet", "rsloss"]);
        for (chain, hook, dir) in [("in", "input", "iifname"), ("out", "output", "oifname")] {
            let spec = format!("{{ type filter hook {hook} priority 0 ; }}");
            self.exec(&["nft", "add", "chain", "inet", "rsloss", chain, &spec]);
            self.exec(&[
                "nft", "add", "rule", "inet", "rsloss", chain, dir, &self.veth, "numgen", "random",
                "mod", "100", "<", &p, "drop",
            ]);
        }
    }
}

impl Drop for Netns {
    fn drop(&mut self) {
        // Whatever still runs inside (a process a failed test did not stop) goes first, or
        // the namespace outlives its name.
        if let Ok(o) = Command::new("ip")
            .args(["netns", "pids", &self.name])
            .output()
        {
            for pid in String::from_utf8_lossy(&o.stdout).split_whitespace() {
                let _ = Command::new("kill").args(["-9", pid]).output();
            }
        }
        let _ = Command::new("ip")
            .args(["netns", "del", &self.name])
            .output();
        let _ = Command::new("ip")
            .args(["link", "del", &self.host_veth])
            .output();
    }
}

/// A child process killed when dropped (also when a test fails).
struct Killed(std::process::Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn toxiproxy_bin() -> PathBuf {
    let p = nats_server_bin().with_file_name("toxiproxy-server");
    assert!(
        p.exists(),
        "toxiproxy-server is not at {}: ./test.sh installs it (tests/tools.sh)",
        p.display()
    );
    p
}

/// `POST` a JSON body to toxiproxy's API.
fn toxi(api: &str, path: &str, body: &serde_json::Value) {
    let mut s = std::net::TcpStream::connect(api).expect("toxiproxy API");
    let b = body.to_string();
    write!(s, "POST {path} HTTP/1.0\r\nHost: x\r\nContent-Type: application/json\r\nContent-Length: {}\r\n\r\n{b}", b.len()).unwrap();
    let mut out = String::new();
    s.read_to_string(&mut out).unwrap();
    assert!(
        out.starts_with("HTTP/1.0 20") || out.starts_with("HTTP/1.1 20"),
        "toxiproxy {path}: {out}"
    );
}

/// The codec's error metric's points (docs/wire-format.md § 4): for every joint its origin
/// and three virtual vertices 3 cm along its x, y and z axes, in world space after FK.
/// `node_parents` are the layout's (node 0 is the world node; joint `j` is node `j + 1`).
fn virtual_vertices(
    node_parents: &[u16],
    world: &rigstream_anim::Transform,
    local: &[rigstream_anim::Transform],
) -> Vec<rigstream_anim::glam::Vec3> {
    use rigstream_anim::glam::{Affine3A, Vec3, Vec3A};
    let root = world.to_affine();
    let mut model: Vec<Affine3A> = Vec::with_capacity(local.len());
    for (j, t) in local.iter().enumerate() {
        let parent = usize::from(node_parents[j + 1]);
        let base = if (1..=j).contains(&parent) {
            model[parent - 1]
        } else {
            root
        };
        model.push(base * t.to_affine());
    }
    let mut out = Vec::with_capacity(model.len() * 4);
    for m in &model {
        let o = m.translation;
        out.push(Vec3::from(o));
        for axis in [Vec3A::X, Vec3A::Y, Vec3A::Z] {
            out.push(Vec3::from(
                o + m.transform_vector3a(axis).normalize() * 0.03,
            ));
        }
    }
    out
}

/// A transform of the JSON API (proto3 JSON leaves a zero component out).
fn from_json(t: &serde_json::Value) -> rigstream_anim::Transform {
    use rigstream_anim::glam::{Quat, Vec3};
    let f = |v: &serde_json::Value, k: &str| v[k].as_f64().unwrap_or(0.0) as f32;
    let v3 = |v: &serde_json::Value| Vec3::new(f(v, "x"), f(v, "y"), f(v, "z"));
    let r = &t["rotation"];
    rigstream_anim::Transform {
        translation: v3(&t["translation"]),
        rotation: Quat::from_xyzw(f(r, "x"), f(r, "y"), f(r, "z"), f(r, "w")),
        scale: if t["scale"].is_object() {
            v3(&t["scale"])
        } else {
            Vec3::ONE
        },
    }
}

#[test]
fn a_partitioned_sim_sends_late_frames_but_never_a_wrong_pose() {
    let netns = Netns::new();
    let pg = PgCluster::start_reachable_from(&netns.host_ip, &format!("{}/32", netns.ns_ip))
        .expect("start a throwaway PostgreSQL");
    let url = pg.create_database("partition").unwrap();
    let dir = data_dir("partition-nats");
    let nats = Nats::start_on(1, &dir, "0.0.0.0");
    let nats_port: u16 = nats.urls[0].rsplit(':').next().unwrap().parse().unwrap();
    // toxiproxy in the namespace: the sim reaches NATS and PostgreSQL only through it,
    // 100 ms each way.
    let api = format!("{}:{}", netns.ns_ip, free_port());
    let _toxiproxy = Command::new("ip")
        .args(["netns", "exec", &netns.name])
        .arg(toxiproxy_bin())
        .args([
            "-host",
            &netns.ns_ip,
            "-port",
            api.rsplit(':').next().unwrap(),
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .map(Killed)
        .expect("start toxiproxy");
    wait_for("toxiproxy's API", Duration::from_secs(10), || {
        std::net::TcpStream::connect(&api).is_ok()
    });
    let (nats_in, pg_in) = (free_port(), free_port());
    for (name, listen, upstream) in [
        ("nats", nats_in, format!("{}:{nats_port}", netns.host_ip)),
        ("pg", pg_in, format!("{}:{}", netns.host_ip, pg.port())),
    ] {
        toxi(
            &api,
            "/proxies",
            &json!({ "name": name, "listen": format!("127.0.0.1:{listen}"), "upstream": upstream, "enabled": true }),
        );
        for stream in ["upstream", "downstream"] {
            toxi(
                &api,
                &format!("/proxies/{name}/toxics"),
                &json!({ "name": format!("delay_{stream}"), "type": "latency", "stream": stream, "attributes": { "latency": 100, "jitter": 10 } }),
            );
        }
    }
    netns.lose(5);

    // The only sim, behind the partition; two edges on this machine.
    let sim_data = data_dir("partition-sim");
    let ns_store = url.replace(&format!("port={}", pg.port()), &format!("port={pg_in}"));
    let sim = Server::spawn_wrapped(
        &["ip", "netns", "exec", &netns.name],
        "sim",
        &sim_data,
        &[
            "--no-demo",
            "--store-url",
            &ns_store,
            "--nats",
            &format!("nats://127.0.0.1:{nats_in}"),
        ],
        &[("RIGSTREAM_LOG", "info")],
        Stdio::from(std::fs::File::create(sim_data.join("log")).unwrap()),
    );
    let admin = sim.admin.clone();
    let edges: Vec<Server> = (0..2)
        .map(|i| {
            let data = data_dir(&format!("partition-edge-{i}"));
            std::fs::write(data.join("admin-token"), format!("{admin}\n")).unwrap();
            Server::spawn_role(
                "edge",
                &data,
                &["--no-demo", "--store-url", &url, "--nats", &nats.all()],
                &[("RIGSTREAM_LOG", "info")],
                Stdio::from(std::fs::File::create(data.join("log")).unwrap()),
            )
        })
        .collect();
    let rt = tokio::runtime::Runtime::new().unwrap();
    // The reference: the same script on `serve` alone, without a partition. The stream's
    // decoded poses are compared with its decoded poses, tick by tick (both are the codec's
    // output for the same deterministic world, each within the profile's bound of it).
    let plain = data_dir("partition-plain");
    let reference = Server::start(&plain, &["--no-demo"]);
    let start = |s: &Server, token: &str| {
        let scene = s.create_scene(token, FOX);
        s.pause(token, &scene, true);
        s.post_ok(
            &format!("/v1/scenes/{scene}/control"),
            token,
            json!({ "seekTick": "5" }),
        );
        scene
    };
    let ref_scene = start(&reference, &reference.admin);
    let scene = start(&edges[0], &admin);
    let ref_viewer = Viewer::open(&rt, &reference, &ref_scene, &reference.admin);
    let viewers: Vec<Viewer> = edges
        .iter()
        .map(|e| Viewer::open(&rt, e, &scene, &admin))
        .collect();
    let bound = rigstream_codec::Profile::Preview.bound_m();
    const TICKS: usize = 8;
    // Against the state at each tick (the codec's metric), and against the same script's
    // stream without a partition.
    let (mut worst, mut worst_ref) = (0f32, 0f32);
    let t0 = Instant::now();
    for _ in 0..TICKS {
        // Through the partition a call may fail (the sim may step down and take the scene
        // again): sent again under its idempotency key, so a step is applied once.
        step_once(
            &edges[1],
            &admin,
            &scene,
            &format!("step-{}", t0.elapsed().as_nanos()),
        );
        reference.step(&reference.admin, &ref_scene, 1);
        let state = patiently(|| {
            let (code, body) = quietly(
                &edges[1],
                "GET",
                &format!("/v1/scenes/{scene}/state"),
                &admin,
                "",
            )?;
            (code == 200).then(|| serde_json::from_str::<serde_json::Value>(&body).ok())?
        });
        let tick: u64 = state["tick"].as_str().unwrap().parse().unwrap();
        assert_eq!(
            tick,
            tick_of(&reference, &ref_scene),
            "both at the same tick"
        );
        ref_viewer.until(tick);
        let want = ref_viewer.decoded.lock().unwrap();
        for v in &viewers {
            v.until(tick);
            let got = v.decoded.lock().unwrap();
            for c in state["characters"].as_array().unwrap() {
                let id: u64 = c["characterId"].as_str().unwrap_or("0").parse().unwrap();
                let (dec, _) = &got.decoders[&id];
                let parents: Vec<u16> = dec.layout().nodes.iter().map(|n| n.parent).collect();
                let exact_local: Vec<_> = c["local"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(from_json)
                    .collect();
                let exact = virtual_vertices(&parents, &from_json(&c["world"]), &exact_local);
                let (a, b) = (want.pose(id), got.pose(id));
                let decoded = virtual_vertices(&parents, &b.world, &b.local);
                let reference = virtual_vertices(&parents, &a.world, &a.local);
                for ((x, y), r) in exact.iter().zip(&decoded).zip(&reference) {
                    worst = worst.max(x.distance(*y));
                    worst_ref = worst_ref.max(r.distance(*y));
                }
            }
        }
    }
    let moved: f64 = edges
        .iter()
        .map(|e| e.metric("rigstream_cluster_resubscribes_total"))
        .sum();
    eprintln!(
        "partition: {TICKS} ticks in {:.1} s, worst virtual-vertex error against the state {worst:.6} m (bound {bound} m), against the unpartitioned stream {worst_ref:.6} m, subscriptions reopened {moved}",
        t0.elapsed().as_secs_f64()
    );
    // f32 FK of a 78-unit figure rounds at about 1e-5.
    assert!(
        worst <= bound + 1e-4,
        "a pose decoded through the partition is {worst} m off the state at its tick"
    );
    // Each stream within the bound of the state: at most twice it apart.
    assert!(
        worst_ref <= 2.0 * bound + 1e-4,
        "and {worst_ref} m off the same script's stream without a partition"
    );
    // The partition was there: each step's call and its journal commit cross it.
    assert!(
        t0.elapsed() >= Duration::from_millis(200) * TICKS as u32,
        "{TICKS} steps in {:?}: no latency was added",
        t0.elapsed()
    );
}

/// `rigstream_cluster_calls_total{reason}` of a process.
fn forwarded(s: &Server, reason: &str) -> f64 {
    let (_, v) = s.http("GET", "/metrics", None, None);
    let label = format!("rigstream_cluster_calls_total{{reason=\"{reason}\"}} ");
    v.as_str()
        .unwrap()
        .lines()
        .filter_map(|l| l.strip_prefix(&label)?.trim().parse::<f64>().ok())
        .sum()
}

/// The next server message of a WebSocket, with no deadline (`common::ws_next` gives up after
/// 20 s of silence).
async fn next_message(ws: &mut common::Ws) -> Result<pb::ServerMessage, Option<(u16, String)>> {
    use futures_util::StreamExt;
    use tokio_tungstenite::tungstenite::Message;
    loop {
        match ws.next().await {
            None | Some(Err(_)) => return Err(None),
            Some(Ok(Message::Binary(b))) => {
                return Ok(prost::Message::decode(b.as_ref()).unwrap());
            }
            Some(Ok(Message::Close(c))) => {
                return Err(c.map(|c| (u16::from(c.code), c.reason.to_string())));
            }
            Some(Ok(_)) => {}
        }
    }
}

/// Tries `f` until it answers, for at most 90 s.
fn patiently<T>(mut f: impl FnMut() -> Option<T>) -> T {
    let t0 = Instant::now();
    loop {
        if let Some(v) = f() {
            return v;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(90),
            "no answer within 90 s"
        );
        std::thread::sleep(Duration::from_millis(200));
    }
}

/// Steps a paused scene one tick, sending the call again under `key` until it is answered.
fn step_once(s: &Server, token: &str, scene: &str, key: &str) {
    let body = json!({ "step": 1, "idempotencyKey": key }).to_string();
    patiently(|| {
        let (code, _) = quietly(
            s,
            "POST",
            &format!("/v1/scenes/{scene}/control"),
            token,
            &body,
        )?;
        (code == 200).then_some(())
    });
}

/// One HTTP/1.0 request that gives `None` instead of panicking when the connection fails or
/// no answer comes within 40 s: the status and the body.
fn quietly(s: &Server, method: &str, path: &str, token: &str, body: &str) -> Option<(u16, String)> {
    let mut c = std::net::TcpStream::connect(&s.http).ok()?;
    c.set_read_timeout(Some(Duration::from_secs(40))).ok()?;
    write!(
        c,
        "{method} {path} HTTP/1.0\r\nHost: x\r\nAuthorization: Bearer {token}\r\nContent-Type: application/json\r\nContent-Length: {}\r\n\r\n{body}",
        body.len()
    )
    .ok()?;
    let mut out = String::new();
    c.read_to_string(&mut out).ok()?;
    let (head, rest) = out.split_once("\r\n\r\n")?;
    let code = head.split_whitespace().nth(1)?.parse().ok()?;
    Some((code, rest.to_owned()))
}
