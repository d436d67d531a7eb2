//! The service end to end: a real `rigstream serve` process on 127.0.0.1:0, real sockets,
//! real assets (the bundled ones in `assets/`).
#![allow(clippy::too_many_lines, reason = "a test reads as one scenario")]

mod common;

use std::time::{Duration, Instant};

use common::{Decoders, Server, data_dir, ws_next};
use futures_util::StreamExt;
use rigstream_proto::v1 as pb;
use rigstream_proto::v1::control_service_client::ControlServiceClient;
use rigstream_proto::v1::stream_service_client::StreamServiceClient;
use serde_json::json;

const FOX: &str = r#"
tick_rate = 60
[[asset]]
name = "fox"
file = "Fox.glb"
[[asset]]
name = "man"
file = "CesiumMan.glb"
[[character]]
name = "fox"
asset = "fox"
clip = "Walk"
[[character]]
name = "man"
asset = "man"
clip = "0"
position = [2.0, 0.0, 0.0]
"#;

fn crowd(n: usize) -> String {
    format!(
        r#"
seed = 7
tick_rate = 60
[[asset]]
name = "fox"
file = "Fox.glb"
[[crowd]]
name = "fox"
asset = "fox"
count = {n}
clips = ["Survey", "Walk", "Run"]
area = [30.0, 30.0]
speed = [0.8, 1.2]
"#
    )
}

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .unwrap()
}

fn bearer<T>(msg: T, token: &str) -> tonic::Request<T> {
    let mut r = tonic::Request::new(msg);
    r.metadata_mut()
        .insert("authorization", format!("Bearer {token}").parse().unwrap());
    r
}

fn quat_distance(a: &serde_json::Value, b: rigstream_anim::glam::Quat) -> f32 {
    let g = |k: &str| a[k].as_f64().unwrap_or(0.0) as f32;
    let a = rigstream_anim::glam::Quat::from_xyzw(g("x"), g("y"), g("z"), g("w"));
    let b = if a.dot(b) < 0.0 { -b } else { b };
    (a - b).length()
}

fn vec_distance(a: &serde_json::Value, b: rigstream_anim::glam::Vec3) -> f32 {
    let g = |k: &str| a[k].as_f64().unwrap_or(0.0) as f32;
    (rigstream_anim::glam::Vec3::new(g("x"), g("y"), g("z")) - b).length()
}

#[test]
fn subscribe_over_grpc_and_websocket_decodes_the_servers_own_poses() {
    let data = data_dir("both");
    // Room for a whole 12-tick step in the queues (a step is a burst of ticks).
    std::fs::write(data.join("c.toml"), "[limits]\nsubscriber_queue = 64\n").unwrap();
    let cfg = data.join("c.toml");
    let s = Server::start(&data, &["--no-demo", "--config", cfg.to_str().unwrap()]);
    let t = s.admin.clone();
    let scene = s.create_scene(&t, FOX);
    s.pause(&t, &scene, true);
    let rt = runtime();
    rt.block_on(async {
        let req = pb::SubscribeRequest {
            scene_id: scene.clone(),
            profile: pb::Profile::Exact as i32,
            events: true,
            ..Default::default()
        };
        let mut ws = s.ws(&scene, &t, req.clone()).await;
        let mut grpc = StreamServiceClient::new(s.channel().await)
            .subscribe(bearer(req, &t))
            .await
            .unwrap()
            .into_inner();
        let ack_ws = ws_next(&mut ws).await.unwrap();
        let ack_grpc = grpc.next().await.unwrap().unwrap();
        for a in [&ack_ws, &ack_grpc] {
            match a.message.as_ref().unwrap() {
                pb::server_message::Message::Ack(a) => {
                    assert_eq!(a.tick_rate_hz, 60);
                    assert_eq!(a.profile, pb::Profile::Exact as i32);
                }
                other => panic!("first message must be the ack, got {other:?}"),
            }
        }
        let stepped = {
            let v = tokio::task::block_in_place(|| s.step(&t, &scene, 12));
            v["tick"].as_str().unwrap().parse::<u64>().unwrap()
        };
        let (mut dw, mut dg) = (Decoders::default(), Decoders::default());
        let mut payloads_ws = std::collections::BTreeMap::new();
        let mut payloads_grpc = std::collections::BTreeMap::new();
        while dw.last_tick != Some(stepped) {
            let m = ws_next(&mut ws).await.unwrap();
            if let Some(pb::server_message::Message::Frame(f)) = &m.message {
                payloads_ws.insert(f.tick, f.characters.clone());
            }
            dw.apply(&m);
        }
        while dg.last_tick != Some(stepped) {
            let m = grpc.next().await.unwrap().unwrap();
            if let Some(pb::server_message::Message::Frame(f)) = &m.message {
                payloads_grpc.insert(f.tick, f.characters.clone());
            }
            dg.apply(&m);
        }
        // The paused tick's keyframes on joining, then one frame per stepped tick.
        assert_eq!(
            dw.frames.len(),
            1 + 12,
            "the paused tick, then one frame per stepped tick: {:?}",
            dw.frames
        );
        assert_eq!(dw.frames, dg.frames);
        // Encoded once per tick and fanned out: both transports carry the same bytes.
        assert_eq!(payloads_ws, payloads_grpc);
        let state = tokio::task::block_in_place(|| s.state(&t, &scene));
        assert_eq!(state["tick"].as_str().unwrap(), stepped.to_string());
        let chars = state["characters"].as_array().unwrap();
        assert_eq!(chars.len(), 2);
        for d in [&dw, &dg] {
            for c in chars {
                let id: u64 = c["characterId"].as_str().map_or(0, |s| s.parse().unwrap());
                let pose = d.pose(id);
                assert!(vec_distance(&c["world"]["translation"], pose.world.translation) < 1e-3);
                let local = c["local"].as_array().unwrap();
                assert_eq!(local.len(), pose.local.len());
                let mut worst = 0.0f32;
                for (l, p) in local.iter().zip(&pose.local) {
                    worst = worst.max(quat_distance(&l["rotation"], p.rotation));
                    let tol = 1e-3 * p.translation.length().max(1.0);
                    assert!(vec_distance(&l["translation"], p.translation) < tol);
                }
                assert!(worst < 5e-3, "character {id}: rotation error {worst}");
            }
        }
        // A burst longer than the queue: a subscriber that falls behind is resynced at the
        // last tick once the scene is paused again.
        let last = tokio::task::block_in_place(|| s.step(&t, &scene, 300));
        let last: u64 = last["tick"].as_str().unwrap().parse().unwrap();
        while dw.last_tick != Some(last) {
            dw.apply(&ws_next(&mut ws).await.unwrap());
        }
        let state = tokio::task::block_in_place(|| s.state(&t, &scene));
        let fox = &state["characters"][0]["local"];
        let pose = dw.pose(0);
        for (l, p) in fox.as_array().unwrap().iter().zip(&pose.local) {
            assert!(quat_distance(&l["rotation"], p.rotation) < 5e-3);
        }
    });
    assert_eq!(s.stop(), Some(0), "SIGTERM shuts down cleanly");
}

