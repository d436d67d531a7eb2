//! The WebSocket streams: poses (`GET /v1/scenes/{id}/stream`, binary protobuf
//! `ClientMessage` in, `ServerMessage` out) and server-rendered frames
//! (`GET /v1/scenes/{id}/frames`). Who may open one is checked before the upgrade; a stream
//! the server ends gets a `Close` message and a close frame with its code
//! ([`close_code`]).

use std::num::NonZeroU32;
use std::sync::Arc;
use std::time::Duration;

use axum::extract::ws::{CloseFrame, Message, WebSocket, WebSocketUpgrade};
use axum::extract::{Path, Query, State};
use axum::http::{HeaderMap, header};
use futures_util::SinkExt;
use futures_util::stream::{SplitSink, SplitStream};
use governor::{Quota, RateLimiter};
use prost::Message as _;
use rigstream_proto::v1 as pb;
use serde::Deserialize;

use crate::app::App;
use crate::auth::Principal;
use crate::error::ServiceError;
use crate::http::{ApiError, ApiResult, AppState, FrameQueryResult, counted, principal};
use crate::scene::{SubControl, Subscription, close_code};

/// Why a stream ends: a close code and its reason.
type Verdict = (u32, String);

#[derive(Debug, Deserialize)]
pub(crate) struct StreamQuery {
    pub(crate) ticket: Option<String>,
}

/// `GET /v1/scenes/{id}/stream`: the pose stream's upgrade.
pub(crate) async fn stream(
    State(app): State<AppState>,
    h: HeaderMap,
    Path(id): Path<String>,
    q: Result<Query<StreamQuery>, axum::extract::rejection::QueryRejection>,
    ws: UpgradeResult,
) -> ApiResult {
    let (ws, Query(q)) = ws_request(&app, ws, q)?;
    let p = ws_principal(&app, &h, &id, q.ticket.as_deref())?;
    let l = &app.config.limits;
    let ws = ws
        .max_message_size(l.max_ws_message_bytes)
        .max_frame_size(l.max_ws_message_bytes)
        .read_buffer_size(4096)
        .write_buffer_size(64 << 10);
    let app2 = app.clone();
    Ok(ws.on_upgrade(move |socket| serve_socket(app2, p, id, socket)))
}

/// `GET /v1/reviews/{hash}/ws`: a reviewer joins the take's review room (`review.rs`).
pub(crate) async fn review(
    State(app): State<AppState>,
    h: HeaderMap,
    Path(hash): Path<String>,
    q: Result<Query<StreamQuery>, axum::extract::rejection::QueryRejection>,
    ws: UpgradeResult,
) -> ApiResult {
    let (ws, Query(q)) = ws_request(&app, ws, q)?;
    let p = ws_caller(&app, &h, &format!("review:{hash}"), q.ticket.as_deref())?;
    let (a, t, h) = (app.clone(), p.tenant_id.clone(), hash.clone());
    crate::app::blocking(move || a.library.get(&t, &h).map(|_| ()))
        .await
        .map_err(|e| counted(&app, e))?;
    let ws = ws.max_message_size(4096).max_frame_size(4096);
    let app2 = app.clone();
    Ok(ws.on_upgrade(move |socket| crate::review::serve(app2, p, hash, socket)))
}

pub(crate) type UpgradeResult =
    Result<WebSocketUpgrade, axum::extract::ws::rejection::WebSocketUpgradeRejection>;

/// A WebSocket request's upgrade and query, or the error naming which is wrong.
pub(crate) fn ws_request<Q>(
    app: &App,
    ws: UpgradeResult,
    q: Result<Query<Q>, axum::extract::rejection::QueryRejection>,
) -> Result<(WebSocketUpgrade, Query<Q>), ApiError> {
    let ws = ws.map_err(|e| {
        counted(
            app,
            ServiceError::InvalidArgument(format!("this URL takes a WebSocket upgrade: {e}")),
        )
    })?;
    let q = q.map_err(|e| counted(app, ServiceError::InvalidArgument(format!("query: {e}"))))?;
    Ok((ws, q))
}

