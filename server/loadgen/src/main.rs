//! `rigstream-loadgen`: load tests of a rigstream server on loopback.
//!
//! It creates a scene with N characters (a seeded Fox crowd, or a scenario file), opens M
//! subscribers over WebSocket or gRPC with interest sets of K characters, runs for a bounded
//! time and measures per-frame latency (the frame's `server_time_unix_ns` → decoded here),
//! frames and bytes per second, skipped ticks and resyncs, errors, and the server's tick
//! duration and CPU. A stated fraction of subscribers is fully decoded; the rest are checked
//! by tick sequence and payload size, so the load tool is not the bottleneck. Before the
//! subscribers connect it measures the same scene idle (the baseline of the same run).
//!
//! ```text
//! rigstream-loadgen --serve target/release/rigstream --characters 1000 --subscribers 100 \
//!     --seconds 10 --out load.json --plot load.svg
//! rigstream-loadgen --serve target/release/rigstream --sweep 1000,2000,5000,10000 \
//!     --subscribers 100 --seconds 8 --out sweep.json --plot sweep.svg
//! ```

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use clap::Parser;
use futures_util::{SinkExt, StreamExt};
use hdrhistogram::Histogram;
use prost::Message;
use rigstream_proto::v1 as pb;
use serde::Serialize;
use tokio::io::AsyncBufReadExt;

/// Load-test a rigstream server.
#[derive(Debug, Parser, Clone)]
#[command(name = "rigstream-loadgen", version, about)]
struct Args {
    /// Start this `rigstream` binary (`serve`, ports 0, a temporary data dir) and test it.
    #[arg(long)]
    serve: Option<PathBuf>,
    /// HTTP address of a running server (with --grpc and --token instead of --serve).
    #[arg(long)]
    http: Option<String>,
    /// gRPC address of a running server.
    #[arg(long)]
    grpc: Option<String>,
    /// A control-scope token of a running server.
    #[arg(long)]
    token: Option<String>,
    /// The running server's process id (for its CPU use).
    #[arg(long)]
    server_pid: Option<u32>,
    /// Characters in the scene (a seeded Fox crowd).
    #[arg(long, default_value_t = 1000)]
    characters: usize,
    /// Run once per character count (comma separated) instead of --characters.
    #[arg(long, value_delimiter = ',')]
    sweep: Vec<usize>,
    /// A scenario file to load instead of the crowd (asset names as the server stores them).
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Subscribers.
    #[arg(long, default_value_t = 100)]
    subscribers: usize,
    /// Characters per subscriber (its interest set; 0: all).
    #[arg(long, default_value_t = 100)]
    interest: usize,
    /// `ws` or `grpc`.
    #[arg(long, default_value = "ws")]
    transport: String,
    /// Rate divisor (1, 2, 3, 4, 6).
    #[arg(long, default_value_t = 1)]
    rate: u32,
    /// `preview`, `exact` or `raw`.
    #[arg(long, default_value = "preview")]
    profile: String,
    /// Seconds of the measured phase (and of the idle baseline before it).
    #[arg(long, default_value_t = 10.0)]
    seconds: f64,
    /// Seconds to let the scene (and then the subscribers) settle before measuring.
    #[arg(long, default_value_t = 2.0)]
    warmup: f64,
    /// Fraction of subscribers fully decoded (at least one).
    #[arg(long, default_value_t = 0.05)]
    decode_fraction: f64,
    /// Write the summary here (JSON).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write a plot here (SVG): latency over time, or the sweep's curves.
    #[arg(long)]
    plot: Option<PathBuf>,
}

type BoxError = Box<dyn std::error::Error + Send + Sync>;

fn now_ns() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as i64)
}

/// The HTTP client of the JSON API and /metrics: plain HTTP/1.1 straight to the server (no
/// proxy from the environment; the server is on loopback).
fn http_client() -> Result<reqwest::Client, BoxError> {
    Ok(reqwest::Client::builder().no_proxy().build()?)
}

/// Cumulative histogram buckets of a Prometheus histogram, and its count.
fn histogram(metrics: &str, name: &str) -> Vec<(f64, f64)> {
    metrics
        .lines()
        .filter(|l| l.starts_with(&format!("{name}_bucket{{")))
        .filter_map(|l| {
            let le = l.split("le=\"").nth(1)?.split('"').next()?;
            let le = if le == "+Inf" {
                f64::INFINITY
            } else {
                le.parse().ok()?
            };
            Some((le, l.rsplit(' ').next()?.parse().ok()?))
        })
        .collect()
}