#[test]
fn a_subscriber_that_stops_reading_does_not_change_what_a_healthy_one_gets() {
    let data = data_dir("slow");
    std::fs::write(
        data.join("c.toml"),
        "[limits]\nmax_behind_s = 2.0\nsubscriber_queue = 32\n",
    )
    .unwrap();
    let cfg = data.join("c.toml");
    let s = Server::start(&data, &["--no-demo", "--config", cfg.to_str().unwrap()]);
    let t = s.admin.clone();
    let scene = s.create_scene(&t, &crowd(100));
    let rt = runtime();
    rt.block_on(async {
        // Raw profile: big frames, so the stalled socket's buffers fill within a second.
        let req = pb::SubscribeRequest {
            scene_id: scene.clone(),
            profile: pb::Profile::Raw as i32,
            ..Default::default()
        };
        let mut healthy = s.ws(&scene, &t, req.clone()).await;
        let _stalled = s.ws(&scene, &t, req.clone()).await; // never read
        let mut d = Decoders::default();
        let start = Instant::now();
        let mut rss = Vec::new();
        while start.elapsed() < Duration::from_secs(6) {
            let m = ws_next(&mut healthy).await.unwrap();
            d.apply(&m);
            if rss.len() < (start.elapsed().as_secs() as usize) {
                rss.push(s.rss_kib());
            }
        }
        let f = &d.frames;
        assert!(f.len() > 200, "{} frames in 6 s", f.len());
        assert!(
            f.windows(2).all(|w| w[1] == w[0] + 1),
            "the healthy subscriber saw every tick, in order"
        );
        assert_eq!(d.skipped, 0, "and skipped none");
        let dropped = tokio::task::block_in_place(|| s.metric("rigstream_frames_dropped_total"));
        assert!(dropped > 0.0, "the stalled subscriber skipped frames");
        let closed = tokio::task::block_in_place(|| s.metric("rigstream_subscribers_closed_total"));
        assert!(
            closed >= 1.0,
            "and was closed for staying behind ({closed})"
        );
        // Memory flat: no growth between the 2nd and the last second while one client stalls.
        let grow = rss.last().unwrap().saturating_sub(rss[1]);
        assert!(grow < 40 * 1024, "RSS grew {grow} KiB: {rss:?}");
    });
}

/// Drives a scene with a fixed script: pause, commands at ticks, steps. `kill_after` kills
/// the server (-9) after that many script steps and restarts it on the same data.
fn scripted(kill_after: Option<usize>) -> (String, Vec<String>) {
    let data = data_dir(&format!("kill-{kill_after:?}"));
    // Whole-state snapshots every 10 ticks: a restart continues from the newest one and
    // replays only the journal after it.
    std::fs::write(
        data.join("c.toml"),
        "[limits]\nstate_snapshot_every_ticks = 10\n",
    )
    .unwrap();
    let cfg = data.join("c.toml").to_str().unwrap().to_owned();
    let mut s = Server::start(&data, &["--no-demo", "--config", &cfg]);
    let t = s.admin.clone();
    let scene = s.create_scene(&t, FOX);
    let mut digests = Vec::new();
    // Pausing is the first command: the tick it lands on varies, so seek to a fixed tick.
    s.pause(&t, &scene, true);
    s.post_ok(
        &format!("/v1/scenes/{scene}/control"),
        &t,
        json!({ "seekTick": "5" }),
    );
    type Step = Box<dyn Fn(&Server)>;
    let script: Vec<Step> = vec![
        Box::new(|s: &Server| {
            s.post_ok(
                &format!("/v1/scenes/{}/commands", scene_of(s)),
                &s.admin,
                json!({ "commands": [{ "characterId": "0", "crossfade": { "clip": "Run", "durationS": 0.5, "easing": "EASING_SINE_IN_OUT" } }], "atTick": "20" }),
            );
        }),
        Box::new(|s: &Server| {
            s.step(&s.admin, &scene_of(s), 30);
        }),
        Box::new(|s: &Server| {
            let hash = s.state(&s.admin, &scene_of(s))["characters"][0]["assetHash"]
                .as_str()
                .unwrap()
                .to_owned();
            s.post_ok(
                &format!("/v1/scenes/{}/characters", scene_of(s)),
                &s.admin,
                json!({ "assetHash": hash, "clip": "Survey", "world": { "translation": { "x": 3.0 } }, "idempotencyKey": "spawn-1" }),
            );
        }),
        Box::new(|s: &Server| {
            s.step(&s.admin, &scene_of(s), 25);
        }),
        Box::new(|s: &Server| {
            s.post_ok(
                &format!("/v1/scenes/{}/commands", scene_of(s)),
                &s.admin,
                json!({ "commands": [{ "characterId": "2", "speed": 1.7 }, { "characterId": "1", "layerWeight": { "weight": 0.5, "rampS": 0.3 } }] }),
            );
        }),
        Box::new(|s: &Server| {
            s.step(&s.admin, &scene_of(s), 40);
        }),
    ];
    for (i, f) in script.iter().enumerate() {
        f(&s);
        digests.push(s.state(&t, &scene)["digest"].as_str().unwrap().to_owned());
        if kill_after == Some(i) {
            let data = s.data.clone();
            s.kill9();
            s = Server::start(&data, &["--no-demo", "--config", &cfg]);
            let after = s.state(&t, &scene);
            assert_eq!(
                after["digest"].as_str().unwrap(),
                digests[i],
                "replay reproduces the digest"
            );
            assert_eq!(s.metric("rigstream_replay_mismatches_total"), 0.0);
            if i > 0 {
                // Past tick 10 there is a state snapshot to continue from.
                assert_eq!(s.metric("rigstream_state_snapshot_restores_total"), 1.0);
            }
        }
    }
    s.step(&t, &scene, 10);
    (
        s.state(&t, &scene)["digest"].as_str().unwrap().to_owned(),
        digests,
    )
}

fn scene_of(s: &Server) -> String {
    let v = s.get_ok("/v1/scenes", &s.admin);
    v["scenes"][0]["id"].as_str().unwrap().to_owned()
}

#[test]
fn kill_9_mid_script_then_replay_equals_an_uninterrupted_run() {
    let (clean, clean_steps) = scripted(None);
    let (killed, killed_steps) = scripted(Some(3));
    assert_eq!(clean_steps, killed_steps);
    assert_eq!(clean, killed, "the final digest after kill -9 and replay");
    let (killed_early, _) = scripted(Some(0));
    assert_eq!(clean, killed_early);
}

#[test]
fn acknowledged_commands_survive_kill_9_and_idempotency_keys_too() {
    let data = data_dir("idem");
    let s = Server::start(&data, &["--no-demo"]);
    let t = s.admin.clone();
    let scene = s.create_scene(&t, FOX);
    let body = json!({ "commands": [{ "characterId": "0", "play": { "clip": "Run" } }], "idempotencyKey": "k1" });
    let a = s.post_ok(&format!("/v1/scenes/{scene}/commands"), &t, body.clone());
    let again = s.post_ok(&format!("/v1/scenes/{scene}/commands"), &t, body.clone());
    assert_eq!(a, again, "a retry returns the first answer");
    let data = s.data.clone();
    s.kill9();
    let s = Server::start(&data, &["--no-demo"]);
    let after = s.post_ok(&format!("/v1/scenes/{scene}/commands"), &t, body);
    assert_eq!(a, after, "and still does after kill -9");
    let scenes = s.get_ok("/v1/scenes", &t);
    assert_eq!(scenes["scenes"].as_array().unwrap().len(), 1);
    let tick: u64 = scenes["scenes"][0]["tick"]
        .as_str()
        .unwrap()
        .parse()
        .unwrap();
    // The ack names the tick the command applies at: the one after the tick it was accepted
    // on. A restarted scene resumes at or after the accepting tick, with the command still
    // due (it has not ticked yet when this request comes quickly, as on a loaded machine).
    let applies_at: u64 = a["tick"].as_str().unwrap().parse().unwrap();
    assert!(
        tick + 1 >= applies_at,
        "the clock resumes at or after the tick the command was accepted on ({tick} against {applies_at} - 1)"
    );
}