/// Who opens a WebSocket on `id` (a scene, or a review room `review:HASH`): an allowed
/// Origin (browsers), then a single-use ticket for that id or a bearer token, with view
/// scope.
pub(crate) fn ws_caller(
    app: &App,
    h: &HeaderMap,
    id: &str,
    ticket: Option<&str>,
) -> Result<Principal, ApiError> {
    if let Some(origin) = h.get(header::ORIGIN) {
        let origin = origin.to_str().unwrap_or("");
        if !app.config.origin_allowed(origin) {
            return Err(counted(
                app,
                ServiceError::PermissionDenied(format!(
                    "Origin `{origin}` is not allowed; add it to allowed_origins"
                )),
            ));
        }
    }
    let p = match ticket {
        Some(t) => {
            let p = app.auth.redeem_ticket(t, id).map_err(|e| counted(app, e))?;
            app.auth.check_rate(&p).map_err(|e| counted(app, e))?;
            p
        }
        None => principal(app, h)?,
    };
    p.require(crate::auth::Scope::View)
        .map_err(|e| counted(app, e))?;
    Ok(p)
}

/// [`ws_caller`] of a scene's socket: the scene must be the tenant's.
fn ws_principal(
    app: &App,
    h: &HeaderMap,
    id: &str,
    ticket: Option<&str>,
) -> Result<Principal, ApiError> {
    let p = ws_caller(app, h, id, ticket)?;
    app.scene(&p, id).map_err(|e| counted(app, e))?;
    Ok(p)
}

async fn close(socket: &mut WebSocket, code: u32, reason: &str) {
    let _ = socket.send(close_frame(code, reason)).await;
}

fn client_message(
    m: &Message,
    max_bytes: usize,
) -> Result<Option<pb::ClientMessage>, (u32, String)> {
    match m {
        Message::Binary(b) => rigstream_api::decode_client_message(b.as_ref(), max_bytes)
            .map(Some)
            .map_err(|e| match e {
                rigstream_api::ApiError::TooLarge { .. } => (close_code::TOO_BIG, e.to_string()),
                e => (close_code::PROTOCOL, e.to_string()),
            }),
        Message::Text(_) => Err((
            close_code::PROTOCOL,
            "send binary protobuf ClientMessage frames, not text".into(),
        )),
        _ => Ok(None),
    }
}

fn read_error(e: &axum::Error) -> (u32, String) {
    let s = e.to_string();
    if s.contains("too long") || s.contains("too big") || s.contains("limit") {
        (
            close_code::TOO_BIG,
            format!("message over the size limit: {s}"),
        )
    } else {
        (close_code::PROTOCOL, s)
    }
}

/// A pose stream, in stages: the `subscribe` message, the subscription, its ack, then the
/// reader task and the writer loop until one ends, and the close.
async fn serve_socket(app: Arc<App>, p: Principal, scene_id: String, mut socket: WebSocket) {
    let max_bytes = app.config.limits.max_ws_message_bytes;
    let req = match read_subscribe(&mut socket, &scene_id, max_bytes).await {
        Ok(Some(req)) => req,
        Ok(None) => return,
        Err((code, reason)) => return close(&mut socket, code, &reason).await,
    };
    let (sub, _slot) = match app.subscribe(&p, req, "ws").await {
        Ok(s) => s,
        Err(e) => return close(&mut socket, e.close_code(), &e.to_string()).await,
    };
    let ack = pb::ServerMessage {
        message: Some(pb::server_message::Message::Ack(sub.ack.clone())),
    };
    if socket
        .send(Message::Binary(ack.encode_to_vec().into()))
        .await
        .is_err()
    {
        return;
    }
    // The reader runs on its own task: polling a fresh `recv` between every write would
    // re-arm (and zero) the read buffer once per frame.
    let (mut sink, stream) = futures_util::StreamExt::split(socket);
    let (ended_tx, ended) = tokio::sync::oneshot::channel::<Option<Verdict>>();
    let (rejected_tx, rejected) = tokio::sync::mpsc::channel(REJECTIONS_QUEUED);
    let reader = tokio::spawn(read_client(
        app.clone(),
        stream,
        sub.control.clone(),
        rejected_tx,
        ended_tx,
    ));
    let control = sub.control.clone();
    let ending = write_frames(&app, &mut sink, sub, rejected, ended).await;
    reader.abort();
    match ending {
        Ending::Gone => {}
        Ending::Client(Some((code, reason))) => {
            let _ = sink.send(close_frame(code, &reason)).await;
        }
        Ending::Client(None) => {}
        Ending::Server => send_server_close(&mut sink, &control).await,
    }
}

