//! A real `rigstream serve` process on 127.0.0.1:0 with its own data directory, and small
//! clients for its three doors: HTTP/JSON (raw HTTP/1.1), gRPC (tonic) and WebSocket
//! (tokio-tungstenite).

#![allow(dead_code)]

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use futures_util::{SinkExt, StreamExt};
use prost::Message;
use rigstream_proto::v1 as pb;
use serde_json::Value;
use tokio_tungstenite::tungstenite;

/// The repository root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// A fresh data directory.
pub fn data_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("rigstream-it-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A running server.
pub struct Server {
    pub child: Child,
    pub http: String,
    pub grpc: String,
    pub admin: String,
    pub data: PathBuf,
    /// What the server printed after its JSON listening line.
    pub stdout: std::sync::Arc<std::sync::Mutex<String>>,
}

impl Server {
    /// Starts `rigstream serve` on `data` with extra flags; waits for its listening line.
    pub fn start(data: &Path, extra: &[&str]) -> Server {
        Self::start_with_env(data, extra, &[])
    }

    /// [`Server::start`] with extra environment variables.
    pub fn start_with_env(data: &Path, extra: &[&str], env: &[(&str, &str)]) -> Server {
        Self::spawn(data, extra, env, Stdio::inherit())
    }

    /// [`Server::start_with_env`] with the server's stderr (its log) written to `log`.
    pub fn start_logged(data: &Path, extra: &[&str], env: &[(&str, &str)], log: &Path) -> Server {
        let f = std::fs::File::create(log).unwrap();
        Self::spawn(data, extra, env, Stdio::from(f))
    }

    fn spawn(data: &Path, extra: &[&str], env: &[(&str, &str)], stderr: Stdio) -> Server {
        Self::spawn_role("serve", data, extra, env, stderr)
    }

    /// Starts `rigstream <role>` (`serve`, `sim`, `edge`) on `data` with extra flags; waits
    /// for its listening line. The admin token is read from `data/admin-token`.
    pub fn spawn_role(
        role: &str,
        data: &Path,
        extra: &[&str],
        env: &[(&str, &str)],
        stderr: Stdio,
    ) -> Server {
        Self::spawn_wrapped(&[], role, data, extra, env, stderr)
    }

    /// [`Server::spawn_role`] run through `wrapper` (e.g. `ip netns exec NAME`).
    pub fn spawn_wrapped(
        wrapper: &[&str],
        role: &str,
        data: &Path,
        extra: &[&str],
        env: &[(&str, &str)],
        stderr: Stdio,
    ) -> Server {
        let bin = env!("CARGO_BIN_EXE_rigstream");
        let mut cmd = match wrapper.split_first() {
            Some((first, rest)) => {
                let mut c = Command::new(first);
                c.args(rest).arg(bin);
                c
            }
            None => Command::new(bin),
        };
        // The default log filter first, so the caller's variables win.
        cmd.env("RIGSTREAM_LOG", "warn");
        let mut child = cmd
            .envs(env.iter().copied())
            .arg(role)
            .args(["--http", "127.0.0.1:0", "--grpc", "127.0.0.1:0"])
            .arg("--data-dir")
            .arg(data)
            .arg("--assets-dir")
            .arg(root().join("assets"))
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(stderr)
            .spawn()
            .expect("start rigstream serve");
        let mut out = BufReader::new(child.stdout.take().unwrap());
        let mut line = String::new();
        out.read_line(&mut line).unwrap();
        let v: Value = serde_json::from_str(&line).unwrap_or_else(|e| panic!("{e}: {line:?}"));
        assert_eq!(v["event"], "listening");
        // Keep draining stdout so the server never blocks on it; the lines after the JSON
        // one (the human summary) stay readable.
        let stdout = std::sync::Arc::new(std::sync::Mutex::new(String::new()));
        let kept = stdout.clone();
        std::thread::spawn(move || {
            let mut line = String::new();
            while out.read_line(&mut line).is_ok_and(|n| n > 0) {
                kept.lock().unwrap().push_str(&line);
                line.clear();
            }
        });
        let admin = std::fs::read_to_string(data.join("admin-token"))
            .unwrap()
            .trim()
            .to_owned();
        Server {
            child,
            http: v["http"].as_str().unwrap().to_owned(),
            grpc: v["grpc"].as_str().unwrap().to_owned(),
            admin,
            data: data.to_owned(),
            stdout,
        }
    }

    /// `kill -9`.
    pub fn kill9(mut self) {
        self.child.kill().unwrap();
        self.child.wait().unwrap();
    }

    /// SIGTERM and wait; returns the exit code.
    pub fn stop(mut self) -> Option<i32> {
        let _ = Command::new("kill")
            .arg("-TERM")
            .arg(self.child.id().to_string())
            .status();
        self.child.wait().unwrap().code()
    }

    /// Resident memory of the server process, KiB.
    pub fn rss_kib(&self) -> u64 {
        let s = std::fs::read_to_string(format!("/proc/{}/status", self.child.id())).unwrap();
        s.lines()
            .find(|l| l.starts_with("VmRSS:"))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|n| n.parse().ok())
            .unwrap()
    }

    /// One HTTP request; (status, body as JSON or as a string value).
    pub fn http(
        &self,
        method: &str,
        path: &str,
        token: Option<&str>,
        body: Option<&[u8]>,
    ) -> (u16, Value) {
        self.http_with(method, path, token, body, &[])
    }

    /// One HTTP request with extra headers.
    pub fn http_with(
        &self,
        method: &str,
        path: &str,
        token: Option<&str>,
        body: Option<&[u8]>,
        headers: &[(&str, &str)],
    ) -> (u16, Value) {
        let (status, bytes) = self.http_raw(method, path, token, body, headers);
        let v = serde_json::from_slice(&bytes)
            .unwrap_or_else(|_| Value::String(String::from_utf8_lossy(&bytes).into_owned()));
        (status, v)
    }

    /// One HTTP request; (status, raw body).
    pub fn http_raw(
        &self,
        method: &str,
        path: &str,
        token: Option<&str>,
        body: Option<&[u8]>,
        headers: &[(&str, &str)],
    ) -> (u16, Vec<u8>) {
        let mut s = TcpStream::connect(&self.http).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
        let body = body.unwrap_or(b"");
        let mut req = format!(
            "{method} {path} HTTP/1.1\r\nHost: {}\r\nConnection: close\r\nContent-Length: {}\r\n",
            self.http,
            body.len()
        );
        if let Some(t) = token {
            req.push_str(&format!("Authorization: Bearer {t}\r\n"));
        }
        if !body.is_empty()
            && !headers
                .iter()
                .any(|(k, _)| k.eq_ignore_ascii_case("content-type"))
        {
            req.push_str("Content-Type: application/json\r\n");
        }
        for (k, v) in headers {
            req.push_str(&format!("{k}: {v}\r\n"));
        }
        req.push_str("\r\n");
        s.write_all(req.as_bytes()).unwrap();
        // The server may answer (e.g. 413) before reading the whole body.
        let _ = s.write_all(body);
        let mut resp = Vec::new();
        let _ = s.read_to_end(&mut resp);
        let text_end = resp
            .windows(4)
            .position(|w| w == b"\r\n\r\n")
            .expect("HTTP head");
        let head = String::from_utf8_lossy(&resp[..text_end]).into_owned();
        let status: u16 = head.split_whitespace().nth(1).unwrap().parse().unwrap();
        let mut payload = resp[text_end + 4..].to_vec();
        if head
            .to_ascii_lowercase()
            .contains("transfer-encoding: chunked")
        {
            payload = dechunk(&payload);
        }
        (status, payload)
    }

    /// POST JSON and expect 200.
    pub fn post_ok(&self, path: &str, token: &str, body: Value) -> Value {
        let (s, v) = self.http("POST", path, Some(token), Some(body.to_string().as_bytes()));
        assert_eq!(s, 200, "POST {path}: {v}");
        v
    }

    /// GET and expect 200.
    pub fn get_ok(&self, path: &str, token: &str) -> Value {
        let (s, v) = self.http("GET", path, Some(token), None);
        assert_eq!(s, 200, "GET {path}: {v}");
        v
    }

    /// A scene from scenario text; returns its id.
    pub fn create_scene(&self, token: &str, scenario: &str) -> String {
        let v = self.post_ok(
            "/v1/scenes",
            token,
            serde_json::json!({ "name": "test", "scenario": scenario }),
        );
        v["id"].as_str().unwrap().to_owned()
    }

    /// Pause (true) or resume a scene.
    pub fn pause(&self, token: &str, scene: &str, pause: bool) -> Value {
        self.post_ok(
            &format!("/v1/scenes/{scene}/control"),
            token,
            serde_json::json!({ "pause": pause }),
        )
    }

    /// Step a paused scene.
    pub fn step(&self, token: &str, scene: &str, n: u32) -> Value {
        self.post_ok(
            &format!("/v1/scenes/{scene}/control"),
            token,
            serde_json::json!({ "step": n }),
        )
    }

    /// The scene's state.
    pub fn state(&self, token: &str, scene: &str) -> Value {
        self.get_ok(&format!("/v1/scenes/{scene}/state"), token)
    }

    /// A metric's value (summed over labels) from /metrics.
    pub fn metric(&self, name: &str) -> f64 {
        let (_, v) = self.http("GET", "/metrics", None, None);
        let text = v.as_str().unwrap().to_owned();
        text.lines()
            .filter(|l| !l.starts_with('#'))
            .filter(|l| l.split(['{', ' ']).next() == Some(name))
            .filter_map(|l| l.rsplit(' ').next()?.parse::<f64>().ok())
            .sum()
    }

    /// A tonic channel to the gRPC port.
    pub async fn channel(&self) -> tonic::transport::Channel {
        tonic::transport::Endpoint::from_shared(format!("http://{}", self.grpc))
            .unwrap()
            .connect()
            .await
            .unwrap()
    }

    /// Opens a WebSocket to a scene's stream and sends `subscribe`.
    pub async fn ws(&self, scene: &str, token: &str, req: pb::SubscribeRequest) -> Ws {
        let mut r = tungstenite::client::IntoClientRequest::into_client_request(format!(
            "ws://{}/v1/scenes/{scene}/stream",
            self.http
        ))
        .unwrap();
        r.headers_mut()
            .insert("authorization", format!("Bearer {token}").parse().unwrap());
        let (mut ws, _) = tokio_tungstenite::connect_async(r).await.unwrap();
        let m = pb::ClientMessage {
            message: Some(pb::client_message::Message::Subscribe(req)),
        };
        ws.send(tungstenite::Message::Binary(m.encode_to_vec().into()))
            .await
            .unwrap();
        ws
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn dechunk(mut b: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    while let Some(i) = b.windows(2).position(|w| w == b"\r\n") {
        let n =
            usize::from_str_radix(std::str::from_utf8(&b[..i]).unwrap().trim(), 16).unwrap_or(0);
        if n == 0 {
            break;
        }
        out.extend_from_slice(&b[i + 2..i + 2 + n]);
        b = &b[i + 2 + n + 2..];
    }
    out
}

/// A WebSocket client.
pub type Ws =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// The next server message of a WebSocket (None when it closed), with the close frame.
pub async fn ws_next(ws: &mut Ws) -> Result<pb::ServerMessage, Option<(u16, String)>> {
    loop {
        match tokio::time::timeout(Duration::from_secs(20), ws.next()).await {
            Err(_) => panic!("no WebSocket message within 20 s"),
            Ok(None) => return Err(None),
            Ok(Some(Err(_))) => return Err(None),
            Ok(Some(Ok(tungstenite::Message::Binary(b)))) => {
                return Ok(pb::ServerMessage::decode(b.as_ref()).unwrap());
            }
            Ok(Some(Ok(tungstenite::Message::Close(c)))) => {
                return Err(c.map(|c| (u16::from(c.code), c.reason.to_string())));
            }
            Ok(Some(Ok(_))) => {}
        }
    }
}

/// Decodes a subscription's messages into poses per character, keeping the latest.
#[derive(Default)]
pub struct Decoders {
    pub decoders: std::collections::BTreeMap<u64, (rigstream_codec::Decoder, Vec<u32>)>,
    pub last_tick: Option<u64>,
    pub frames: Vec<u64>,
    pub skipped: u64,
}

impl Decoders {
    /// Applies one server message.
    pub fn apply(&mut self, m: &pb::ServerMessage) {
        use pb::server_message::Message as M;
        match m.message.as_ref().unwrap() {
            M::Ack(_) => {}
            M::CharacterAdded(a) => {
                let sk = a.skeleton.as_ref().unwrap();
                let mut r = rigstream_codec::bytes::ByteReader::new(&sk.codec_layout);
                let layout = rigstream_codec::Layout::read(&mut r).unwrap();
                self.decoders.insert(
                    a.character_id,
                    (
                        rigstream_codec::Decoder::new(std::sync::Arc::new(layout)),
                        a.coded_joints.clone(),
                    ),
                );
            }
            M::Frame(f) => {
                for c in &f.characters {
                    let (d, _) = self
                        .decoders
                        .get_mut(&c.character_id)
                        .expect("added before its frames");
                    d.decode(f.tick, &c.payload).unwrap();
                }
                for r in &f.removed_characters {
                    self.decoders.remove(r);
                }
                self.skipped += f.skipped_ticks;
                self.last_tick = Some(f.tick);
                self.frames.push(f.tick);
            }
            M::Close(c) => panic!("closed: {c:?}"),
            M::ViewRejected(v) => panic!("view rejected: {v:?}"),
        }
    }

    /// The decoded local pose of a character.
    pub fn pose(&self, id: u64) -> rigstream_codec::DecodedPose {
        let (d, _) = &self.decoders[&id];
        let mut p = rigstream_codec::DecodedPose::new(d.layout());
        d.pose(&mut p).unwrap();
        p
    }
}