#[test]
fn the_tenant_matrix() {
    let data = data_dir("tenants");
    let s = Server::start(&data, &["--no-demo"]);
    let op = s.admin.clone();
    let mut tokens = std::collections::BTreeMap::new();
    let mut scenes = std::collections::BTreeMap::new();
    let mut tenant_ids = std::collections::BTreeMap::new();
    for tenant in ["a", "b"] {
        let tn = s.post_ok("/v1/tenants", &op, json!({ "name": tenant }));
        let id = tn["id"].as_str().unwrap().to_owned();
        tenant_ids.insert(tenant, id.clone());
        for scope in ["VIEW", "CONTROL", "ADMIN"] {
            let tk = s.post_ok(
                &format!("/v1/tenants/{id}/tokens"),
                &op,
                json!({ "scopes": [format!("SCOPE_{scope}")] }),
            );
            tokens.insert((tenant, scope), tk["secret"].as_str().unwrap().to_owned());
        }
        let ctl = tokens[&(tenant, "CONTROL")].clone();
        scenes.insert(tenant, s.create_scene(&ctl, FOX));
    }
    let a_scene = scenes["a"].clone();
    // Each call against tenant a's scene, with each token: the status expected.
    type Call<'a> = (&'a str, &'a str, String, Option<String>, [u16; 3], [u16; 3]);
    let calls: Vec<Call> = vec![
        (
            "list",
            "GET",
            "/v1/scenes".into(),
            None,
            [200, 200, 200],
            [200, 200, 200],
        ),
        (
            "get",
            "GET",
            format!("/v1/scenes/{a_scene}"),
            None,
            [200, 200, 200],
            [404, 404, 404],
        ),
        (
            "state",
            "GET",
            format!("/v1/scenes/{a_scene}/state"),
            None,
            [200, 200, 200],
            [404, 404, 404],
        ),
        (
            "ticket",
            "POST",
            format!("/v1/scenes/{a_scene}/tickets"),
            None,
            [200, 200, 200],
            [404, 404, 404],
        ),
        (
            "commands",
            "POST",
            format!("/v1/scenes/{a_scene}/commands"),
            Some(json!({ "commands": [{ "characterId": "0", "speed": 1.5 }] }).to_string()),
            [403, 200, 200],
            [403, 404, 404],
        ),
        (
            "pause",
            "POST",
            format!("/v1/scenes/{a_scene}/control"),
            Some(json!({ "pause": false }).to_string()),
            [403, 200, 200],
            [403, 404, 404],
        ),
        (
            "token",
            "POST",
            "/v1/tenants/TENANT_A/tokens".into(),
            Some(json!({ "scopes": ["SCOPE_VIEW"] }).to_string()),
            [403, 403, 200],
            [403, 403, 403],
        ),
        (
            "tenant",
            "POST",
            "/v1/tenants".into(),
            Some(json!({ "name": "x" }).to_string()),
            [403, 403, 403],
            [403, 403, 403],
        ),
        (
            "delete",
            "DELETE",
            format!("/v1/scenes/{a_scene}"),
            None,
            [403, 200, 200],
            [403, 404, 404],
        ),
    ];
    let v = s.get_ok("/v1/scenes", &tokens[&("a", "VIEW")]);
    assert_eq!(
        v["scenes"].as_array().unwrap().len(),
        1,
        "a sees its one scene"
    );
    let v = s.get_ok("/v1/scenes", &tokens[&("b", "VIEW")]);
    assert_eq!(
        v["scenes"].as_array().unwrap().len(),
        1,
        "b sees only its own"
    );
    assert_ne!(v["scenes"][0]["id"], json!(a_scene));
    let tenant_a = tenant_ids["a"].clone();
    for (name, method, path, body, want_a, want_b) in &calls {
        let path = path.replace("TENANT_A", &tenant_a);
        for (tenant, want) in [("a", want_a), ("b", want_b)] {
            for (i, scope) in ["VIEW", "CONTROL", "ADMIN"].iter().enumerate() {
                if *name == "delete" && tenant == "a" && *scope == "ADMIN" {
                    continue; // deleted by CONTROL already
                }
                let tok = &tokens[&(tenant, *scope)];
                let (st, v) = s.http(method, &path, Some(tok), body.as_deref().map(str::as_bytes));
                assert_eq!(st, want[i], "{name} as {tenant}/{scope}: {v}");
                if st >= 400 {
                    assert!(
                        v["error"]["message"]
                            .as_str()
                            .is_some_and(|m| !m.is_empty()),
                        "{v}"
                    );
                }
            }
        }
        let (st, _) = s.http(method, &path, None, body.as_deref().map(str::as_bytes));
        assert_eq!(st, 401, "{name} without a token");
        let (st, _) = s.http(
            method,
            &path,
            Some("rst_0000.nope"),
            body.as_deref().map(str::as_bytes),
        );
        assert_eq!(st, 401, "{name} with a bad token");
    }
    // WebSocket: a token of tenant a cannot open tenant b's stream.
    let rt = runtime();
    rt.block_on(async {
        let url = format!("ws://{}/v1/scenes/{}/stream", s.http, scenes["b"]);
        for scope in ["VIEW", "ADMIN"] {
            let mut r =
                tokio_tungstenite::tungstenite::client::IntoClientRequest::into_client_request(
                    url.clone(),
                )
                .unwrap();
            r.headers_mut().insert(
                "authorization",
                format!("Bearer {}", tokens[&("a", scope)]).parse().unwrap(),
            );
            let e = tokio_tungstenite::connect_async(r).await.unwrap_err();
            assert!(e.to_string().contains("404"), "{e}");
        }
        let mut ws = s
            .ws(
                &scenes["b"],
                &tokens[&("b", "VIEW")],
                pb::SubscribeRequest::default(),
            )
            .await;
        assert!(matches!(
            ws_next(&mut ws).await.unwrap().message,
            Some(pb::server_message::Message::Ack(_))
        ));
    });
}