/// The first message, which must be `subscribe` (within 10 s) for the URL's scene; `None`
/// when the client left first.
async fn read_subscribe(
    socket: &mut WebSocket,
    scene_id: &str,
    max_bytes: usize,
) -> Result<Option<pb::SubscribeRequest>, Verdict> {
    let first = tokio::time::timeout(Duration::from_secs(10), socket.recv()).await;
    let req = match first {
        Err(_) => {
            return Err((
                close_code::PROTOCOL,
                "no subscribe message within 10 s".into(),
            ));
        }
        Ok(None) => return Ok(None),
        Ok(Some(Err(e))) => return Err(read_error(&e)),
        Ok(Some(Ok(m))) => match client_message(&m, max_bytes)? {
            Some(pb::ClientMessage {
                message: Some(pb::client_message::Message::Subscribe(s)),
            }) => s,
            _ => {
                return Err((
                    close_code::PROTOCOL,
                    "the first message must be `subscribe`".into(),
                ));
            }
        },
    };
    if !req.scene_id.is_empty() && req.scene_id != scene_id {
        return Err((
            close_code::BAD_REQUEST,
            "subscribe.scene_id differs from the URL's scene".into(),
        ));
    }
    Ok(Some(pb::SubscribeRequest {
        scene_id: scene_id.to_owned(),
        ..req
    }))
}

/// `ViewRejected` messages waiting for the writer, at most (more are dropped: views are
/// rate-limited, so a client that sends them this fast is told often enough).
const REJECTIONS_QUEUED: usize = 8;

/// Reads the client's messages after `subscribe` (`resync` and `view` may follow), at most
/// the configured messages per second; a refused view's `ViewRejected` goes to the writer
/// and the stream goes on. Sends why it stopped (`None`: the client closed).
async fn read_client(
    app: Arc<App>,
    mut stream: SplitStream<WebSocket>,
    control: Arc<SubControl>,
    rejected: tokio::sync::mpsc::Sender<pb::ViewRejected>,
    ended: tokio::sync::oneshot::Sender<Option<Verdict>>,
) {
    let per_s = NonZeroU32::new(app.config.limits.ws_messages_per_s).unwrap_or(NonZeroU32::MIN);
    let burst = NonZeroU32::new(per_s.get().saturating_mul(2)).unwrap_or(per_s);
    let limiter = RateLimiter::direct(Quota::per_second(per_s).allow_burst(burst));
    let verdict = loop {
        let m = match futures_util::StreamExt::next(&mut stream).await {
            None => break None,
            Some(Err(e)) => break Some(read_error(&e)),
            Some(Ok(m)) => m,
        };
        if matches!(m, Message::Close(_)) {
            break None;
        }
        if limiter.check().is_err() {
            app.metrics.count_close("rate_limited");
            break Some((
                close_code::POLICY,
                "too many messages per second".to_owned(),
            ));
        }
        match client_message(&m, app.config.limits.max_ws_message_bytes) {
            Ok(Some(pb::ClientMessage {
                message: Some(pb::client_message::Message::Resync(_)),
            })) => control
                .resync
                .store(true, std::sync::atomic::Ordering::Relaxed),
            Ok(Some(pb::ClientMessage {
                message: Some(pb::client_message::Message::View(v)),
            })) => {
                if let Err(r) = control.offer_view(&v) {
                    app.metrics.views_rejected.inc();
                    let _ = rejected.try_send(r);
                }
            }
            Ok(Some(_)) => {
                break Some((
                    close_code::PROTOCOL,
                    "already subscribed; only `resync` and `view` may follow".to_owned(),
                ));
            }
            Ok(None) => {}
            Err(e) => break Some(e),
        }
    };
    let _ = ended.send(verdict);
}