fn counter(metrics: &str, name: &str) -> f64 {
    metrics
        .lines()
        .filter(|l| !l.starts_with('#'))
        .filter(|l| l.split(['{', ' ']).next() == Some(name))
        .filter_map(|l| l.rsplit(' ').next()?.parse::<f64>().ok())
        .sum()
}

/// The q-quantile of the difference of two cumulative histograms (linear inside a bucket).
fn quantile(before: &[(f64, f64)], after: &[(f64, f64)], q: f64) -> f64 {
    let d: Vec<(f64, f64)> = after
        .iter()
        .map(|&(le, c)| {
            (
                le,
                c - before.iter().find(|b| b.0 == le).map_or(0.0, |b| b.1),
            )
        })
        .collect();
    let total = d.last().map_or(0.0, |x| x.1);
    if total <= 0.0 {
        return 0.0;
    }
    let want = q * total;
    let mut lo = (0.0, 0.0);
    for &(le, c) in &d {
        if c >= want {
            if le.is_infinite() {
                return lo.0;
            }
            let f = if c > lo.1 {
                (want - lo.1) / (c - lo.1)
            } else {
                1.0
            };
            return lo.0 + f * (le - lo.0);
        }
        lo = (le, c);
    }
    lo.0
}

/// Seconds of CPU a process used so far (user + system).
fn cpu_seconds(pid: u32) -> Option<f64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let rest = s.rsplit(')').next()?;
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

struct Target {
    client: reqwest::Client,
    http: String,
    grpc: String,
    token: String,
    pid: Option<u32>,
    _child: Option<tokio::process::Child>,
    _data: Option<PathBuf>,
}