#[test]
fn bad_requests_get_the_right_status_and_a_clear_message() {
    let data = data_dir("bad");
    std::fs::write(data.join("c.toml"), "[limits]\ncontrol_per_s = 20\nmax_request_bytes = 65536\nmax_ws_message_bytes = 1024\nws_messages_per_s = 2\n").unwrap();
    let cfg = data.join("c.toml");
    let s = Server::start(&data, &["--no-demo", "--config", cfg.to_str().unwrap()]);
    let t = s.admin.clone();
    let scene = s.create_scene(&t, FOX);
    let check = |st: u16, v: &serde_json::Value, want: u16, status: &str, needle: &str| {
        assert_eq!(st, want, "{v}");
        assert_eq!(v["error"]["status"], status, "{v}");
        assert_eq!(v["error"]["code"], want, "{v}");
        let m = v["error"]["message"].as_str().unwrap();
        assert!(m.contains(needle), "`{m}` should mention `{needle}`");
    };
    let (st, v) = s.http("POST", "/v1/scenes", Some(&t), Some(b"{not json"));
    check(st, &v, 400, "INVALID_ARGUMENT", "CreateSceneRequest");
    let (st, v) = s.http(
        "POST",
        "/v1/scenes",
        Some(&t),
        Some(
            json!({ "scenario": "tick_rate = \"x\"" })
                .to_string()
                .as_bytes(),
        ),
    );
    check(st, &v, 400, "INVALID_ARGUMENT", "scene.toml:1:");
    // A number that is not finite is refused where it is written, at creation, instead of
    // breaking the scene's streams and its snapshot later.
    let (st, v) = s.http(
        "POST",
        "/v1/scenes",
        Some(&t),
        Some(
            json!({ "scenario": "[[asset]]\nname = \"fox\"\nfile = \"Fox.glb\"\n[[character]]\nname = \"a\"\nasset = \"fox\"\nposition = [nan, 0.0, 0.0]\n" })
                .to_string()
                .as_bytes(),
        ),
    );
    check(st, &v, 400, "INVALID_ARGUMENT", "scene.toml:7:");
    check(st, &v, 400, "INVALID_ARGUMENT", "finite");
    let (st, v) = s.http("GET", "/v1/scenes/sc_nope", Some(&t), None);
    check(st, &v, 404, "NOT_FOUND", "sc_nope");
    let (st, v) = s.http("GET", "/v2/whatever", Some(&t), None);
    check(st, &v, 404, "NOT_FOUND", "/v1/");
    let (st, v) = s.http(
        "POST",
        &format!("/v1/scenes/{scene}/commands"),
        Some(&t),
        Some(
            json!({ "commands": [{ "characterId": "0", "play": { "clip": "Fly" } }] })
                .to_string()
                .as_bytes(),
        ),
    );
    check(st, &v, 400, "INVALID_ARGUMENT", "no clip `Fly`");
    // Finite but absurd values are refused at acceptance, naming the field, instead of
    // dropping the character out of every stream at its tick.
    for (command, field) in [
        (
            json!({ "characterId": "0", "world": { "translation": { "x": 3e38, "y": 0.0, "z": 0.0 } } }),
            "world.translation",
        ),
        (
            json!({ "characterId": "0", "world": { "scale": { "x": 1e38, "y": 1.0, "z": 1.0 } } }),
            "world.scale",
        ),
        (
            json!({ "characterId": "0", "world": { "rotation": { "x": 1e38, "y": 1e38, "z": 0.0, "w": 0.0 } } }),
            "world.rotation",
        ),
    ] {
        let (st, v) = s.http(
            "POST",
            &format!("/v1/scenes/{scene}/commands"),
            Some(&t),
            Some(json!({ "commands": [command] }).to_string().as_bytes()),
        );
        check(st, &v, 400, "INVALID_ARGUMENT", field);
    }
    let cube = s.create_scene(
        &t,
        "[[asset]]\nname = \"cube\"\nfile = \"AnimatedMorphCube.glb\"\n[[character]]\nname = \"cube\"\nasset = \"cube\"\n",
    );
    let (st, v) = s.http(
        "POST",
        &format!("/v1/scenes/{cube}/commands"),
        Some(&t),
        Some(
            json!({ "commands": [{ "characterId": "0", "morphWeight": { "target": "0", "weight": 1e38 } }] })
                .to_string()
                .as_bytes(),
        ),
    );
    check(st, &v, 400, "INVALID_ARGUMENT", "morph_weight.weight");
    let (st, v) = s.http(
        "POST",
        &format!("/v1/scenes/{scene}/control"),
        Some(&t),
        Some(json!({ "step": 3 }).to_string().as_bytes()),
    );
    check(st, &v, 409, "FAILED_PRECONDITION", "paused");
    // A step whose work (ticks × characters) passes the per-call limit is refused at once,
    // naming the limit, instead of holding the scene for minutes.
    let herd = s.create_scene(&t, &crowd(100));
    s.post_ok(
        &format!("/v1/scenes/{herd}/control"),
        &t,
        json!({ "pause": true }),
    );
    let paused_at = s.state(&t, &herd)["tick"].clone();
    let (st, v) = s.http(
        "POST",
        &format!("/v1/scenes/{herd}/control"),
        Some(&t),
        Some(json!({ "step": 100000 }).to_string().as_bytes()),
    );
    check(st, &v, 400, "INVALID_ARGUMENT", "character-ticks");
    let (st, v) = s.http(
        "POST",
        &format!("/v1/scenes/{herd}/control"),
        Some(&t),
        Some(json!({ "seekTick": "100000" }).to_string().as_bytes()),
    );
    check(st, &v, 400, "INVALID_ARGUMENT", "character-ticks");
    assert_eq!(
        s.state(&t, &herd)["tick"],
        paused_at,
        "a refused step or seek computes nothing"
    );
    let big = json!({ "name": "x".repeat(70_000) }).to_string();
    let (st, v) = s.http("POST", "/v1/scenes", Some(&t), Some(big.as_bytes()));
    check(st, &v, 413, "OUT_OF_RANGE", "limit");
    // An encoding the server cannot read: 415 in the one JSON error shape.
    let (st, v) = s.http_with(
        "POST",
        "/v1/scenes",
        Some(&t),
        Some(b"{}"),
        &[("Content-Encoding", "br")],
    );
    check(st, &v, 415, "INVALID_ARGUMENT", "Content-Encoding");
    // A gzip bomb: 64 KiB of limit, ~40 KiB compressed that inflates to 40 MiB.
    let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::best());
    std::io::Write::write_all(&mut gz, &vec![b' '; 40 << 20]).unwrap();
    let bomb = gz.finish().unwrap();
    assert!(bomb.len() < 65536);
    let rss0 = s.rss_kib();
    let (st, v) = s.http_with(
        "POST",
        "/v1/scenes",
        Some(&t),
        Some(&bomb),
        &[("Content-Encoding", "gzip")],
    );
    check(st, &v, 413, "OUT_OF_RANGE", "limit");
    assert!(
        s.rss_kib() < rss0 + 30 * 1024,
        "the bomb was not inflated into memory"
    );
    // Uploads are validated.
    let (st, v) = s.http_with(
        "POST",
        "/v1/assets?name=broken.glb",
        Some(&t),
        Some(b"glTF\x02\x00\x00\x00\x10\x00\x00\x00"),
        &[("Content-Type", "application/octet-stream")],
    );
    check(st, &v, 400, "INVALID_ARGUMENT", "broken.glb");
    // Rate limit: 20/s with a burst of 40.
    let mut limited = None;
    for i in 0..400 {
        let (st, v) = s.http("GET", "/v1/scenes/sc_x", Some(&t), None);
        if st == 429 {
            limited = Some((i, v));
            break;
        }
    }
    let (i, v) = limited.expect("429 after the burst");
    assert!(i >= 10, "not before the burst ({i})");
    check(429, &v, 429, "RESOURCE_EXHAUSTED", "too many");
    std::thread::sleep(Duration::from_millis(2500));

    let rt = runtime();
    rt.block_on(async {
        // gRPC statuses.
        let mut c = ControlServiceClient::new(s.channel().await);
        let e = c.list_scenes(pb::ListScenesRequest {}).await.unwrap_err();
        assert_eq!(e.code(), tonic::Code::Unauthenticated, "{e}");
        let e = c
            .get_scene(bearer(
                pb::SceneRef {
                    scene_id: "sc_nope".into(),
                    tick: 0,
                },
                &t,
            ))
            .await
            .unwrap_err();
        assert_eq!(e.code(), tonic::Code::NotFound, "{e}");
        assert!(e.message().contains("sc_nope"));
        let e = c
            .send_commands(bearer(
                pb::CommandRequest {
                    scene_id: scene.clone(),
                    commands: vec![pb::Command {
                        character_id: 99,
                        layer: 0,
                        op: Some(pb::command::Op::Speed(1.0)),
                    }],
                    ..Default::default()
                },
                &t,
            ))
            .await
            .unwrap_err();
        assert_eq!(e.code(), tonic::Code::InvalidArgument, "{e}");
        assert!(e.message().contains("no character 99"), "{e}");
        let mut st = StreamServiceClient::new(s.channel().await);
        let e = st
            .subscribe(bearer(
                pb::SubscribeRequest {
                    scene_id: scene.clone(),
                    joints: vec!["x".repeat(70_000)],
                    ..Default::default()
                },
                &t,
            ))
            .await
            .unwrap_err();
        assert!(
            matches!(
                e.code(),
                tonic::Code::OutOfRange | tonic::Code::ResourceExhausted
            ),
            "{e}"
        );
        let e = st
            .subscribe(bearer(
                pb::SubscribeRequest {
                    scene_id: scene.clone(),
                    rate_divisor: 5,
                    ..Default::default()
                },
                &t,
            ))
            .await
            .unwrap_err();
        assert_eq!(e.code(), tonic::Code::InvalidArgument, "{e}");

        // WebSocket close codes.
        use futures_util::SinkExt;
        use tokio_tungstenite::tungstenite::Message;
        let mut ws = s.ws(&scene, &t, pb::SubscribeRequest::default()).await;
        ws_next(&mut ws).await.unwrap(); // ack
        ws.send(Message::Binary(vec![0u8; 4096].into()))
            .await
            .unwrap();
        let closed = loop {
            match ws_next(&mut ws).await {
                Ok(_) => continue,
                Err(c) => break c,
            }
        };
        assert_eq!(closed.map(|c| c.0), Some(1009), "oversized message");
        let mut ws = s.ws(&scene, &t, pb::SubscribeRequest::default()).await;
        ws_next(&mut ws).await.unwrap();
        let resync = prost::Message::encode_to_vec(&pb::ClientMessage {
            message: Some(pb::client_message::Message::Resync(pb::Resync {})),
        });
        for _ in 0..20 {
            if ws
                .send(Message::Binary(resync.clone().into()))
                .await
                .is_err()
            {
                break;
            }
        }
        let closed = loop {
            match ws_next(&mut ws).await {
                Ok(_) => continue,
                Err(c) => break c,
            }
        };
        assert_eq!(closed.map(|c| c.0), Some(1008), "message flood");
        let mut r = tokio_tungstenite::tungstenite::client::IntoClientRequest::into_client_request(
            format!("ws://{}/v1/scenes/{scene}/stream", s.http),
        )
        .unwrap();
        r.headers_mut()
            .insert("authorization", format!("Bearer {t}").parse().unwrap());
        let (mut ws, _) = tokio_tungstenite::connect_async(r).await.unwrap();
        ws.send(Message::Text("hello".into())).await.unwrap();
        assert_eq!(
            ws_next(&mut ws).await.unwrap_err().map(|c| c.0),
            Some(1002),
            "text instead of protobuf"
        );
        // Refused before the upgrade: no credentials, a foreign Origin.
        let url = format!("ws://{}/v1/scenes/{scene}/stream", s.http);
        let e = tokio_tungstenite::connect_async(url.clone())
            .await
            .unwrap_err();
        assert!(e.to_string().contains("401"), "{e}");
        let mut r = tokio_tungstenite::tungstenite::client::IntoClientRequest::into_client_request(
            url.clone(),
        )
        .unwrap();
        r.headers_mut()
            .insert("origin", "http://evil.example".parse().unwrap());
        r.headers_mut()
            .insert("authorization", format!("Bearer {t}").parse().unwrap());
        let e = tokio_tungstenite::connect_async(r).await.unwrap_err();
        assert!(e.to_string().contains("403"), "{e}");
        // A browser: ticket + allowed Origin, single use.
        let tk = tokio::task::block_in_place(|| {
            s.post_ok(&format!("/v1/scenes/{scene}/tickets"), &t, json!({}))
        });
        let ticket = tk["ticket"].as_str().unwrap().to_owned();
        let with_ticket = || {
            let mut r =
                tokio_tungstenite::tungstenite::client::IntoClientRequest::into_client_request(
                    format!("{url}?ticket={ticket}"),
                )
                .unwrap();
            r.headers_mut()
                .insert("origin", "http://localhost:5173".parse().unwrap());
            r
        };
        let (mut ws, _) = tokio_tungstenite::connect_async(with_ticket())
            .await
            .unwrap();
        let sub = prost::Message::encode_to_vec(&pb::ClientMessage {
            message: Some(pb::client_message::Message::Subscribe(
                pb::SubscribeRequest::default(),
            )),
        });
        ws.send(Message::Binary(sub.into())).await.unwrap();
        assert!(matches!(
            ws_next(&mut ws).await.unwrap().message,
            Some(pb::server_message::Message::Ack(_))
        ));
        let e = tokio_tungstenite::connect_async(with_ticket())
            .await
            .unwrap_err();
        assert!(e.to_string().contains("401"), "a ticket works once: {e}");
    });
}

