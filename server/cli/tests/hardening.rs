//! Hostile clients against a real `rigstream serve` on 127.0.0.1:0: idle and slow
//! connections, too many connections from one address, endless request streams, tokenless
//! bodies, upload floods, malformed protobuf and a damaged store.
#![allow(clippy::too_many_lines, reason = "a test reads as one scenario")]

mod common;

use std::io::{Read, Write};
use std::net::TcpStream;
use std::path::Path;
use std::time::{Duration, Instant};

use common::{Server, data_dir};
use prost::bytes::{Buf, BufMut};
use rigstream_proto::v1 as pb;
use rigstream_proto::v1::control_service_client::ControlServiceClient;
use tonic::codegen::http::uri::PathAndQuery;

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

/// Writes `[limits]` `text` to a config file in `data` and returns the `--config` flags.
fn limits(data: &Path, text: &str) -> Vec<String> {
    let f = data.join("limits.toml");
    std::fs::write(&f, format!("[limits]\n{text}\n")).unwrap();
    vec![
        "--config".into(),
        f.display().to_string(),
        "--no-demo".into(),
    ]
}

fn start(data: &Path, config: &[String]) -> Server {
    let flags: Vec<&str> = config.iter().map(String::as_str).collect();
    Server::start(data, &flags)
}

/// Reads until the peer closes (or `limit` passes); returns the bytes read and when the
/// read ended.
fn read_until_closed(s: &mut TcpStream, limit: Duration) -> (Vec<u8>, Duration) {
    let t = Instant::now();
    s.set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    let mut got = Vec::new();
    let mut buf = [0u8; 4096];
    while t.elapsed() < limit {
        match s.read(&mut buf) {
            Ok(0) => return (got, t.elapsed()),
            Ok(n) => got.extend_from_slice(&buf[..n]),
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) => {}
            Err(_) => return (got, t.elapsed()),
        }
    }
    panic!("still open after {limit:?}");
}

/// A codec that sends and receives message bytes as they are, for requests no generated
/// client would send.
#[derive(Debug, Clone, Copy, Default)]
struct Raw;

impl tonic::codec::Codec for Raw {
    type Encode = Vec<u8>;
    type Decode = Vec<u8>;
    type Encoder = Raw;
    type Decoder = Raw;
    fn encoder(&mut self) -> Raw {
        Raw
    }
    fn decoder(&mut self) -> Raw {
        Raw
    }
}

impl tonic::codec::Encoder for Raw {
    type Item = Vec<u8>;
    type Error = tonic::Status;
    fn encode(
        &mut self,
        item: Vec<u8>,
        dst: &mut tonic::codec::EncodeBuf<'_>,
    ) -> Result<(), tonic::Status> {
        dst.put_slice(&item);
        Ok(())
    }
}

impl tonic::codec::Decoder for Raw {
    type Item = Vec<u8>;
    type Error = tonic::Status;
    fn decode(
        &mut self,
        src: &mut tonic::codec::DecodeBuf<'_>,
    ) -> Result<Option<Vec<u8>>, tonic::Status> {
        let n = src.remaining();
        Ok(Some(src.copy_to_bytes(n).to_vec()))
    }
}

async fn raw_grpc(
    channel: tonic::transport::Channel,
) -> tonic::client::Grpc<tonic::transport::Channel> {
    let mut g = tonic::client::Grpc::new(channel);
    g.ready().await.unwrap();
    g
}

