//! Server-rendered frames over real sockets: `GET /v1/scenes/{id}/frame.png`, the gRPC
//! RenderService, the WebSocket frame stream, bad requests, and a server with no GPU at all
//! that still starts and answers 503 naming why.
#![allow(clippy::too_many_lines, reason = "a test reads as one scenario")]

mod common;

use common::{Server, data_dir};
use futures_util::StreamExt;
use prost::Message as _;
use rigstream_proto::v1 as pb;
use rigstream_proto::v1::render_service_client::RenderServiceClient;
use rigstream_render::Image;
use tokio_tungstenite::tungstenite;

const MAN: &str = r#"
tick_rate = 60
[[asset]]
name = "man"
file = "CesiumMan.glb"
[[character]]
name = "man"
asset = "man"
clip = "0"
"#;

fn lit_pixels(img: &Image, bg: [u8; 3], tol: i32) -> usize {
    img.rgba
        .chunks_exact(4)
        .filter(|p| (0..3).any(|i| (p[i] as i32 - bg[i] as i32).abs() > tol))
        .count()
}

#[test]
fn frames_over_http_grpc_and_a_websocket_stream() {
    let data = data_dir("render");
    let s = Server::start(&data, &["--no-demo"]);
    let t = s.admin.clone();
    let scene = s.create_scene(&t, MAN);
    s.pause(&t, &scene, true);
    let stepped: u64 = s.step(&t, &scene, 30)["tick"]
        .as_str()
        .unwrap()
        .parse()
        .unwrap();
    // PNG over HTTP, lit.
    let (code, png) = s.http_raw(
        "GET",
        &format!("/v1/scenes/{scene}/frame.png?width=160&height=120"),
        Some(&t),
        None,
        &[],
    );
    assert_eq!(code, 200, "{}", String::from_utf8_lossy(&png));
    let img = Image::from_png(&png).unwrap();
    assert_eq!((img.width, img.height), (160, 120));
    let bg = img.pixel(0, 0);
    let lit = lit_pixels(&img, [bg[0], bg[1], bg[2]], 8);
    assert!(lit > 800, "the walker covers only {lit} pixels");
    std::fs::create_dir_all(common::root().join("target/render-artifacts")).unwrap();
    std::fs::write(
        common::root().join("target/render-artifacts/service_frame.png"),
        &png,
    )
    .unwrap();
    // Flat: white on black.
    let (code, png) = s.http_raw(
        "GET",
        &format!("/v1/scenes/{scene}/frame.png?width=160&height=120&shading=flat"),
        Some(&t),
        None,
        &[],
    );
    assert_eq!(code, 200);
    let flat = Image::from_png(&png).unwrap();
    let white = flat
        .rgba
        .chunks_exact(4)
        .filter(|p| p[0] > 250 && p[1] > 250 && p[2] > 250)
        .count();
    assert!(
        (white as i64 - lit as i64).abs() < lit as i64 / 5,
        "flat silhouette {white} vs lit {lit}"
    );
    // Bad requests are 400 with the reason; no token is 401.
    for (q, needle) in [
        ("width=99999", "width"),
        ("shading=neon", "shading"),
        ("camera=1,2", "camera"),
        ("characters=abc", "characters"),
        ("bogus=1", "bogus"),
    ] {
        let (code, v) = s.http(
            "GET",
            &format!("/v1/scenes/{scene}/frame.png?{q}"),
            Some(&t),
            None,
        );
        assert_eq!(code, 400, "{q}: {v}");
        assert!(v.to_string().contains(needle), "{q}: {v}");
    }
    let (code, _) = s.http("GET", &format!("/v1/scenes/{scene}/frame.png"), None, None);
    assert_eq!(code, 401);
    // A scenario camera path is the default camera.
    let pan = s.create_scene(
        &t,
        &format!(
            "{MAN}\n[[camera]]\nt = 0.0\nposition = [0.5, 1.2, 3.0]\ntarget = [0.0, 0.9, 0.0]\nfov_deg = 40.0\n"
        ),
    );
    s.pause(&t, &pan, true);
    let (code, state) = s.http("GET", &format!("/v1/scenes/{pan}/state"), Some(&t), None);
    assert_eq!(code, 200);
    assert_eq!(state["scenarioCamera"]["fovYDeg"], 40.0, "{state}");
    let q = "width=96&height=96";
    let (_, by_path) = s.http_raw(
        "GET",
        &format!("/v1/scenes/{pan}/frame.png?{q}"),
        Some(&t),
        None,
        &[],
    );
    let (_, explicit) = s.http_raw(
        "GET",
        &format!("/v1/scenes/{pan}/frame.png?{q}&camera=0.5,1.2,3.0:0.0,0.9,0.0:40"),
        Some(&t),
        None,
        &[],
    );
    assert_eq!(
        by_path, explicit,
        "no camera in the request: the scenario's path"
    );
    let (code, v) = s.http(
        "GET",
        &format!("/v1/scenes/{scene}/frame.png?characters=999"),
        Some(&t),
        None,
    );
    assert_eq!(code, 404, "{v}");
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        // gRPC, JPEG, toon, DQS, an explicit camera.
        let mut client =
            RenderServiceClient::new(s.channel().await).max_decoding_message_size(64 << 20);
        let mut req = tonic::Request::new(pb::RenderRequest {
            scene_id: scene.clone(),
            width: 96,
            height: 96,
            format: pb::ImageFormat::Jpeg as i32,
            shading: pb::Shading::Toon as i32,
            skinning: pb::Skinning::DualQuaternion as i32,
            camera: Some(pb::Camera {
                position: Some(pb::Vec3 {
                    x: 0.0,
                    y: 1.0,
                    z: 4.0,
                }),
                target: Some(pb::Vec3 {
                    x: 0.0,
                    y: 0.8,
                    z: 0.0,
                }),
                fov_y_deg: 40.0,
            }),
            ..Default::default()
        });
        req.metadata_mut()
            .insert("authorization", format!("Bearer {t}").parse().unwrap());
        let r = client.render_frame(req).await.unwrap().into_inner();
        assert_eq!((r.width, r.height, r.tick), (96, 96, stepped));
        assert!(r.image.starts_with(&[0xff, 0xd8]), "a JPEG");
        assert!(!r.adapter.is_empty());
        // The WebSocket frame stream, on a running scene: ticks advance.
        tokio::task::block_in_place(|| s.pause(&t, &scene, false));
        let mut r = tungstenite::client::IntoClientRequest::into_client_request(format!(
            "ws://{}/v1/scenes/{scene}/frames?fps=8&width=64&height=64",
            s.http
        ))
        .unwrap();
        r.headers_mut()
            .insert("authorization", format!("Bearer {t}").parse().unwrap());
        let (mut ws, _) = tokio_tungstenite::connect_async(r).await.unwrap();
        let mut ticks = Vec::new();
        while ticks.len() < 3 {
            match tokio::time::timeout(std::time::Duration::from_secs(20), ws.next()).await {
                Ok(Some(Ok(tungstenite::Message::Binary(b)))) => {
                    let f = pb::RenderResponse::decode(b.as_ref()).unwrap();
                    assert!(f.image.starts_with(&[0xff, 0xd8]));
                    assert_eq!((f.width, f.height), (64, 64));
                    ticks.push(f.tick);
                }
                Ok(Some(Ok(_))) => {}
                other => panic!("frame stream ended: {other:?}"),
            }
        }
        assert!(
            ticks.windows(2).all(|w| w[1] > w[0]),
            "ticks must advance: {ticks:?}"
        );
    });
}

#[test]
fn with_no_gpu_the_server_starts_and_render_answers_503() {
    let data = data_dir("render-nogpu");
    // A Vulkan loader with no driver at all: a machine without a GPU.
    let s = Server::start_with_env(
        &data,
        &["--no-demo"],
        &[
            ("RIGSTREAM_GPU_BACKEND", "vulkan"),
            ("VK_ICD_FILENAMES", "/nonexistent.json"),
            ("VK_DRIVER_FILES", "/nonexistent.json"),
        ],
    );
    let t = s.admin.clone();
    let (code, _) = s.http("GET", "/readyz", None, None);
    assert_eq!(code, 200);
    let scene = s.create_scene(&t, MAN);
    let (code, v) = s.http(
        "GET",
        &format!("/v1/scenes/{scene}/frame.png"),
        Some(&t),
        None,
    );
    assert_eq!(code, 503, "{v}");
    assert!(v.to_string().contains("no GPU"), "{v}");
    // Everything else still works.
    let (code, _) = s.http("GET", &format!("/v1/scenes/{scene}/state"), Some(&t), None);
    assert_eq!(code, 200);
}