/// The service names a reflection client of version `$v` (`v1`, `v1alpha`) lists.
macro_rules! list_services {
    ($v:ident, $channel:expr) => {{
        use tonic_reflection::pb::$v::server_reflection_client::ServerReflectionClient;
        use tonic_reflection::pb::$v::{
            ServerReflectionRequest, server_reflection_request::MessageRequest,
            server_reflection_response::MessageResponse,
        };
        let req = ServerReflectionRequest {
            host: String::new(),
            message_request: Some(MessageRequest::ListServices(String::new())),
        };
        let mut resp = ServerReflectionClient::new($channel)
            .server_reflection_info(futures_util::stream::iter(vec![req]))
            .await
            .unwrap()
            .into_inner();
        let m = resp.next().await.unwrap().unwrap();
        let Some(MessageResponse::ListServicesResponse(l)) = m.message_response else {
            panic!("{m:?}")
        };
        l.service
            .into_iter()
            .map(|s| s.name)
            .collect::<Vec<String>>()
    }};
}

#[test]
fn reflection_health_and_metrics_are_open() {
    let data = data_dir("discover");
    let mut s = Server::start(&data, &[]);
    let rt = runtime();
    rt.block_on(async {
        let names = list_services!(v1, s.channel().await);
        for want in [
            "rigstream.v1.ControlService",
            "rigstream.v1.StreamService",
            "grpc.health.v1.Health",
        ] {
            assert!(
                names.iter().any(|n| n == want),
                "{want} missing from {names:?}"
            );
        }
        // Reflection v1alpha answers too (older clients speak only it).
        let alpha = list_services!(v1alpha, s.channel().await);
        assert!(
            alpha.iter().any(|n| n == "rigstream.v1.ControlService"),
            "v1alpha lists the services: {alpha:?}"
        );
        let mut h = tonic_health::pb::health_client::HealthClient::new(s.channel().await);
        let st = h
            .check(tonic_health::pb::HealthCheckRequest {
                service: "rigstream.v1.ControlService".into(),
            })
            .await
            .unwrap()
            .into_inner();
        assert_eq!(
            st.status,
            tonic_health::pb::health_check_response::ServingStatus::Serving as i32
        );
        // A subscriber so that per-transport series exist.
        let mut ws = s
            .ws(&scene_of(&s), &s.admin, pb::SubscribeRequest::default())
            .await;
        let mut d = Decoders::default();
        while d.frames.len() < 5 {
            d.apply(&ws_next(&mut ws).await.unwrap());
        }
        let (st, v) = tokio::task::block_in_place(|| s.http("GET", "/metrics", None, None));
        assert_eq!(st, 200);
        let text = v.as_str().unwrap();
        for name in [
            "rigstream_tick_duration_seconds_bucket",
            "rigstream_characters 5",
            "rigstream_subscribers{transport=\"ws\"} 1",
            "rigstream_bytes_sent_total{transport=\"ws\"}",
            "rigstream_frames_dropped_total",
            "rigstream_resyncs_total",
            "rigstream_frames_sent_total",
            "rigstream_frames_built_total",
            "rigstream_evaluated_characters_total",
            "process_cpu_seconds_total",
            "process_resident_memory_bytes",
            "process_open_fds",
        ] {
            assert!(text.contains(name), "{name} missing from /metrics");
        }
        // The demo scene's own series: its tick histogram, characters and subscriber.
        let demo = scene_of(&s);
        for series in [
            "rigstream_scene_tick_duration_seconds_count",
            "rigstream_scene_characters",
            "rigstream_scene_subscribers",
        ] {
            let line = text
                .lines()
                .find(|l| l.starts_with(series) && l.contains(&format!("scene=\"{demo}\"")))
                .unwrap_or_else(|| panic!("{series} of scene {demo} missing from /metrics"));
            assert!(line.contains("tenant=\""), "{line}");
            if series == "rigstream_scene_characters" {
                assert!(line.ends_with(" 5"), "{line}");
            }
        }
        let (st, _) = tokio::task::block_in_place(|| s.http("GET", "/healthz", None, None));
        assert_eq!(st, 200);
        let (st, _) = tokio::task::block_in_place(|| s.http("GET", "/readyz", None, None));
        assert_eq!(st, 200);
        // Deleting a scene closes its streams with 4004.
        let t = s.admin.clone();
        let doomed = tokio::task::block_in_place(|| s.create_scene(&t, FOX));
        let mut ws2 = s.ws(&doomed, &t, pb::SubscribeRequest::default()).await;
        ws_next(&mut ws2).await.unwrap();
        tokio::task::block_in_place(|| {
            let (st, v) = s.http("DELETE", &format!("/v1/scenes/{doomed}"), Some(&t), None);
            assert_eq!(st, 200, "{v}");
        });
        let close = loop {
            match ws_next(&mut ws2).await {
                Ok(_) => continue,
                Err(c) => break c,
            }
        };
        assert_eq!(close.map(|c| c.0), Some(4004));
        let (_, v) = tokio::task::block_in_place(|| s.http("GET", "/metrics", None, None));
        assert!(
            !v.as_str().unwrap().contains(&format!("scene=\"{doomed}\"")),
            "a deleted scene's series are removed"
        );
        // SIGTERM: streams close with 1001 and a reason.
        std::process::Command::new("kill")
            .arg("-TERM")
            .arg(s.child.id().to_string())
            .status()
            .unwrap();
        let close = loop {
            match ws_next(&mut ws).await {
                Ok(_) => continue,
                Err(c) => break c,
            }
        };
        let (code, reason) = close.expect("a close frame");
        assert_eq!(code, 1001);
        assert!(reason.contains("shutting down"), "{reason}");
    });
    assert_eq!(s.child.wait().unwrap().code(), Some(0));
}

