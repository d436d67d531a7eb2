//! Shared review of a take on a real server over real sockets: markers with notes are
//! stored with the take, listed, announced to the review room and survive a restart; in the
//! room, a control token drives the playhead and its moves reach the other reviewers, a view
//! token cannot drive, a request while someone drives goes to the driver, driving is handed
//! over explicitly, a bad playhead is refused by field, and a leaving driver frees the wheel.
//! The time a move takes to reach another reviewer is printed (not asserted: a figure).

#![allow(clippy::too_many_lines, reason = "a test reads as one scenario")]

mod common;

use std::time::{Duration, Instant};

use common::{Server, data_dir};
use futures_util::{SinkExt, StreamExt};
use serde_json::{Value, json};
use tokio_tungstenite::tungstenite;

type Ws =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

async fn join(s: &Server, hash: &str, token: &str) -> (Ws, Value) {
    let mut r = tungstenite::client::IntoClientRequest::into_client_request(format!(
        "ws://{}/v1/reviews/{hash}/ws",
        s.http
    ))
    .unwrap();
    r.headers_mut()
        .insert("authorization", format!("Bearer {token}").parse().unwrap());
    let (mut ws, _) = tokio_tungstenite::connect_async_with_config(r, None, true)
        .await
        .unwrap();
    let hello = next(&mut ws).await;
    (ws, hello["joined"].clone())
}

async fn next(ws: &mut Ws) -> Value {
    loop {
        match tokio::time::timeout(Duration::from_secs(10), ws.next()).await {
            Ok(Some(Ok(tungstenite::Message::Text(t)))) => {
                return serde_json::from_str(&t).unwrap();
            }
            Ok(Some(Ok(_))) => {}
            other => panic!("no review message: {other:?}"),
        }
    }
}

async fn send(ws: &mut Ws, v: Value) {
    ws.send(tungstenite::Message::Text(v.to_string().into()))
        .await
        .unwrap();
}

fn take_hash(s: &Server, token: &str) -> String {
    let v = s.get_ok("/v1/assets", token);
    v["assets"]
        .as_array()
        .unwrap()
        .iter()
        .find(|a| a["name"] == "cmu_02_01_walk.bvh")
        .unwrap()["hash"]
        .as_str()
        .unwrap()
        .to_owned()
}