#[test]
fn idle_and_slow_connections_close_and_one_address_is_capped() {
    let data = data_dir("hard-conns");
    let cfg = limits(
        &data,
        "header_read_timeout_s = 1\ngrpc_keepalive_interval_s = 1\ngrpc_keepalive_timeout_s = 1\n\
         grpc_idle_timeout_s = 3\nmax_connections_per_address = 6",
    );
    let s = start(&data, &cfg);

    // Six idle HTTP connections fill this address's cap; the seventh is refused with 503.
    let mut idle: Vec<TcpStream> = (0..6)
        .map(|_| TcpStream::connect(&s.http).unwrap())
        .collect();
    std::thread::sleep(Duration::from_millis(300));
    let mut seventh = TcpStream::connect(&s.http).unwrap();
    let (refused, _) = read_until_closed(&mut seventh, Duration::from_secs(5));
    let refused = String::from_utf8_lossy(&refused);
    assert!(refused.starts_with("HTTP/1.1 503"), "{refused:?}");
    assert!(refused.contains("connections"), "{refused:?}");
    // The idle ones are closed by the header-read timeout (1 s).
    for c in &mut idle {
        let (_, after) = read_until_closed(c, Duration::from_secs(5));
        assert!(
            after < Duration::from_secs(3),
            "idle HTTP closed after {after:?}"
        );
    }
    std::thread::sleep(Duration::from_millis(300));
    let (st, _) = s.http("GET", "/healthz", None, None);
    assert_eq!(st, 200, "the cap is released when connections close");

    // Slowloris: headers one byte at a time, 5 per second; closed within the timeout.
    let mut slow = TcpStream::connect(&s.http).unwrap();
    let t = Instant::now();
    slow.write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\n")
        .unwrap();
    let mut w = slow.try_clone().unwrap();
    std::thread::spawn(move || {
        for b in b"X-Slow: aaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaa" {
            if w.write_all(&[*b]).is_err() {
                return;
            }
            std::thread::sleep(Duration::from_millis(200));
        }
    });
    let (_, _) = read_until_closed(&mut slow, Duration::from_secs(6));
    let slow_closed = t.elapsed();
    assert!(
        slow_closed < Duration::from_secs(3),
        "slowloris closed after {slow_closed:?}"
    );

    // gRPC: a connection that sends nothing, and one that stops after the HTTP/2 preface
    // (it never answers the server's pings).
    let mut silent = TcpStream::connect(&s.grpc).unwrap();
    let (_, silent_closed) = read_until_closed(&mut silent, Duration::from_secs(10));
    assert!(
        silent_closed < Duration::from_secs(5),
        "silent gRPC closed after {silent_closed:?}"
    );
    let mut preface = TcpStream::connect(&s.grpc).unwrap();
    preface
        .write_all(b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n\x00\x00\x00\x04\x00\x00\x00\x00\x00")
        .unwrap();
    let (_, preface_closed) = read_until_closed(&mut preface, Duration::from_secs(10));
    assert!(
        preface_closed < Duration::from_secs(5),
        "gRPC after the preface closed after {preface_closed:?}"
    );
    eprintln!(
        "closed: slowloris {slow_closed:?}, silent gRPC {silent_closed:?}, gRPC after preface {preface_closed:?}"
    );

    // A client streaming endless messages on a unary call is reset.
    let rt = runtime();
    rt.block_on(async {
        let mut g = raw_grpc(s.channel().await).await;
        let endless = futures_util::stream::repeat(Vec::<u8>::new());
        let t = Instant::now();
        let r = tokio::time::timeout(
            Duration::from_secs(10),
            g.client_streaming(
                bearer(endless, &s.admin),
                PathAndQuery::from_static("/rigstream.v1.ControlService/ListScenes"),
                Raw,
            ),
        )
        .await
        .expect("reset within 10 s");
        let e = r.unwrap_err();
        assert_eq!(e.code(), tonic::Code::InvalidArgument, "{e:?}");
        assert!(e.message().contains("one request message"), "{e:?}");
        eprintln!("endless request stream reset after {:?}", t.elapsed());
        // A healthy client on the same server is served.
        let mut c = ControlServiceClient::new(s.channel().await);
        c.list_scenes(bearer(pb::ListScenesRequest {}, &s.admin))
            .await
            .unwrap();
    });
}

#[test]
fn a_tokenless_grpc_upload_is_refused_before_its_body_is_read() {
    let data = data_dir("hard-tokenless");
    let cfg = limits(&data, "");
    let s = start(&data, &cfg);
    let rt = runtime();
    rt.block_on(async {
        // Warm up the gRPC path, then take the idle figure.
        let mut c = ControlServiceClient::new(s.channel().await)
            .max_encoding_message_size(usize::MAX);
        c.list_scenes(bearer(pb::ListScenesRequest {}, &s.admin))
            .await
            .unwrap();
        tokio::time::sleep(Duration::from_millis(500)).await;
        let idle = s.rss_kib();
        let t = Instant::now();
        let mut calls = Vec::new();
        for i in 0..8 {
            let mut c = c.clone();
            calls.push(tokio::spawn(async move {
                c.upload_asset(pb::UploadAssetRequest {
                    name: format!("flood{i}.glb"),
                    format: String::new(),
                    data: vec![0x5a; 48 << 20],
                    unit_scale: 0.0,
                })
                .await
            }));
        }
        let mut peak = idle;
        for call in calls {
            while !call.is_finished() {
                peak = peak.max(s.rss_kib());
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
            let e = call.await.unwrap().unwrap_err();
            assert_eq!(e.code(), tonic::Code::Unauthenticated, "{e:?}");
        }
        let took = t.elapsed();
        let grew = peak.saturating_sub(idle);
        eprintln!(
            "8 tokenless 48 MiB uploads: refused in {took:?}, server RSS idle {idle} KiB, peak +{grew} KiB"
        );
        assert!(grew < 48 << 10, "the server buffered a body: +{grew} KiB");
    });
}

/// Sends an upload's head and the first `sent` bytes of a `len`-byte body; returns the
/// connection to finish or drop.
fn begin_upload(s: &Server, len: usize, sent: usize) -> TcpStream {
    let mut c = TcpStream::connect(&s.http).unwrap();
    let head = format!(
        "POST /v1/assets?name=big.glb HTTP/1.1\r\nHost: {}\r\nAuthorization: Bearer {}\r\n\
         Content-Type: application/octet-stream\r\nContent-Length: {len}\r\nConnection: close\r\n\r\n",
        s.http, s.admin
    );
    c.write_all(head.as_bytes()).unwrap();
    c.write_all(&vec![0x5a; sent]).unwrap();
    c
}

#[test]
fn uploads_past_the_bytes_in_flight_get_503_and_memory_comes_back() {
    let data = data_dir("hard-uploads");
    let cfg = limits(
        &data,
        "max_upload_bytes = 33554432\nupload_bytes_in_flight = 67108864\nbody_read_timeout_s = 30",
    );
    let s = start(&data, &cfg);
    let _ = s.http("GET", "/v1/scenes", Some(&s.admin), None);
    std::thread::sleep(Duration::from_millis(500));
    let idle = s.rss_kib();
    let len = 32 << 20;
    // Two uploads of the whole budget, held mid-body.
    let mut held = vec![
        begin_upload(&s, len, 1 << 20),
        begin_upload(&s, len, 1 << 20),
    ];
    std::thread::sleep(Duration::from_millis(500));
    let mut third = begin_upload(&s, len, 0);
    let (resp, _) = read_until_closed(&mut third, Duration::from_secs(5));
    let resp = String::from_utf8_lossy(&resp).to_ascii_lowercase();
    assert!(resp.starts_with("http/1.1 503"), "{resp}");
    assert!(resp.contains("retry-after:"), "{resp}");
    assert!(resp.contains("unavailable"), "{resp}");
    let rt = runtime();
    rt.block_on(async {
        let mut c =
            ControlServiceClient::new(s.channel().await).max_encoding_message_size(usize::MAX);
        let e = c
            .upload_asset(bearer(
                pb::UploadAssetRequest {
                    name: "big.glb".into(),
                    format: String::new(),
                    data: vec![0x5a; 16 << 20],
                    unit_scale: 0.0,
                },
                &s.admin,
            ))
            .await
            .unwrap_err();
        assert_eq!(e.code(), tonic::Code::Unavailable, "{e:?}");
    });
    // The held ones finish (and are refused as assets, not as too many).
    let mut peak = s.rss_kib();
    for c in &mut held {
        c.write_all(&vec![0x5a; len - (1 << 20)]).unwrap();
    }
    for c in &mut held {
        let (resp, _) = read_until_closed(c, Duration::from_secs(30));
        let resp = String::from_utf8_lossy(&resp);
        assert!(resp.starts_with("HTTP/1.1 400"), "{resp}");
        peak = peak.max(s.rss_kib());
    }
    // Several more full-size uploads, two at a time, then memory comes back.
    for _ in 0..3 {
        let mut pair = vec![begin_upload(&s, len, len), begin_upload(&s, len, len)];
        for c in &mut pair {
            let _ = read_until_closed(c, Duration::from_secs(30));
        }
        peak = peak.max(s.rss_kib());
    }
    let t = Instant::now();
    let mut now = s.rss_kib();
    while now > idle + (64 << 10) && t.elapsed() < Duration::from_secs(10) {
        std::thread::sleep(Duration::from_millis(200));
        now = s.rss_kib();
    }
    eprintln!(
        "uploads: RSS idle {idle} KiB, peak {peak} KiB, {now} KiB {:?} after the last",
        t.elapsed()
    );
    assert!(
        now <= idle + (64 << 10),
        "RSS {now} KiB stayed over idle {idle} + 64 MiB"
    );
}

#[test]
fn grpc_decode_errors_are_invalid_argument_and_a_caught_parser_panic_logs_one_line() {
    let data = data_dir("hard-minor");
    let cfg = limits(&data, "");
    let flags: Vec<&str> = cfg.iter().map(String::as_str).collect();
    let log = data.join("stderr.log");
    let s = Server::start_logged(&data, &flags, &[("RUST_BACKTRACE", "1")], &log);
    let rt = runtime();
    rt.block_on(async {
        let mut g = raw_grpc(s.channel().await).await;
        // Field 1 of SceneRef is a string; a varint there does not decode.
        let e = g
            .unary(
                bearer(vec![0x08, 0x01], &s.admin),
                PathAndQuery::from_static("/rigstream.v1.ControlService/GetScene"),
                Raw,
            )
            .await
            .unwrap_err();
        assert_eq!(e.code(), tonic::Code::InvalidArgument, "{e:?}");
        let mut g = raw_grpc(s.channel().await).await;
        let e = g
            .server_streaming(
                bearer(vec![0xff, 0xff, 0xff], &s.admin),
                PathAndQuery::from_static("/rigstream.v1.StreamService/Subscribe"),
                Raw,
            )
            .await
            .unwrap_err();
        assert_eq!(e.code(), tonic::Code::InvalidArgument, "{e:?}");
    });
    // An animation channel aimed at node 1e9 makes the gltf crate panic (caught).
    let doc = serde_json::json!({
        "asset": {"version": "2.0"},
        "buffers": [{"uri": "data:application/octet-stream;base64,AAAAAAAAgD8=", "byteLength": 8}],
        "bufferViews": [{"buffer": 0, "byteLength": 8}],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 2, "type": "SCALAR", "min": [0], "max": [1]}
        ],
        "nodes": [{}],
        "animations": [{"channels": [{"sampler": 0, "target": {"node": 1_000_000_000u64, "path": "weights"}}],
                        "samplers": [{"input": 0, "output": 0}]}],
    });
    let before = std::fs::read_to_string(&log)
        .unwrap_or_default()
        .lines()
        .count();
    let (st, v) = s.http_with(
        "POST",
        "/v1/assets?name=panic.gltf",
        Some(&s.admin),
        Some(doc.to_string().as_bytes()),
        &[("Content-Type", "application/octet-stream")],
    );
    assert_eq!(st, 400, "{v}");
    std::thread::sleep(Duration::from_millis(300));
    let text = std::fs::read_to_string(&log).unwrap_or_default();
    let new: Vec<&str> = text.lines().skip(before).collect();
    assert!(
        !text.contains("stack backtrace"),
        "a caught panic printed a backtrace:\n{}",
        new.join("\n")
    );
    assert!(
        new.len() <= 1,
        "a caught panic printed {} lines:\n{}",
        new.len(),
        new.join("\n")
    );
}