#[test]
fn bad_configuration_exits_64_with_a_message() {
    let data = data_dir("config");
    let run = |args: &[&str]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_rigstream"))
            .arg("serve")
            .arg("--data-dir")
            .arg(&data)
            .args(args)
            .output()
            .unwrap()
    };
    let o = run(&["--http", "nonsense"]);
    assert_eq!(o.status.code(), Some(64));
    assert!(String::from_utf8_lossy(&o.stderr).contains("http `nonsense`"));
    std::fs::write(data.join("c.toml"), "[limits]\nsubscriber_queue = 0\n").unwrap();
    let o = run(&["--config", data.join("c.toml").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(64));
    assert!(String::from_utf8_lossy(&o.stderr).contains("limits.subscriber_queue"));
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_rigstream"))
        .args(["serve", "--data-dir"])
        .arg(&data)
        .env("RIGSTREAM_GRPC", "also-nonsense")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(64));
    assert!(String::from_utf8_lossy(&o.stderr).contains("grpc `also-nonsense`"));
}

#[test]
fn tls_serves_https_and_grpc_with_the_configured_certificate() {
    let data = data_dir("tls");
    let ck = rcgen::generate_simple_self_signed(vec!["localhost".to_owned()]).unwrap();
    let (cert, key) = (data.join("cert.pem"), data.join("key.pem"));
    std::fs::write(&cert, ck.cert.pem()).unwrap();
    std::fs::write(&key, ck.signing_key.serialize_pem()).unwrap();
    let s = Server::start(
        &data,
        &[
            "--no-demo",
            "--tls-cert",
            cert.to_str().unwrap(),
            "--tls-key",
            key.to_str().unwrap(),
        ],
    );
    let rt = runtime();
    rt.block_on(async {
        use tokio::io::{AsyncReadExt, AsyncWriteExt};
        use tokio_rustls::rustls;
        let mut roots = rustls::RootCertStore::empty();
        roots.add(ck.cert.der().clone()).unwrap();
        #[allow(deprecated)]
        let provider = std::sync::Arc::new(rustls::crypto::ring::default_provider());
        let config = rustls::ClientConfig::builder_with_provider(provider)
            .with_safe_default_protocol_versions()
            .unwrap()
            .with_root_certificates(roots)
            .with_no_client_auth();
        let connector = tokio_rustls::TlsConnector::from(std::sync::Arc::new(config));
        let tcp = tokio::net::TcpStream::connect(&s.http).await.unwrap();
        let name = rustls::pki_types::ServerName::try_from("localhost").unwrap();
        let mut tls = connector.connect(name, tcp).await.unwrap();
        tls.write_all(b"GET /v1/scenes HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n")
            .await
            .unwrap();
        tls.write_all(format!("Authorization: Bearer {}\r\n\r\n", s.admin).as_bytes())
            .await
            .unwrap();
        let mut resp = Vec::new();
        let _ = tls.read_to_end(&mut resp).await;
        let text = String::from_utf8_lossy(&resp);
        assert!(text.starts_with("HTTP/1.1 200"), "{text}");
        assert!(
            text.ends_with(r#"{"scenes":[]}"#),
            "no scenes yet (responses write empty lists too): {text}"
        );
        // Plain HTTP on the TLS port gets no HTTP answer.
        let mut plain = tokio::net::TcpStream::connect(&s.http).await.unwrap();
        plain
            .write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
            .await
            .unwrap();
        let mut buf = Vec::new();
        let _ = tokio::time::timeout(Duration::from_secs(5), plain.read_to_end(&mut buf)).await;
        assert!(!String::from_utf8_lossy(&buf).starts_with("HTTP/1.1 200"));
        // gRPC over TLS.
        let tls = tonic::transport::ClientTlsConfig::new()
            .ca_certificate(tonic::transport::Certificate::from_pem(ck.cert.pem()))
            .domain_name("localhost");
        let channel = tonic::transport::Endpoint::from_shared(format!("https://{}", s.grpc))
            .unwrap()
            .tls_config(tls)
            .unwrap()
            .connect()
            .await
            .unwrap();
        let list = ControlServiceClient::new(channel)
            .list_scenes(bearer(pb::ListScenesRequest {}, &s.admin))
            .await
            .unwrap();
        assert!(list.into_inner().scenes.is_empty());
    });
    // A key without its certificate is a configuration error.
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_rigstream"))
        .args(["serve", "--tls-key"])
        .arg(&key)
        .arg("--data-dir")
        .arg(&data)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(64));
    assert!(String::from_utf8_lossy(&o.stderr).contains("tls_cert and tls_key go together"));
}

