//! Subscriptions end to end on a real `rigstream serve`: requests the server cannot serve are
//! refused with the reason (gRPC `INVALID_ARGUMENT`, WebSocket close 4400) while a healthy
//! subscriber streams on, and subscribers with equal requests get one shared frame per tick
//! (the `frames_built` metric) with equal bytes over both transports.

mod common;

use common::{Server, data_dir, ws_next};
use futures_util::StreamExt;
use rigstream_proto::v1 as pb;
use rigstream_proto::v1::stream_service_client::StreamServiceClient;

const FOXES: &str = r#"
tick_rate = 60
[[asset]]
name = "fox"
file = "Fox.glb"
[[character]]
name = "a"
asset = "fox"
clip = "Walk"
[[character]]
name = "b"
asset = "fox"
clip = "Run"
position = [3.0, 0.0, 0.0]
"#;

fn bearer<T>(msg: T, token: &str) -> tonic::Request<T> {
    let mut r = tonic::Request::new(msg);
    r.metadata_mut()
        .insert("authorization", format!("Bearer {token}").parse().unwrap());
    r
}

/// The requests the server cannot serve, each with a word its refusal must name.
fn bad_requests(scene: &str) -> Vec<(pb::SubscribeRequest, &'static str)> {
    let base = pb::SubscribeRequest {
        scene_id: scene.into(),
        ..Default::default()
    };
    vec![
        (
            pb::SubscribeRequest {
                profile: 99,
                ..base.clone()
            },
            "profile 99",
        ),
        (
            pb::SubscribeRequest {
                rate_divisor: 7,
                ..base.clone()
            },
            "rate_divisor",
        ),
        (
            pb::SubscribeRequest {
                joints: vec!["no_such_joint".into()],
                ..base
            },
            "no_such_joint",
        ),
    ]
}

#[test]
fn bad_subscriptions_are_refused_with_the_reason_and_others_stream_on() {
    let data = data_dir("subscribe-bad");
    let s = Server::start(&data, &["--no-demo"]);
    let t = s.admin.clone();
    let scene = s.create_scene(&t, FOXES);
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let healthy = pb::SubscribeRequest {
            scene_id: scene.clone(),
            ..Default::default()
        };
        let mut good = s.ws(&scene, &t, healthy).await;
        ws_next(&mut good)
            .await
            .expect("the healthy subscriber's ack");
        let mut client = StreamServiceClient::new(s.channel().await);
        for (req, needle) in bad_requests(&scene) {
            let e = client
                .subscribe(bearer(req.clone(), &t))
                .await
                .expect_err(needle);
            assert_eq!(e.code(), tonic::Code::InvalidArgument, "{e}");
            assert!(e.message().contains(needle), "{e}");
            let mut ws = s.ws(&scene, &t, req).await;
            let closed = loop {
                match ws_next(&mut ws).await {
                    Ok(_) => continue,
                    Err(c) => break c,
                }
            };
            let (code, reason) = closed.expect("a close frame");
            assert_eq!(code, 4400, "{reason}");
            assert!(reason.contains(needle), "`{reason}` should name `{needle}`");
        }
        // The healthy subscriber kept streaming through all of it.
        let mut frames = 0;
        while frames < 5 {
            let m = ws_next(&mut good).await.expect("frames keep coming");
            if let Some(pb::server_message::Message::Frame(f)) = m.message {
                assert_eq!(f.characters.len(), 2);
                frames += 1;
            }
        }
    });
}

#[test]
fn equal_subscribers_get_one_shared_frame_over_both_transports() {
    let data = data_dir("subscribe-shared");
    std::fs::write(data.join("c.toml"), "[limits]\nsubscriber_queue = 64\n").unwrap();
    let cfg = data.join("c.toml");
    let s = Server::start(&data, &["--no-demo", "--config", cfg.to_str().unwrap()]);
    let t = s.admin.clone();
    let scene = s.create_scene(&t, FOXES);
    s.pause(&t, &scene, true);
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let req = pb::SubscribeRequest {
            scene_id: scene.clone(),
            ..Default::default()
        };
        let mut ws = s.ws(&scene, &t, req.clone()).await;
        let mut grpc = StreamServiceClient::new(s.channel().await)
            .subscribe(bearer(req, &t))
            .await
            .unwrap()
            .into_inner();
        ws_next(&mut ws).await.unwrap();
        grpc.next().await.unwrap().unwrap();
        // Joining a paused scene sends each its keyframes at once (its own frame).
        let (mut ws_frames, mut grpc_frames) = (Vec::new(), Vec::new());
        while ws_frames.is_empty() {
            if let Some(pb::server_message::Message::Frame(f)) =
                ws_next(&mut ws).await.unwrap().message
            {
                ws_frames.push(f);
            }
        }
        while grpc_frames.is_empty() {
            if let Some(pb::server_message::Message::Frame(f)) =
                grpc.next().await.unwrap().unwrap().message
            {
                grpc_frames.push(f);
            }
        }
        let built_before = tokio::task::block_in_place(|| s.metric("rigstream_frames_built_total"));
        let steps = 10;
        tokio::task::block_in_place(|| s.step(&t, &scene, steps));
        while ws_frames.len() < 1 + steps as usize {
            if let Some(pb::server_message::Message::Frame(f)) =
                ws_next(&mut ws).await.unwrap().message
            {
                ws_frames.push(f);
            }
        }
        while grpc_frames.len() < 1 + steps as usize {
            if let Some(pb::server_message::Message::Frame(f)) =
                grpc.next().await.unwrap().unwrap().message
            {
                grpc_frames.push(f);
            }
        }
        for (w, g) in ws_frames.iter().zip(&grpc_frames).skip(1) {
            assert_eq!(w.tick, g.tick);
            assert_eq!(
                w.characters, g.characters,
                "tick {}: the same frame",
                w.tick
            );
            assert_eq!(
                w.server_time_unix_ns, g.server_time_unix_ns,
                "one build, one time"
            );
        }
        let built = tokio::task::block_in_place(|| s.metric("rigstream_frames_built_total"));
        assert_eq!(
            built - built_before,
            f64::from(steps),
            "one build per tick for both"
        );
    });
}