async fn start_server(bin: &PathBuf, args: &Args) -> Result<Target, BoxError> {
    let data = std::env::temp_dir().join(format!("rigstream-loadgen-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&data);
    std::fs::create_dir_all(&data)?;
    let max_chars = args
        .sweep
        .iter()
        .copied()
        .max()
        .unwrap_or(args.characters)
        .max(1);
    std::fs::write(
        data.join("loadgen.toml"),
        format!(
            "[limits]\ncharacters_per_tenant = {}\nsubscribers_per_tenant = {}\ncontrol_per_s = 10000\n",
            max_chars + 1000,
            args.subscribers + 100
        ),
    )?;
    let assets = std::env::current_dir()?.join("assets");
    let mut child = tokio::process::Command::new(bin)
        .arg("serve")
        .args([
            "--http",
            "127.0.0.1:0",
            "--grpc",
            "127.0.0.1:0",
            "--no-demo",
        ])
        .arg("--data-dir")
        .arg(&data)
        .arg("--assets-dir")
        .arg(&assets)
        .arg("--config")
        .arg(data.join("loadgen.toml"))
        .env("RIGSTREAM_LOG", "warn")
        .stdout(std::process::Stdio::piped())
        .kill_on_drop(true)
        .spawn()?;
    let stdout = child.stdout.take().ok_or("no stdout")?;
    let mut lines = tokio::io::BufReader::new(stdout).lines();
    let first = lines
        .next_line()
        .await?
        .ok_or("the server printed nothing")?;
    tokio::spawn(async move { while let Ok(Some(_)) = lines.next_line().await {} });
    let v: serde_json::Value = serde_json::from_str(&first)?;
    let token = std::fs::read_to_string(data.join("admin-token"))?
        .trim()
        .to_owned();
    Ok(Target {
        client: http_client()?,
        http: v["http"].as_str().ok_or("no http")?.to_owned(),
        grpc: v["grpc"].as_str().ok_or("no grpc")?.to_owned(),
        token,
        pid: child.id(),
        _child: Some(child),
        _data: Some(data),
    })
}

fn crowd(n: usize) -> String {
    let side = ((n as f64).sqrt() * 2.0).max(4.0);
    format!(
        "seed = 1\ntick_rate = 60\n[[asset]]\nname = \"fox\"\nfile = \"Fox.glb\"\n[[crowd]]\nname = \"fox\"\nasset = \"fox\"\ncount = {n}\nclips = [\"Survey\", \"Walk\", \"Run\"]\narea = [{side}, {side}]\nspeed = [0.8, 1.2]\n"
    )
}

#[derive(Default)]
struct SubStats {
    frames: u64,
    bytes: u64,
    skipped: u64,
    resyncs: u64,
    errors: u64,
    decoded_frames: u64,
    latency_us: Option<Histogram<u64>>,
    per_second: BTreeMap<u64, Histogram<u64>>,
    first_error: Option<String>,
}

fn hist() -> Histogram<u64> {
    Histogram::new_with_bounds(1, 60_000_000, 3).expect("valid bounds")
}

/// One subscriber: reads until `stop`, recording frames; decodes fully when `decode`.
async fn subscriber(
    t: Arc<(String, String, String)>,
    transport: String,
    req: pb::SubscribeRequest,
    decode: bool,
    measuring: Arc<AtomicBool>,
    stop: Arc<AtomicBool>,
    start: Instant,
) -> SubStats {
    let mut st = SubStats {
        latency_us: Some(hist()),
        ..Default::default()
    };
    let r = run_subscriber(
        &t, &transport, req, decode, &measuring, &stop, start, &mut st,
    )
    .await;
    if let Err(e) = r {
        st.errors += 1;
        st.first_error.get_or_insert(e.to_string());
    }
    st
}

#[allow(clippy::too_many_arguments)]
async fn run_subscriber(
    t: &(String, String, String),
    transport: &str,
    req: pb::SubscribeRequest,
    decode: bool,
    measuring: &AtomicBool,
    stop: &AtomicBool,
    start: Instant,
    st: &mut SubStats,
) -> Result<(), BoxError> {
    let (http, grpc, token) = t;
    let mut decoders: BTreeMap<u64, rigstream_codec::Decoder> = BTreeMap::new();
    let mut last_tick: Option<u64> = None;
    let rate = u64::from(req.rate_divisor.max(1));
    let mut handle =
        |m: pb::ServerMessage, size: usize, st: &mut SubStats| -> Result<(), BoxError> {
            use pb::server_message::Message as M;
            match m.message {
                Some(M::CharacterAdded(a)) if decode => {
                    let sk = a.skeleton.ok_or("character without skeleton")?;
                    let mut r = rigstream_codec::bytes::ByteReader::new(&sk.codec_layout);
                    let layout = rigstream_codec::Layout::read(&mut r)?;
                    decoders.insert(
                        a.character_id,
                        rigstream_codec::Decoder::new(Arc::new(layout)),
                    );
                }
                Some(M::Frame(f)) => {
                    let lat = (now_ns() - f.server_time_unix_ns).max(1) as u64 / 1000;
                    if let Some(prev) = last_tick
                        && f.tick != prev + rate * (f.skipped_ticks + 1)
                        && f.tick > prev
                        && f.skipped_ticks == 0
                    {
                        return Err(
                            format!("tick {} after {prev} without skipped ticks", f.tick).into(),
                        );
                    }
                    last_tick = Some(f.tick);
                    if f.characters.iter().any(|c| c.payload.is_empty()) {
                        return Err("an empty payload".into());
                    }
                    if decode {
                        for c in &f.characters {
                            let d = decoders
                                .get_mut(&c.character_id)
                                .ok_or("frame before CharacterAdded")?;
                            d.decode(f.tick, &c.payload)?;
                        }
                        for r in &f.removed_characters {
                            decoders.remove(r);
                        }
                    }
                    if measuring.load(Ordering::Relaxed) {
                        st.frames += 1;
                        st.bytes += size as u64;
                        st.skipped += f.skipped_ticks;
                        if f.skipped_ticks > 0 {
                            st.resyncs += 1;
                        }
                        if decode {
                            st.decoded_frames += 1;
                        }
                        if let Some(h) = st.latency_us.as_mut() {
                            let _ = h.record(lat);
                        }
                        let sec = start.elapsed().as_secs();
                        let _ = st.per_second.entry(sec).or_insert_with(hist).record(lat);
                    }
                }
                Some(M::Close(c)) => return Err(format!("closed {}: {}", c.code, c.reason).into()),
                _ => {}
            }
            Ok(())
        };
    if transport == "grpc" {
        let ch = tonic::transport::Endpoint::from_shared(format!("http://{grpc}"))?
            .connect()
            .await?;
        let mut r = tonic::Request::new(req);
        r.metadata_mut()
            .insert("authorization", format!("Bearer {token}").parse()?);
        let mut s = pb::stream_service_client::StreamServiceClient::new(ch)
            .max_decoding_message_size(64 << 20)
            .subscribe(r)
            .await?
            .into_inner();
        while !stop.load(Ordering::Relaxed) {
            match tokio::time::timeout(Duration::from_secs(1), s.next()).await {
                Err(_) => continue,
                Ok(None) => return Err("the stream ended".into()),
                Ok(Some(m)) => {
                    let m = m?;
                    let size = m.encoded_len();
                    handle(m, size, st)?;
                }
            }
        }
        return Ok(());
    }
    let mut rq = tokio_tungstenite::tungstenite::client::IntoClientRequest::into_client_request(
        format!("ws://{http}/v1/scenes/{}/stream", req.scene_id),
    )?;
    rq.headers_mut()
        .insert("authorization", format!("Bearer {token}").parse()?);
    let config = tokio_tungstenite::tungstenite::protocol::WebSocketConfig::default()
        .max_message_size(Some(64 << 20));
    let (mut ws, _) = tokio_tungstenite::connect_async_with_config(rq, Some(config), true).await?;
    let mut last_seen: Option<u64> = None;
    let sub = pb::ClientMessage {
        message: Some(pb::client_message::Message::Subscribe(req)),
    };
    ws.send(tokio_tungstenite::tungstenite::Message::Binary(
        sub.encode_to_vec().into(),
    ))
    .await?;
    while !stop.load(Ordering::Relaxed) {
        match tokio::time::timeout(Duration::from_secs(1), ws.next()).await {
            Err(_) => continue,
            Ok(None) => return Err("the WebSocket ended".into()),
            Ok(Some(m)) => match m? {
                tokio_tungstenite::tungstenite::Message::Binary(b) => {
                    if !decode && let Some((tick, sent, skipped, chars)) = scan_frame(&b) {
                        // Checked by sequence and size only.
                        if chars == 0 && skipped == 0 && last_seen.is_some() {
                            return Err("a frame without characters".into());
                        }
                        if let Some(prev) = last_seen
                            && skipped == 0
                            && tick != prev + rate
                        {
                            return Err(
                                format!("tick {tick} after {prev} without skipped ticks").into()
                            );
                        }
                        last_seen = Some(tick);
                        if measuring.load(Ordering::Relaxed) {
                            let lat = (now_ns() - sent).max(1) as u64 / 1000;
                            st.frames += 1;
                            st.bytes += b.len() as u64;
                            st.skipped += skipped;
                            st.resyncs += u64::from(skipped > 0);
                            if let Some(h) = st.latency_us.as_mut() {
                                let _ = h.record(lat);
                            }
                            let sec = start.elapsed().as_secs();
                            let _ = st.per_second.entry(sec).or_insert_with(hist).record(lat);
                        }
                        continue;
                    }
                    let m = pb::ServerMessage::decode(b.as_ref())?;
                    handle(m, b.len(), st)?;
                }
                tokio_tungstenite::tungstenite::Message::Close(c) => {
                    return Err(format!("closed: {c:?}").into());
                }
                _ => {}
            },
        }
    }
    let _ = ws.close(None).await;
    Ok(())
}

/// What a frame check needs, read from an encoded `ServerMessage` without materialising
/// it: `(tick, server_time_unix_ns, skipped_ticks, characters)` of a `Frame`, or `None` for
/// other messages. Protobuf wire format: field 3 of `ServerMessage`, fields 2, 4, 5 and 8 of
/// `Frame`.
fn scan_frame(b: &[u8]) -> Option<(u64, i64, u64, usize)> {
    fn varint(b: &[u8], i: &mut usize) -> Option<u64> {
        let mut v = 0u64;
        for shift in (0..64).step_by(7) {
            let byte = *b.get(*i)?;
            *i += 1;
            v |= u64::from(byte & 0x7f) << shift;
            if byte & 0x80 == 0 {
                return Some(v);
            }
        }
        None
    }
    fn skip(b: &[u8], i: &mut usize, wire: u64) -> Option<()> {
        match wire {
            0 => varint(b, i).map(|_| ()),
            1 => (*i + 8 <= b.len()).then(|| *i += 8),
            2 => {
                let n = varint(b, i)? as usize;
                (*i + n <= b.len()).then(|| *i += n)
            }
            5 => (*i + 4 <= b.len()).then(|| *i += 4),
            _ => None,
        }
    }
    let mut i = 0;
    while i < b.len() {
        let key = varint(b, &mut i)?;
        if key == (3 << 3 | 2) {
            let n = varint(b, &mut i)? as usize;
            let f = b.get(i..i + n)?;
            let (mut j, mut out) = (0, (0u64, 0i64, 0u64, 0usize));
            while j < f.len() {
                let k = varint(f, &mut j)?;
                match k {
                    0x10 => out.0 = varint(f, &mut j)?,
                    0x20 => out.1 = varint(f, &mut j)? as i64,
                    0x40 => out.2 = varint(f, &mut j)?,
                    0x2a => {
                        out.3 += 1;
                        skip(f, &mut j, 2)?;
                    }
                    _ => skip(f, &mut j, k & 7)?,
                }
            }
            return Some(out);
        }
        skip(b, &mut i, key & 7)?;
    }
    None
}

fn self_cpu_seconds() -> Option<f64> {
    cpu_seconds(std::process::id())
}

/// The summary of one run.
#[derive(Debug, Serialize, Clone)]
struct RunSummary {
    characters: usize,
    subscribers: usize,
    interest: usize,
    transport: String,
    profile: String,
    rate_divisor: u32,
    seconds: f64,
    decoded_subscribers: usize,
    idle_tick_p50_ms: f64,
    idle_tick_p99_ms: f64,
    idle_server_cpu_cores: Option<f64>,
    tick_p50_ms: f64,
    tick_p99_ms: f64,
    latency_p50_ms: f64,
    latency_p99_ms: f64,
    latency_max_ms: f64,
    frames_per_s: f64,
    bytes_per_s: f64,
    expected_frames_per_s: f64,
    skipped_ticks: u64,
    resyncs: u64,
    server_frames_dropped: f64,
    server_resyncs: f64,
    errors: u64,
    first_error: Option<String>,
    decoded_frames: u64,
    server_cpu_cores: Option<f64>,
    loadgen_cpu_cores: Option<f64>,
    latency_p99_per_second_ms: Vec<f64>,
}

async fn metrics(t: &Target) -> Result<String, BoxError> {
    let url = format!("http://{}/metrics", t.http);
    Ok(t.client.get(url).send().await?.text().await?)
}

async fn one_run(t: &Target, args: &Args, characters: usize) -> Result<RunSummary, BoxError> {
    let scenario = match &args.scenario {
        Some(p) => std::fs::read_to_string(p)?,
        None => crowd(characters),
    };
    let body = serde_json::json!({ "name": "loadgen", "scenario": scenario });
    let resp = t
        .client
        .post(format!("http://{}/v1/scenes", t.http))
        .bearer_auth(&t.token)
        .json(&body)
        .send()
        .await?;
    let st = resp.status().as_u16();
    let v = resp.text().await?;
    if st != 200 {
        return Err(format!("create scene: {st} {v}").into());
    }
    let scene: serde_json::Value = serde_json::from_str(&v)?;
    let scene = scene["id"].as_str().ok_or("no scene id")?.to_owned();
    let n = scene_characters(t, &scene).await?;
    // Idle baseline: the same scene, no subscribers.
    tokio::time::sleep(Duration::from_secs_f64(args.warmup)).await;
    let (m0, c0, w0) = (
        metrics(t).await?,
        t.pid.and_then(cpu_seconds),
        Instant::now(),
    );
    tokio::time::sleep(Duration::from_secs_f64(args.seconds / 2.0)).await;
    let (m1, c1, w1) = (
        metrics(t).await?,
        t.pid.and_then(cpu_seconds),
        Instant::now(),
    );
    let (h0, h1) = (
        histogram(&m0, "rigstream_tick_duration_seconds"),
        histogram(&m1, "rigstream_tick_duration_seconds"),
    );
    let idle_cpu = c0.zip(c1).map(|(a, b)| (b - a) / (w1 - w0).as_secs_f64());
    // Subscribers.
    let profile = match args.profile.as_str() {
        "exact" => pb::Profile::Exact,
        "raw" => pb::Profile::Raw,
        _ => pb::Profile::Preview,
    } as i32;
    let every = (1.0 / args.decode_fraction.clamp(1e-6, 1.0))
        .round()
        .max(1.0) as usize;
    let measuring = Arc::new(AtomicBool::new(false));
    let stop = Arc::new(AtomicBool::new(false));
    let shared = Arc::new((t.http.clone(), t.grpc.clone(), t.token.clone()));
    let start = Instant::now();
    let mut tasks = Vec::new();
    for i in 0..args.subscribers {
        let ids: Vec<u64> = if args.interest == 0 || args.interest >= n {
            Vec::new()
        } else {
            (0..args.interest)
                .map(|k| ((i * args.interest + k) % n) as u64)
                .collect()
        };
        let req = pb::SubscribeRequest {
            scene_id: scene.clone(),
            character_ids: ids,
            rate_divisor: args.rate,
            profile,
            ..Default::default()
        };
        tasks.push(tokio::spawn(subscriber(
            shared.clone(),
            args.transport.clone(),
            req,
            i % every == 0,
            measuring.clone(),
            stop.clone(),
            start,
        )));
        if i % 50 == 49 {
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }
    tokio::time::sleep(Duration::from_secs_f64(args.warmup)).await;
    let (m2, c2, w2) = (
        metrics(t).await?,
        t.pid.and_then(cpu_seconds),
        Instant::now(),
    );
    let l2 = self_cpu_seconds();
    measuring.store(true, Ordering::Relaxed);
    let measure_start = start.elapsed().as_secs();
    tokio::time::sleep(Duration::from_secs_f64(args.seconds)).await;
    measuring.store(false, Ordering::Relaxed);
    let (m3, c3, w3) = (
        metrics(t).await?,
        t.pid.and_then(cpu_seconds),
        Instant::now(),
    );
    let l3 = self_cpu_seconds();
    stop.store(true, Ordering::Relaxed);
    let mut all = SubStats {
        latency_us: Some(hist()),
        ..Default::default()
    };
    for task in tasks {
        let s = task.await?;
        all.frames += s.frames;
        all.bytes += s.bytes;
        all.skipped += s.skipped;
        all.resyncs += s.resyncs;
        all.errors += s.errors;
        all.decoded_frames += s.decoded_frames;
        if all.first_error.is_none() {
            all.first_error = s.first_error;
        }
        if let (Some(a), Some(b)) = (all.latency_us.as_mut(), s.latency_us.as_ref()) {
            let _ = a.add(b);
        }
        for (k, h) in s.per_second {
            let _ = all.per_second.entry(k).or_insert_with(hist).add(&h);
        }
    }
    let (h2, h3) = (
        histogram(&m2, "rigstream_tick_duration_seconds"),
        histogram(&m3, "rigstream_tick_duration_seconds"),
    );
    let secs = (w3 - w2).as_secs_f64();
    let lat = all.latency_us.as_ref().ok_or("no histogram")?;
    let ms = |us: u64| us as f64 / 1000.0;
    let _ = t
        .client
        .delete(format!("http://{}/v1/scenes/{scene}", t.http))
        .bearer_auth(&t.token)
        .send()
        .await;
    Ok(RunSummary {
        characters: n,
        subscribers: args.subscribers,
        interest: args.interest,
        transport: args.transport.clone(),
        profile: args.profile.clone(),
        rate_divisor: args.rate,
        seconds: secs,
        decoded_subscribers: args.subscribers.div_ceil(every),
        idle_tick_p50_ms: quantile(&h0, &h1, 0.5) * 1e3,
        idle_tick_p99_ms: quantile(&h0, &h1, 0.99) * 1e3,
        idle_server_cpu_cores: idle_cpu,
        tick_p50_ms: quantile(&h2, &h3, 0.5) * 1e3,
        tick_p99_ms: quantile(&h2, &h3, 0.99) * 1e3,
        latency_p50_ms: ms(lat.value_at_quantile(0.5)),
        latency_p99_ms: ms(lat.value_at_quantile(0.99)),
        latency_max_ms: ms(lat.max()),
        frames_per_s: all.frames as f64 / secs,
        bytes_per_s: all.bytes as f64 / secs,
        expected_frames_per_s: args.subscribers as f64 * 60.0 / f64::from(args.rate.max(1)),
        skipped_ticks: all.skipped,
        resyncs: all.resyncs,
        server_frames_dropped: counter(&m3, "rigstream_frames_dropped_total")
            - counter(&m2, "rigstream_frames_dropped_total"),
        server_resyncs: counter(&m3, "rigstream_resyncs_total")
            - counter(&m2, "rigstream_resyncs_total"),
        errors: all.errors,
        first_error: all.first_error,
        decoded_frames: all.decoded_frames,
        server_cpu_cores: c2.zip(c3).map(|(a, b)| (b - a) / secs),
        loadgen_cpu_cores: l2.zip(l3).map(|(a, b)| (b - a) / secs),
        latency_p99_per_second_ms: all
            .per_second
            .range(measure_start..)
            .map(|(_, h)| ms(h.value_at_quantile(0.99)))
            .collect(),
    })
}

async fn scene_characters(t: &Target, scene: &str) -> Result<usize, BoxError> {
    let v: serde_json::Value = t
        .client
        .get(format!("http://{}/v1/scenes/{scene}", t.http))
        .bearer_auth(&t.token)
        .send()
        .await?
        .json()
        .await?;
    Ok(v["characterCount"].as_u64().unwrap_or(0) as usize)
}

fn plot(path: &PathBuf, runs: &[RunSummary]) -> Result<(), BoxError> {
    use plotters::prelude::*;
    let root = SVGBackend::new(path, (900, 500)).into_drawing_area();
    root.fill(&WHITE)?;
    if runs.len() == 1 {
        let r = &runs[0];
        let ys = &r.latency_p99_per_second_ms;
        let top = ys.iter().copied().fold(1.0f64, f64::max) * 1.2;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!(
                    "rigstream-loadgen: {} characters, {} {} subscribers — latency p99 per second",
                    r.characters, r.subscribers, r.transport
                ),
                ("sans-serif", 18),
            )
            .margin(15)
            .x_label_area_size(35)
            .y_label_area_size(55)
            .build_cartesian_2d(0f64..(ys.len().max(1) as f64), 0f64..top)?;
        chart
            .configure_mesh()
            .x_desc("second")
            .y_desc("ms")
            .draw()?;
        chart
            .draw_series(LineSeries::new(
                ys.iter().enumerate().map(|(i, y)| (i as f64, *y)),
                &BLUE,
            ))?
            .label("latency p99")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLUE));
        chart
            .draw_series(LineSeries::new(
                [
                    (0.0, r.tick_p99_ms),
                    (ys.len().max(1) as f64, r.tick_p99_ms),
                ],
                &RED,
            ))?
            .label("tick p99")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], RED));
        chart.configure_series_labels().border_style(BLACK).draw()?;
    } else {
        let xmax = runs.iter().map(|r| r.characters).max().unwrap_or(1) as f64 * 1.05;
        let top = runs
            .iter()
            .flat_map(|r| [r.tick_p99_ms, r.latency_p99_ms, r.idle_tick_p99_ms])
            .fold(1.0f64, f64::max)
            * 1.2;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!(
                    "rigstream-loadgen: {} {} subscribers, p99 by scene size",
                    runs[0].subscribers, runs[0].transport
                ),
                ("sans-serif", 18),
            )
            .margin(15)
            .x_label_area_size(35)
            .y_label_area_size(55)
            .build_cartesian_2d(0f64..xmax, 0f64..top)?;
        chart
            .configure_mesh()
            .x_desc("characters")
            .y_desc("ms")
            .draw()?;
        type Series<'a> = (&'a str, RGBColor, fn(&RunSummary) -> f64);
        let series: [Series; 3] = [
            ("tick p99", RED, |r| r.tick_p99_ms),
            ("idle tick p99", GREEN, |r| r.idle_tick_p99_ms),
            ("latency p99", BLUE, |r| r.latency_p99_ms),
        ];
        for (name, color, f) in series {
            chart
                .draw_series(LineSeries::new(
                    runs.iter().map(|r| (r.characters as f64, f(r))),
                    color,
                ))?
                .label(name)
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], color));
            chart.draw_series(
                runs.iter()
                    .map(|r| Circle::new((r.characters as f64, f(r)), 3, color.filled())),
            )?;
        }
        chart
            .draw_series(LineSeries::new([(0.0, 16.7), (xmax, 16.7)], BLACK.mix(0.4)))?
            .label("16.7 ms (60 Hz)")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLACK.mix(0.4)));
        chart.configure_series_labels().border_style(BLACK).draw()?;
    }
    root.present()?;
    Ok(())
}

