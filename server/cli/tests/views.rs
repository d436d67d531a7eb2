//! Viewer budgets over a real WebSocket and gRPC's `Watch` (`docs/viewer-budgets.md`): views
//! that break a limit get `ViewRejected` naming the field, too-fast updates are refused
//! without closing, and frames keep coming with the last valid view.

mod common;

use common::{Server, data_dir, ws_next};
use futures_util::{SinkExt, StreamExt};
use prost::Message;
use rigstream_proto::v1 as pb;
use rigstream_proto::v1::stream_service_client::StreamServiceClient;
use tokio_tungstenite::tungstenite;

const FOXES: &str = r#"
tick_rate = 60
[[asset]]
name = "fox"
file = "Fox.glb"
scale = 0.01
[[character]]
name = "a"
asset = "fox"
clip = "Walk"
position = [0.0, 0.0, -5.0]
"#;

fn view(vfov_rad: f32, height: u32, budget: u32, x: f32) -> pb::View {
    pb::View {
        camera: Some(pb::ViewCamera {
            position: Some(pb::Vec3 { x, y: 1.0, z: 0.0 }),
            orientation: None,
            vfov_rad,
            viewport_height_px: height,
            viewport_width_px: 0,
        }),
        budget_bytes_per_s: budget,
    }
}

async fn send(ws: &mut common::Ws, v: pb::View) {
    let m = pb::ClientMessage {
        message: Some(pb::client_message::Message::View(v)),
    };
    ws.send(tungstenite::Message::Binary(m.encode_to_vec().into()))
        .await
        .unwrap();
}

/// The next `ViewRejected`, counting the frames that came before it.
async fn next_rejection(ws: &mut common::Ws) -> (pb::ViewRejected, usize) {
    let mut frames = 0;
    loop {
        match ws_next(ws).await.expect("the stream goes on").message {
            Some(pb::server_message::Message::ViewRejected(r)) => return (r, frames),
            Some(pb::server_message::Message::Frame(_)) => frames += 1,
            _ => {}
        }
    }
}

#[test]
fn bad_views_are_rejected_naming_the_field_and_frames_keep_coming() {
    let data = data_dir("views-bad");
    let s = Server::start(&data, &["--no-demo"]);
    let t = s.admin.clone();
    let scene = s.create_scene(&t, FOXES);
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let req = pb::SubscribeRequest {
            scene_id: scene.clone(),
            view: Some(view(1.0, 1080, 100_000, f32::NAN)),
            ..Default::default()
        };
        // A bad first view refuses the subscription, naming the field.
        let mut refused = s.ws(&scene, &t, req.clone()).await;
        let closed = loop {
            match ws_next(&mut refused).await {
                Ok(_) => continue,
                Err(c) => break c,
            }
        };
        let (code, reason) = closed.expect("a close frame");
        assert_eq!(code, 4400, "{reason}");
        assert!(reason.contains("view.camera.position.x"), "{reason}");

        let good = pb::SubscribeRequest {
            view: Some(view(1.0, 1080, 100_000, 0.0)),
            ..req
        };
        let mut ws = s.ws(&scene, &t, good).await;
        let cases = [
            (view(1.0, 1080, 100_000, f32::NAN), "camera.position.x"),
            (view(0.0, 1080, 100_000, 0.0), "camera.vfov_rad"),
            (view(1.0, 0, 100_000, 0.0), "camera.viewport_height_px"),
            (view(1.0, 1080, 1_000, 0.0), "budget_bytes_per_s"),
        ];
        for (v, field) in cases {
            tokio::time::sleep(std::time::Duration::from_millis(150)).await;
            send(&mut ws, v).await;
            let (r, _) = next_rejection(&mut ws).await;
            assert_eq!(r.field, field, "{}", r.reason);
            assert!(r.reason.starts_with(field), "{}", r.reason);
        }
        // Faster than the limit: after the burst, an update is refused with a wait.
        for _ in 0..8 {
            send(&mut ws, view(1.0, 1080, 100_000, 0.0)).await;
        }
        let (r, _) = next_rejection(&mut ws).await;
        assert_eq!(r.field, "");
        assert!(r.retry_after_ms > 0, "{}", r.reason);
        // The stream goes on with the last valid view: frames with the Fox in them.
        let mut with_fox = 0;
        for _ in 0..120 {
            if let Some(pb::server_message::Message::Frame(f)) =
                ws_next(&mut ws).await.expect("frames").message
            {
                with_fox += usize::from(!f.characters.is_empty());
            }
        }
        assert!(with_fox > 10, "{with_fox} frames with the Fox");
    });
}