/// How the writer loop ended.
enum Ending {
    /// The socket failed or a write timed out: nothing more can be sent.
    Gone,
    /// The reader stopped, with the close to send (if any).
    Client(Option<Verdict>),
    /// The scene ended the subscription (its queue closed).
    Server,
}

/// Writes each batch the scene queues (one message per `ServerMessage`, one flush per
/// batch) and each `ViewRejected` the reader hands over, each within `max_behind_s`, until
/// the reader or the scene ends the stream.
async fn write_frames(
    app: &App,
    sink: &mut SplitSink<WebSocket, Message>,
    mut sub: Subscription,
    mut rejected: tokio::sync::mpsc::Receiver<pb::ViewRejected>,
    mut ended: tokio::sync::oneshot::Receiver<Option<Verdict>>,
) -> Ending {
    let bytes = app.metrics.bytes_of("ws");
    let write_timeout = Duration::from_secs_f32(app.config.limits.max_behind_s);
    loop {
        tokio::select! {
            batch = sub.rx.recv() => {
                let Some(batch) = batch else { return Ending::Server };
                let send = async {
                    for m in batch {
                        bytes.inc_by(m.len() as u64);
                        sink.feed(Message::Binary(m)).await?;
                    }
                    sink.flush().await
                };
                match tokio::time::timeout(write_timeout, send).await {
                    Ok(Ok(())) => {}
                    Ok(Err(_)) => return Ending::Gone,
                    Err(_) => {
                        app.metrics.count_close("write_timeout");
                        return Ending::Gone;
                    }
                }
            }
            Some(r) = rejected.recv() => {
                let m = pb::ServerMessage {
                    message: Some(pb::server_message::Message::ViewRejected(r)),
                };
                let send = sink.send(Message::Binary(m.encode_to_vec().into()));
                if !matches!(tokio::time::timeout(write_timeout, send).await, Ok(Ok(()))) {
                    return Ending::Gone;
                }
            }
            verdict = &mut ended => return Ending::Client(verdict.ok().flatten()),
        }
    }
}

/// The scene's close reason as a `Close` message and a close frame (1011 without one).
async fn send_server_close(sink: &mut SplitSink<WebSocket, Message>, control: &SubControl) {
    match control.close_reason() {
        Some(c) => {
            let m = pb::ServerMessage {
                message: Some(pb::server_message::Message::Close(c.clone())),
            };
            let _ = sink.send(Message::Binary(m.encode_to_vec().into())).await;
            let _ = sink.send(close_frame(c.code, &c.reason)).await;
        }
        None => {
            let _ = sink
                .send(close_frame(close_code::INTERNAL, "the stream ended"))
                .await;
        }
    }
}

/// A close frame; the reason is cut to 120 bytes (a close frame holds 123).
pub(crate) fn close_frame(code: u32, reason: &str) -> Message {
    let mut reason = reason.to_owned();
    while reason.len() > 120 {
        reason.pop();
    }
    Message::Close(Some(CloseFrame {
        code: code as u16,
        reason: reason.into(),
    }))
}