/// Runs `rigstream serve` on `data` expecting it to refuse to start; (exit code, stderr).
fn serve_refuses(data: &Path, extra: &[&str]) -> (Option<i32>, String) {
    let log = data.join("refused.log");
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_rigstream"))
        .arg("serve")
        .args([
            "--http",
            "127.0.0.1:0",
            "--grpc",
            "127.0.0.1:0",
            "--no-demo",
        ])
        .arg("--data-dir")
        .arg(data)
        .arg("--assets-dir")
        .arg(common::root().join("assets"))
        .args(extra)
        .env("RIGSTREAM_LOG", "warn")
        .stdout(std::process::Stdio::null())
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn()
        .unwrap();
    let t = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if t.elapsed() > Duration::from_secs(60) {
            let _ = child.kill();
            let _ = child.wait();
            panic!("the server started on a damaged store");
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    (status.code(), std::fs::read_to_string(&log).unwrap())
}

/// A data directory initialised by one start with a scene in it, stopped cleanly; returns
/// the admin token.
fn initialised(name: &str) -> (std::path::PathBuf, String) {
    let data = data_dir(name);
    let s = Server::start(&data, &["--no-demo"]);
    let scene = s.create_scene(&s.admin, "tick_rate = 60\n");
    s.pause(&s.admin, &scene, true);
    let admin = s.admin.clone();
    assert_eq!(s.stop(), Some(0));
    (data, admin)
}

#[test]
fn an_empty_or_missing_database_in_an_initialised_data_dir_is_refused_and_the_token_kept() {
    let (data, admin) = initialised("hard-empty-db");
    let db = data.join("rigstream.db");
    std::fs::write(&db, b"").unwrap();
    let (code, err) = serve_refuses(&data, &[]);
    assert_ne!(code, Some(0));
    assert!(
        err.contains("rigstream.db") && err.contains("empty"),
        "{err}"
    );
    std::fs::remove_file(&db).unwrap();
    let (_, err) = serve_refuses(&data, &[]);
    assert!(
        err.contains("rigstream.db") && err.contains("missing"),
        "{err}"
    );
    let token = std::fs::read_to_string(data.join("admin-token")).unwrap();
    assert_eq!(token.trim(), admin, "the admin token file was overwritten");
}

/// Overwrites `page` (4096-byte pages, from 0) of the database with garbage.
fn corrupt_page(db: &Path, page: u64) {
    use std::io::{Seek, SeekFrom};
    let mut f = std::fs::OpenOptions::new().write(true).open(db).unwrap();
    f.seek(SeekFrom::Start(page * 4096)).unwrap();
    f.write_all(&[0xa5; 4096]).unwrap();
}

#[test]
fn corrupted_pages_mid_file_or_at_the_tail_fail_the_start_check() {
    let (data, _) = initialised("hard-corrupt-mid");
    let db = data.join("rigstream.db");
    let pages = std::fs::metadata(&db).unwrap().len() / 4096;
    assert!(pages >= 4, "{pages} pages");
    corrupt_page(&db, pages / 2);
    let (code, err) = serve_refuses(&data, &[]);
    assert_ne!(code, Some(0));
    assert!(err.contains("damaged"), "{err}");

    let (data, _) = initialised("hard-corrupt-tail");
    let db = data.join("rigstream.db");
    let pages = std::fs::metadata(&db).unwrap().len() / 4096;
    corrupt_page(&db, pages - 1);
    let (_, err) = serve_refuses(&data, &["--integrity-check"]);
    assert!(
        err.contains("damaged") && err.contains("integrity_check"),
        "{err}"
    );
}

#[test]
fn a_read_only_database_is_not_ready_and_refuses_writes_with_a_clear_error() {
    use std::os::unix::fs::PermissionsExt;
    let (data, admin) = initialised("hard-read-only");
    let db = data.join("rigstream.db");
    std::fs::set_permissions(&db, std::fs::Permissions::from_mode(0o444)).unwrap();
    let s = Server::start(&data, &["--no-demo"]);
    let (st, v) = s.http("GET", "/readyz", None, None);
    assert_eq!(st, 503, "{v}");
    assert!(v.as_str().unwrap().contains("read-only"), "{v}");
    let scenes = s.get_ok("/v1/scenes", &admin);
    assert_eq!(
        scenes["scenes"].as_array().unwrap().len(),
        1,
        "reads still work"
    );
    let (st, v) = s.http(
        "POST",
        "/v1/scenes",
        Some(&admin),
        Some(br#"{"name": "x", "scenario": "tick_rate = 60\n"}"#),
    );
    assert_eq!(st, 503, "{v}");
    assert!(
        v["error"]["message"]
            .as_str()
            .unwrap()
            .contains("read-only"),
        "{v}"
    );
    let id = scenes["scenes"][0]["id"].as_str().unwrap();
    let (st, v) = s.http(
        "POST",
        &format!("/v1/scenes/{id}/control"),
        Some(&admin),
        Some(br#"{"step": 1}"#),
    );
    assert_eq!(st, 503, "{v}");
    drop(s);
    std::fs::set_permissions(&db, std::fs::Permissions::from_mode(0o644)).unwrap();
}