fn watch_message(m: pb::watch_request::Message) -> pb::WatchRequest {
    pb::WatchRequest { message: Some(m) }
}

/// The next message of a `Watch` stream.
async fn grpc_next(stream: &mut tonic::Streaming<pb::ServerMessage>) -> pb::ServerMessage {
    tokio::time::timeout(std::time::Duration::from_secs(10), stream.next())
        .await
        .expect("a message within 10 s")
        .expect("the stream goes on")
        .expect("no error status")
}

#[test]
fn a_grpc_watch_streams_frames_rejects_a_bad_view_naming_the_field_and_goes_on() {
    let data = data_dir("views-watch");
    let s = Server::start(&data, &["--no-demo"]);
    let t = s.admin.clone();
    let scene = s.create_scene(&t, FOXES);
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        // The client's half of the bidirectional call: `subscribe` with a view first, then
        // whatever the test sends.
        let (tx, rx) = tokio::sync::mpsc::channel::<pb::WatchRequest>(8);
        let outgoing =
            futures_util::stream::unfold(
                rx,
                |mut rx| async move { rx.recv().await.map(|m| (m, rx)) },
            );
        let subscribe = pb::SubscribeRequest {
            scene_id: scene.clone(),
            view: Some(view(1.0, 1080, 100_000, 0.0)),
            ..Default::default()
        };
        tx.send(watch_message(pb::watch_request::Message::Subscribe(
            subscribe,
        )))
        .await
        .unwrap();
        let mut r = tonic::Request::new(outgoing);
        r.metadata_mut()
            .insert("authorization", format!("Bearer {t}").parse().unwrap());
        let mut stream = StreamServiceClient::new(s.channel().await)
            .watch(r)
            .await
            .expect("the watch is accepted")
            .into_inner();
        match grpc_next(&mut stream).await.message {
            Some(pb::server_message::Message::Ack(a)) => assert_eq!(a.scene_id, scene),
            other => panic!("the first message is the ack, not {other:?}"),
        }
        // Frames with the Fox, which the camera 5 m behind it sees.
        let mut with_fox = 0;
        while with_fox < 10 {
            if let Some(pb::server_message::Message::Frame(f)) =
                grpc_next(&mut stream).await.message
            {
                with_fox += usize::from(!f.characters.is_empty());
            }
        }
        // A NaN camera: refused naming the field, the stream open.
        tx.send(watch_message(pb::watch_request::Message::View(view(
            1.0,
            1080,
            100_000,
            f32::NAN,
        ))))
        .await
        .unwrap();
        let rejected = loop {
            if let Some(pb::server_message::Message::ViewRejected(r)) =
                grpc_next(&mut stream).await.message
            {
                break r;
            }
        };
        assert_eq!(rejected.field, "camera.position.x", "{}", rejected.reason);
        assert!(
            rejected.reason.starts_with("camera.position.x"),
            "{}",
            rejected.reason
        );
        // The stream goes on with the last valid view: frames with the Fox in them.
        let mut with_fox = 0;
        for _ in 0..120 {
            if let Some(pb::server_message::Message::Frame(f)) =
                grpc_next(&mut stream).await.message
            {
                with_fox += usize::from(!f.characters.is_empty());
            }
        }
        assert!(
            with_fox > 10,
            "{with_fox} frames with the Fox after the bad view"
        );
        drop(tx);
    });
}