async fn run(args: Args) -> Result<(), BoxError> {
    if !["ws", "grpc"].contains(&args.transport.as_str()) {
        return Err("--transport must be ws or grpc".into());
    }
    if !(args.seconds > 0.0 && args.seconds <= 3600.0) {
        return Err("--seconds must be in (0, 3600]: load runs are bounded".into());
    }
    let target = match &args.serve {
        Some(bin) => start_server(bin, &args).await?,
        None => Target {
            client: http_client()?,
            http: args
                .http
                .clone()
                .ok_or("give --serve BIN or --http/--grpc/--token")?,
            grpc: args.grpc.clone().ok_or("--grpc is required with --http")?,
            token: args
                .token
                .clone()
                .ok_or("--token is required with --http")?,
            pid: args.server_pid,
            _child: None,
            _data: None,
        },
    };
    for (a, what) in [(&target.http, "http"), (&target.grpc, "grpc")] {
        let ip: std::net::SocketAddr = a
            .parse()
            .map_err(|_| format!("--{what} {a} is not host:port"))?;
        if !ip.ip().is_loopback() {
            return Err(
                format!("--{what} {a}: rigstream-loadgen only loads loopback servers").into(),
            );
        }
    }
    let sizes = if args.sweep.is_empty() {
        vec![args.characters]
    } else {
        args.sweep.clone()
    };
    let mut runs = Vec::new();
    for n in sizes {
        let r = one_run(&target, &args, n).await?;
        println!(
            "{:>6} characters, {:>5} {} subscribers × {}: tick p50/p99 {:.2}/{:.2} ms (idle {:.2}/{:.2}), latency p50/p99 {:.2}/{:.2} ms, {:.0} frames/s of {:.0}, {:.1} MB/s, skipped {}, resyncs {}, errors {}, server CPU {} (idle {}), loadgen CPU {}",
            r.characters,
            r.subscribers,
            r.transport,
            r.interest,
            r.tick_p50_ms,
            r.tick_p99_ms,
            r.idle_tick_p50_ms,
            r.idle_tick_p99_ms,
            r.latency_p50_ms,
            r.latency_p99_ms,
            r.frames_per_s,
            r.expected_frames_per_s,
            r.bytes_per_s / 1e6,
            r.skipped_ticks,
            r.resyncs,
            r.errors,
            r.server_cpu_cores
                .map_or("?".into(), |c| format!("{c:.2} cores")),
            r.idle_server_cpu_cores
                .map_or("?".into(), |c| format!("{c:.2}")),
            r.loadgen_cpu_cores
                .map_or("?".into(), |c| format!("{c:.2}")),
        );
        if let Some(e) = &r.first_error {
            println!("  first error: {e}");
        }
        runs.push(r);
    }
    if let Some(p) = &args.out {
        std::fs::write(
            p,
            serde_json::to_string_pretty(&serde_json::json!({ "runs": runs }))?,
        )?;
    }
    if let Some(p) = &args.plot {
        plot(p, &runs)?;
    }
    Ok(())
}