#[test]
fn markers_are_stored_with_the_take_and_survive_a_restart() {
    let data = data_dir("review-markers");
    let s = Server::start(&data, &["--no-demo"]);
    let t = s.admin.clone();
    let hash = take_hash(&s, &t);
    let path = format!("/v1/assets/{hash}/markers");
    let a = s.post_ok(&path, &t, json!({"tS": 1.25, "note": "left heel pops"}));
    s.post_ok(&path, &t, json!({"tS": 0.5, "note": "start of the stride"}));
    let (code, v) = s.http(
        "POST",
        &path,
        Some(&t),
        Some(json!({"tS": -1}).to_string().as_bytes()),
    );
    assert_eq!(code, 400, "{v}");
    assert!(v.to_string().contains("tS = -1"), "{v}");
    let (code, _) = s.http(
        "POST",
        &format!("/v1/assets/{}/markers", "0".repeat(64)),
        Some(&t),
        Some(b"{\"tS\": 1}"),
    );
    assert_eq!(code, 404);
    let listed = s.get_ok(&path, &t);
    let times: Vec<f64> = listed["markers"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m["tS"].as_f64().unwrap())
        .collect();
    assert_eq!(times, vec![0.5, 1.25], "by time");
    assert_eq!(s.stop(), Some(0));
    let s = Server::start(&data, &["--no-demo"]);
    let after = s.get_ok(&path, &t);
    assert_eq!(
        after["markers"], listed["markers"],
        "the markers survive a restart"
    );
    let id = a["id"].as_i64().unwrap();
    s.http("DELETE", &format!("{path}/{id}"), Some(&t), None);
    assert_eq!(s.get_ok(&path, &t)["markers"].as_array().unwrap().len(), 1);
    let (code, _) = s.http("DELETE", &format!("{path}/{id}"), Some(&t), None);
    assert_eq!(code, 404);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn one_reviewer_drives_the_playhead_and_the_others_follow() {
    let s = Server::start(&data_dir("review-room"), &["--no-demo"]);
    let op = s.admin.clone();
    let tenant = s.post_ok("/v1/tenants", &op, json!({"name": "review"}))["id"]
        .as_str()
        .unwrap()
        .to_owned();
    let token = |scope: &str| {
        s.post_ok(
            &format!("/v1/tenants/{tenant}/tokens"),
            &op,
            json!({"scopes": [format!("SCOPE_{scope}")]}),
        )["secret"]
            .as_str()
            .unwrap()
            .to_owned()
    };
    let (lead, second, viewer) = (token("CONTROL"), token("CONTROL"), token("VIEW"));
    let hash = take_hash(&s, &lead);
    let (mut a, ja) = join(&s, &hash, &lead).await;
    let (mut b, jb) = join(&s, &hash, &viewer).await;
    let (mut c, jc) = join(&s, &hash, &second).await;
    assert!(ja["driver"].is_null() && jb["playhead"].is_null());
    let (ida, idc) = (ja["you"].as_u64().unwrap(), jc["you"].as_u64().unwrap());
    // A view token cannot drive; a control token takes the free wheel and every member hears.
    send(&mut b, json!({"drive": true})).await;
    assert!(
        next(&mut b).await["refused"]
            .as_str()
            .unwrap()
            .contains("control token")
    );
    send(&mut a, json!({"drive": true})).await;
    for ws in [&mut a, &mut b, &mut c] {
        assert_eq!(next(ws).await["driver"], ida);
    }
    // Moves reach the others; the time each takes is measured.
    let mut lag_ms = Vec::new();
    for k in 0..50 {
        let sent = Instant::now();
        send(&mut a, json!({"playhead": {"tS": 0.1 * f64::from(k), "speed": 1.0, "playing": true, "loop": [0.5, 2.0]}})).await;
        let m = next(&mut b).await;
        lag_ms.push(sent.elapsed().as_secs_f64() * 1e3);
        assert_eq!(m["playhead"]["by"], ida);
        assert!((m["playhead"]["tS"].as_f64().unwrap() - 0.1 * f64::from(k)).abs() < 1e-9);
        assert_eq!(m["playhead"]["loop"], json!([0.5, 2.0]));
        assert_eq!(next(&mut c).await["playhead"]["tS"], m["playhead"]["tS"]);
    }
    lag_ms.sort_by(f64::total_cmp);
    eprintln!(
        "playhead moves reaching another reviewer on loopback: p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms over {}",
        lag_ms[25],
        lag_ms[49],
        lag_ms[49],
        lag_ms.len()
    );
    // A bad move is refused by field; a follower cannot move the playhead.
    send(
        &mut a,
        json!({"playhead": {"tS": 1.0, "speed": f64::MAX, "playing": true}}),
    )
    .await;
    assert!(
        next(&mut a).await["refused"]
            .as_str()
            .unwrap()
            .contains("playhead.speed")
    );
    send(
        &mut c,
        json!({"playhead": {"tS": 1.0, "speed": 1.0, "playing": false}}),
    )
    .await;
    assert!(
        next(&mut c).await["refused"]
            .as_str()
            .unwrap()
            .contains("only the driver")
    );
    // C asks: A hears the request, C is told who drives; A hands over explicitly.
    send(&mut c, json!({"drive": true})).await;
    assert_eq!(next(&mut a).await["driveRequested"], idc);
    assert!(
        next(&mut c).await["refused"]
            .as_str()
            .unwrap()
            .contains("asked to hand over")
    );
    send(&mut a, json!({"handOver": idc})).await;
    for ws in [&mut a, &mut b, &mut c] {
        assert_eq!(next(ws).await["driver"], idc);
    }
    // A marker added through the API reaches the room.
    s.post_ok(
        &format!("/v1/assets/{hash}/markers"),
        &lead,
        json!({"tS": 2.0, "note": "seam"}),
    );
    assert_eq!(next(&mut b).await["marker"]["note"], "seam");
    // A review ticket opens the room and nothing else: the scene route still wants a scene.
    let ticket = s.post_ok(&format!("/v1/reviews/{hash}/tickets"), &viewer, json!({}))["ticket"]
        .as_str()
        .unwrap()
        .to_owned();
    let url = format!(
        "ws://{}/v1/scenes/review:{hash}/stream?ticket={ticket}",
        s.http
    );
    match tokio_tungstenite::connect_async(url).await {
        Err(tungstenite::Error::Http(r)) => assert_eq!(r.status().as_u16(), 404),
        other => panic!(
            "a review ticket opened a scene socket: {:?}",
            other.map(|_| ())
        ),
    }
    // A new reviewer joins with the playhead and the markers as they are.
    let (_d, jd) = join(&s, &hash, &viewer).await;
    assert_eq!(jd["driver"], idc);
    assert!((jd["playhead"]["tS"].as_f64().unwrap() - 4.9).abs() < 1e-9);
    assert_eq!(jd["markers"][0]["note"], "seam");
    // The driver leaves: the wheel is free.
    c.close(None).await.unwrap();
    assert!(next(&mut a).await["driver"].is_null());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_driver_that_goes_quiet_is_dropped_and_frees_the_wheel() {
    let data = data_dir("review-idle");
    let cfg = data.join("rigstream.toml");
    std::fs::write(&cfg, "[limits]\nreview_idle_s = 1\n").unwrap();
    let s = Server::start(&data, &["--no-demo", "--config", cfg.to_str().unwrap()]);
    let t = s.admin.clone();
    let hash = take_hash(&s, &t);
    let (mut a, ja) = join(&s, &hash, &t).await;
    let (mut b, _) = join(&s, &hash, &t).await;
    send(&mut a, json!({"drive": true})).await;
    assert_eq!(next(&mut b).await["driver"], ja["you"]);
    // A stops reading (so it answers no ping) and sends nothing; B listens on (its pongs go
    // out as it reads). Within a few seconds A is dropped and B hears the wheel is free.
    let started = Instant::now();
    let freed = loop {
        let m = next(&mut b).await;
        if m.get("driver").is_some_and(Value::is_null) {
            break started.elapsed();
        }
    };
    eprintln!(
        "a quiet driver was dropped after {:.2} s (review_idle_s = 1)",
        freed.as_secs_f64()
    );
    assert!(freed < Duration::from_secs(5));
    drop(a);
}