#[test]
fn per_tenant_quotas_refuse_with_429() {
    let data = data_dir("quota");
    std::fs::write(
        data.join("c.toml"),
        "[limits]\nscenes_per_tenant = 2\ncharacters_per_tenant = 3\nsubscribers_per_tenant = 1\nupload_bytes_per_tenant = 1000\n",
    )
    .unwrap();
    let cfg = data.join("c.toml");
    let s = Server::start(&data, &["--no-demo", "--config", cfg.to_str().unwrap()]);
    let t = s.admin.clone();
    let scene = s.create_scene(&t, FOX); // 2 characters
    let (st, v) = s.http(
        "POST",
        "/v1/scenes",
        Some(&t),
        Some(json!({ "scenario": FOX }).to_string().as_bytes()),
    );
    assert_eq!(st, 429, "2 + 2 characters pass the quota of 3: {v}");
    assert!(
        v["error"]["message"].as_str().unwrap().contains("quota"),
        "{v}"
    );
    s.create_scene(&t, "tick_rate = 60\n");
    let (st, v) = s.http("POST", "/v1/scenes", Some(&t), Some(b"{}"));
    assert_eq!(st, 429, "a third scene: {v}");
    let hash = s.state(&t, &scene)["characters"][0]["assetHash"]
        .as_str()
        .unwrap()
        .to_owned();
    s.post_ok(
        &format!("/v1/scenes/{scene}/characters"),
        &t,
        json!({ "assetHash": hash }),
    );
    let (st, v) = s.http(
        "POST",
        &format!("/v1/scenes/{scene}/characters"),
        Some(&t),
        Some(json!({ "assetHash": hash }).to_string().as_bytes()),
    );
    assert_eq!(st, 429, "a fourth character: {v}");
    // Replacing a scene's content counts against the quota too, and a refused scenario
    // leaves the scene as it was.
    let (st, v) = s.http(
        "POST",
        &format!("/v1/scenes/{scene}/scenario"),
        Some(&t),
        Some(json!({ "scenario": crowd(25) }).to_string().as_bytes()),
    );
    assert_eq!(st, 429, "a scenario of 25 characters on a quota of 3: {v}");
    assert!(
        v["error"]["message"].as_str().unwrap().contains("quota"),
        "{v}"
    );
    assert_eq!(
        s.state(&t, &scene)["characters"].as_array().unwrap().len(),
        3,
        "the scene keeps its characters"
    );
    let swap = s.http(
        "POST",
        &format!("/v1/scenes/{scene}/scenario"),
        Some(&t),
        Some(json!({ "scenario": crowd(3) }).to_string().as_bytes()),
    );
    assert_eq!(
        swap.0, 200,
        "3 characters for the scene's 3 fit: {}",
        swap.1
    );
    let bvh = std::fs::read(common::root().join("assets/cmu_02_01_walk.bvh")).unwrap();
    let (st, v) = s.http_with(
        "POST",
        "/v1/assets?name=walk.bvh",
        Some(&t),
        Some(&bvh),
        &[("Content-Type", "application/octet-stream")],
    );
    assert_eq!(st, 429, "upload bytes: {v}");
    let rt = runtime();
    rt.block_on(async {
        let mut first = s.ws(&scene, &t, pb::SubscribeRequest::default()).await;
        ws_next(&mut first).await.unwrap();
        let mut second = s.ws(&scene, &t, pb::SubscribeRequest::default()).await;
        let closed = ws_next(&mut second).await.unwrap_err();
        assert_eq!(closed.map(|c| c.0), Some(4429), "a second subscriber");
    });
}

#[test]
fn blend_space_commands_drive_the_gait() {
    let data = data_dir("space");
    let s = Server::start(&data, &["--no-demo"]);
    let t = s.admin.clone();
    let scenario = r#"
tick_rate = 60
[[asset]]
name = "fox"
file = "Fox.glb"
blend_spaces = [{ name = "gait", points = [{ clip = "Walk", at = [1.0] }, { clip = "Run", at = [3.0] }] }]
[[character]]
name = "fox"
asset = "fox"
clip = "Survey"
"#;
    let poses: Vec<serde_json::Value> = [1.0, 3.0]
        .iter()
        .map(|x| {
            let scene = s.create_scene(&t, scenario);
            s.pause(&t, &scene, true);
            let cmds = format!("/v1/scenes/{scene}/commands");
            s.post_ok(&cmds, &t, json!({ "commands": [{ "characterId": "0", "playSpace": { "space": "gait", "fadeInS": 0.1, "x": 1.0 } }] }));
            s.step(&t, &scene, 5);
            s.post_ok(&cmds, &t, json!({ "commands": [{ "characterId": "0", "setParam": { "x": x, "durationS": 0.2, "easing": "EASING_SINE_IN_OUT" } }] }));
            s.step(&t, &scene, 40);
            s.state(&t, &scene)["characters"][0]["local"].clone()
        })
        .collect();
    assert_ne!(poses[0], poses[1], "walking and running poses differ");
    let scene = s.get_ok("/v1/scenes", &t)["scenes"][0]["id"]
        .as_str()
        .unwrap()
        .to_owned();
    let (st, v) = s.http(
        "POST",
        &format!("/v1/scenes/{scene}/commands"),
        Some(&t),
        Some(
            json!({ "commands": [{ "characterId": "0", "playSpace": { "space": "trot" } }] })
                .to_string()
                .as_bytes(),
        ),
    );
    assert_eq!(st, 400);
    assert!(
        v["error"]["message"]
            .as_str()
            .unwrap()
            .contains("no blend space `trot`"),
        "{v}"
    );
}

#[test]
fn ragdoll_commands_over_the_wire_knock_a_walker_down_and_bring_it_back() {
    let data = data_dir("ragdoll");
    let s = Server::start(&data, &["--no-demo"]);
    let t = s.admin.clone();
    let scenario = r#"
tick_rate = 60
[[collider]]
kind = "ground"
[[asset]]
name = "accad"
file = "accad_male2_B3_walk.bvh"
unit_scale = 0.01
[[character]]
name = "hero"
asset = "accad"
clip = "accad_male2_B3_walk"
"#;
    let scene = s.create_scene(&t, scenario);
    s.pause(&t, &scene, true);
    let cmds = format!("/v1/scenes/{scene}/commands");
    let weight = |s: &Server| {
        s.state(&t, &scene)["characters"][0]["physicsWeight"]
            .as_f64()
            .unwrap_or(0.0)
    };
    // Names are checked when the request arrives (state-dependent refusals, such as pushing
    // a bone that still follows the animation, happen at the command's tick).
    let (st, v) = s.http(
        "POST",
        &cmds,
        Some(&t),
        Some(json!({ "commands": [{ "characterId": "0", "ragdoll": { "action": "ACTION_PARTIAL", "joint": "NoSuchBone" } }] }).to_string().as_bytes()),
    );
    assert_eq!(st, 400, "{v}");
    assert!(
        v["error"]["message"]
            .as_str()
            .unwrap()
            .contains("no joint `NoSuchBone`"),
        "{v}"
    );
    // Go limp and get shoved; the physics weight is 1 while down.
    s.post_ok(&cmds, &t, json!({ "commands": [
        { "characterId": "0", "ragdoll": { "action": "ACTION_RAGDOLL" } },
        { "characterId": "0", "ragdoll": { "action": "ACTION_IMPULSE", "joint": "Spine1", "impulse": { "x": 0.0, "y": 0.0, "z": -50.0 } } },
    ] }));
    let before = s.state(&t, &scene)["characters"][0]["local"].clone();
    s.step(&t, &scene, 90);
    assert_eq!(weight(&s), 1.0);
    assert_ne!(
        s.state(&t, &scene)["characters"][0]["local"],
        before,
        "the body moved"
    );
    // Blend back into the walk over half a second: the weight drops, then reaches 0.
    s.post_ok(&cmds, &t, json!({ "commands": [
        { "characterId": "0", "ragdoll": { "action": "ACTION_BLEND_BACK", "clip": "accad_male2_B3_walk", "durationS": 0.5 } },
    ] }));
    s.step(&t, &scene, 15);
    let mid = weight(&s);
    assert!(mid > 0.0 && mid < 1.0, "mid-blend weight {mid}");
    s.step(&t, &scene, 30);
    assert_eq!(weight(&s), 0.0);
}