fn main() -> std::process::ExitCode {
    let args = match Args::try_parse() {
        Ok(a) => a,
        Err(e) if e.use_stderr() => {
            let _ = e.print();
            return std::process::ExitCode::from(64);
        }
        Err(e) => {
            let _ = e.print();
            return std::process::ExitCode::SUCCESS;
        }
    };
    let rt = match tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
    {
        Ok(r) => r,
        Err(e) => {
            eprintln!("rigstream-loadgen: {e}");
            return std::process::ExitCode::from(70);
        }
    };
    match rt.block_on(run(args)) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("rigstream-loadgen: {e}");
            std::process::ExitCode::from(1)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_frame_scan_reads_what_prost_encodes() {
        let m = pb::ServerMessage {
            message: Some(pb::server_message::Message::Frame(pb::Frame {
                scene_id: "sc_1".into(),
                tick: 123_456,
                sim_time_s: 2.5,
                server_time_unix_ns: 1_765_000_000_123_456_789,
                characters: (0..7)
                    .map(|i| pb::CharacterFrame {
                        character_id: i,
                        payload: vec![1, 2, 3].into(),
                    })
                    .collect(),
                skipped_ticks: 4,
                ..Default::default()
            })),
        };
        let b = m.encode_to_vec();
        assert_eq!(
            scan_frame(&b),
            Some((123_456, 1_765_000_000_123_456_789, 4, 7))
        );
        let ack = pb::ServerMessage {
            message: Some(pb::server_message::Message::Ack(pb::SubscribeAck::default())),
        };
        assert_eq!(scan_frame(&ack.encode_to_vec()), None);
        assert_eq!(scan_frame(&b[..b.len() - 2]), None, "truncated");
    }

    #[test]
    fn quantiles_interpolate_inside_buckets() {
        let before = vec![(0.001, 0.0), (0.002, 0.0), (f64::INFINITY, 0.0)];
        let after = vec![(0.001, 50.0), (0.002, 100.0), (f64::INFINITY, 100.0)];
        assert!((quantile(&before, &after, 0.5) - 0.001).abs() < 1e-12);
        assert!((quantile(&before, &after, 0.75) - 0.0015).abs() < 1e-12);
    }
}