/// A stream of rendered frames (each binary message one `RenderResponse`): rendered at the
/// asked rate; while the client has not taken the last frame, frames are skipped (counted in
/// `skipped`), and a client behind for longer than `max_behind_s` is closed with 4001.
pub(crate) async fn frame_stream(
    State(app): State<AppState>,
    h: HeaderMap,
    Path(id): Path<String>,
    q: FrameQueryResult,
    ws: UpgradeResult,
) -> ApiResult {
    let (ws, Query(q)) = ws_request(&app, ws, q)?;
    let p = ws_principal(&app, &h, &id, q.ticket.as_deref())?;
    let format = match q.format.as_deref() {
        None | Some("jpeg") | Some("jpg") => pb::ImageFormat::Jpeg,
        Some("png") => pb::ImageFormat::Png,
        Some(o) => {
            return Err(counted(
                &app,
                ServiceError::InvalidArgument(format!("format `{o}`: use jpeg or png")),
            ));
        }
    };
    let fps = q.fps.unwrap_or(10.0);
    if !(fps.is_finite() && (0.1..=30.0).contains(&fps)) {
        return Err(counted(
            &app,
            ServiceError::InvalidArgument(format!("fps {fps}: 0.1..=30")),
        ));
    }
    let mut req = q.to_request(&id, format).map_err(|e| counted(&app, e))?;
    req.tick = 0;
    crate::render::RenderJob::from_request(&req).map_err(|e| counted(&app, e))?;
    let slot = app.subscriber_slot(&p).map_err(|e| counted(&app, e))?;
    let ws = ws.write_buffer_size(0).max_write_buffer_size(32 << 20);
    let app2 = app.clone();
    Ok(ws.on_upgrade(move |socket| serve_frames(app2, p, req, fps, socket, slot)))
}

async fn serve_frames(
    app: Arc<App>,
    p: Principal,
    req: pb::RenderRequest,
    fps: f32,
    mut socket: WebSocket,
    _slot: crate::app::SubscriberSlot,
) {
    let period = Duration::from_secs_f32(1.0 / fps);
    let mut ticker = tokio::time::interval(period);
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let max_behind = Duration::from_secs_f32(app.config.limits.max_behind_s.max(0.1));
    let bytes = app.metrics.bytes_of("ws");
    let mut skipped = 0u64;
    let mut last_tick = None;
    loop {
        tokio::select! {
            _ = ticker.tick() => {}
            m = socket.recv() => match m {
                None | Some(Err(_)) | Some(Ok(Message::Close(_))) => return,
                Some(Ok(_)) => continue,
            },
        }
        if app.shutting_down.load(std::sync::atomic::Ordering::Relaxed) {
            return close(
                &mut socket,
                close_code::GOING_AWAY,
                "the server is shutting down",
            )
            .await;
        }
        let mut r = match app.render_frame(&p, req.clone()).await {
            Ok(r) => r,
            Err(ServiceError::Unavailable(m)) if m.contains("already waiting") => {
                skipped += 1;
                continue;
            }
            Err(e) => {
                // A renderer that is unavailable (no GPU) is a server error here, not a
                // shutdown.
                let code = match &e {
                    ServiceError::NotFound(_) => close_code::SCENE_GONE,
                    ServiceError::Unavailable(_) => close_code::INTERNAL,
                    _ => close_code::BAD_REQUEST,
                };
                return close(&mut socket, code, &e.to_string()).await;
            }
        };
        if last_tick == Some(r.tick) {
            // A paused scene: the same picture again is not news.
            continue;
        }
        last_tick = Some(r.tick);
        r.skipped = skipped;
        let msg = r.encode_to_vec();
        let n = msg.len() as u64;
        // The send waits for the socket; frames that fall due meanwhile are skipped.
        let started = tokio::time::Instant::now();
        match tokio::time::timeout(max_behind, socket.send(Message::Binary(msg.into()))).await {
            Ok(Ok(())) => {
                bytes.inc_by(n);
            }
            Ok(Err(_)) => return,
            Err(_) => {
                return close(
                    &mut socket,
                    close_code::FELL_BEHIND,
                    "the client stayed behind the frame stream",
                )
                .await;
            }
        }
        let waited = started.elapsed();
        skipped += (waited.as_secs_f32() / period.as_secs_f32()) as u64;
    }
}