#[test]
fn a_subscriber_to_a_paused_scene_gets_the_current_tick_at_once() {
    let data = data_dir("paused-join");
    let s = Server::start(&data, &["--no-demo"]);
    let t = s.admin.clone();
    let scene = s.create_scene(&t, FOX);
    s.pause(&t, &scene, true);
    let tick: u64 = s.step(&t, &scene, 5)["tick"]
        .as_str()
        .unwrap()
        .parse()
        .unwrap();
    let rt = runtime();
    rt.block_on(async {
        let req = pb::SubscribeRequest {
            scene_id: scene.clone(),
            profile: pb::Profile::Exact as i32,
            ..Default::default()
        };
        let mut ws = s.ws(&scene, &t, req).await;
        let mut d = Decoders::default();
        // Ack, CharacterAdded per character, then the paused tick's frame: no step needed.
        while d.last_tick.is_none() {
            let m = ws_next(&mut ws).await.unwrap();
            d.apply(&m);
        }
        assert_eq!(d.last_tick, Some(tick));
        assert_eq!(d.decoders.len(), 2, "both characters arrive");
        // The next step continues the same chains (deltas decode on the keyframe).
        tokio::task::block_in_place(|| s.step(&t, &scene, 1));
        while d.last_tick == Some(tick) {
            let m = ws_next(&mut ws).await.unwrap();
            d.apply(&m);
        }
        assert_eq!(d.last_tick, Some(tick + 1));
    });
}

#[test]
fn serve_prints_the_viewer_link_and_json_writes_default_fields() {
    let data = data_dir("first-hour");
    let s = Server::start(&data, &[]);
    let scene = scene_of(&s);
    let state = s.get_ok(&format!("/v1/scenes/{scene}/state"), &s.admin);
    let first = &state["characters"][0];
    assert_eq!(
        first["characterId"], "0",
        "character 0's id is written, not left out as proto3's default: {first}"
    );
    let listed = s.get_ok("/v1/scenes", &s.admin);
    assert_eq!(
        listed["scenes"][0]["paused"], false,
        "a false bool is written too"
    );
    // The human summary names the viewer at the real address, with the first start's token.
    let want = format!("http://{}/viewer/#token={}", s.http, s.admin);
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    while !s.stdout.lock().unwrap().contains(&want) {
        assert!(
            std::time::Instant::now() < deadline,
            "no viewer link {want} in {:?}",
            s.stdout.lock().unwrap()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    s.stop();
}

#[test]
fn the_example_scenarios_load_through_the_json_api_unchanged() {
    let data = data_dir("examples");
    let s = Server::start(&data, &["--no-demo"]);
    let dir = common::root().join("examples/scenarios");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    files.sort();
    assert!(files.len() >= 4, "{files:?}");
    for f in files {
        let text = std::fs::read_to_string(&f).unwrap();
        let (st, v) = s.http(
            "POST",
            "/v1/scenes",
            Some(&s.admin),
            Some(json!({ "scenario": text }).to_string().as_bytes()),
        );
        // Asset files resolve by file name in the store, ragdoll override files by file
        // name among the bundled ones: every example loads as it is.
        assert_eq!(st, 200, "{} loads on the server: {v}", f.display());
        let id = v["id"].as_str().unwrap();
        let state = s.state(&s.admin, id);
        assert!(
            !state["characters"].as_array().unwrap().is_empty(),
            "{}: {state}",
            f.display()
        );
    }
    // A ragdoll file the server does not bundle is refused, saying how to inline it.
    let text = std::fs::read_to_string(dir.join("ragdoll_hit.toml"))
        .unwrap()
        .replace("../ragdolls/accad.toml", "../ragdolls/mine.toml");
    let (st, v) = s.http(
        "POST",
        "/v1/scenes",
        Some(&s.admin),
        Some(json!({ "scenario": text }).to_string().as_bytes()),
    );
    assert_eq!(st, 400, "{v}");
    let m = v["error"]["message"].as_str().unwrap();
    assert!(m.contains("mine.toml") && m.contains("inline them"), "{m}");
    s.stop();
}

#[test]
fn serve_and_bench_find_their_bundled_assets_from_any_directory() {
    let elsewhere = data_dir("elsewhere");
    let bin = env!("CARGO_BIN_EXE_rigstream");
    let out = std::process::Command::new(bin)
        .args([
            "bench",
            "crowd",
            "--count",
            "4",
            "--seconds",
            "0.05",
            "--json",
        ])
        .current_dir(&elsewhere)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "bench crowd outside the repository: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    // A path that exists nowhere is named in the error with every place tried.
    let out = std::process::Command::new(bin)
        .args([
            "bench",
            "crowd",
            "--asset",
            "nowhere/Fox.glb",
            "--count",
            "4",
        ])
        .current_dir(&elsewhere)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("nowhere/Fox.glb") && err.contains("tried"),
        "{err}"
    );
    // `serve` without --assets-dir stores the bundled assets and makes the demo scene.
    let mut child = std::process::Command::new(bin)
        .args(["serve", "--http", "127.0.0.1:0", "--grpc", "127.0.0.1:0"])
        .arg("--data-dir")
        .arg(elsewhere.join("data"))
        .current_dir(&elsewhere)
        .env("RIGSTREAM_LOG", "warn")
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    std::io::BufRead::read_line(
        &mut std::io::BufReader::new(child.stdout.take().unwrap()),
        &mut line,
    )
    .unwrap();
    let v: serde_json::Value = serde_json::from_str(&line).unwrap();
    let token = v["admin_token"].as_str().unwrap().to_owned();
    let http = v["http"].as_str().unwrap();
    let mut s = std::net::TcpStream::connect(http).unwrap();
    std::io::Write::write_all(
        &mut s,
        format!("GET /v1/scenes HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {token}\r\nConnection: close\r\n\r\n").as_bytes(),
    )
    .unwrap();
    let mut resp = String::new();
    std::io::Read::read_to_string(&mut s, &mut resp).unwrap();
    let _ = child.kill();
    let _ = child.wait();
    assert!(
        resp.contains("\"name\":\"demo\""),
        "the demo scene from the bundled assets: {resp}"
    );
}
