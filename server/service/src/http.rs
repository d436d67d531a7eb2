//! The HTTP adapter (axum): the JSON control API under `/v1/` in the canonical proto3 JSON
//! mapping, WebSocket streaming, health, readiness and metrics. Errors are one JSON shape,
//! `{"error": {"code", "status", "message"}}`.

use std::num::NonZeroU32;
use std::sync::Arc;
use std::time::Duration;

use axum::Router;
use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::ws::{CloseFrame, Message, WebSocket, WebSocketUpgrade};
use axum::extract::{DefaultBodyLimit, Path, Query, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::{delete, get, post};
use futures_util::SinkExt;
use governor::{Quota, RateLimiter};
use prost::Message as _;
use rigstream_proto::v1 as pb;
use serde::Deserialize;
use serde::de::DeserializeOwned;
use tower_http::decompression::RequestDecompressionLayer;

use crate::app::App;
use crate::auth::Principal;
use crate::error::ServiceError;
use crate::scene::close_code;

type AppState = Arc<App>;

/// An error response in the one JSON shape.
struct ApiError(ServiceError);

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let status =
            StatusCode::from_u16(self.0.http_status()).unwrap_or(StatusCode::INTERNAL_SERVER_ERROR);
        (status, axum::Json(self.0.to_json())).into_response()
    }
}

impl From<ServiceError> for ApiError {
    fn from(e: ServiceError) -> Self {
        ApiError(e)
    }
}

type ApiResult = Result<Response, ApiError>;

fn json<T: serde::Serialize>(app: &App, v: &T) -> ApiResult {
    app.metrics.count_call("OK");
    let value = serde_json::to_value(v)
        .map_err(|e| ServiceError::Internal(format!("response encoding: {e}")))?;
    Ok(axum::Json(value).into_response())
}

fn principal(app: &App, headers: &HeaderMap) -> Result<Principal, ApiError> {
    let h = headers
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok());
    let p = app.auth.verify_header(h).map_err(|e| counted(app, e))?;
    app.auth.check_rate(&p).map_err(|e| counted(app, e))?;
    Ok(p)
}

fn counted(app: &App, e: ServiceError) -> ApiError {
    app.metrics.count_call(e.status_name());
    ApiError(e)
}

fn body<T: DeserializeOwned + Default>(
    app: &App,
    b: Result<Bytes, BytesRejection>,
    what: &str,
) -> Result<T, ApiError> {
    let b = b.map_err(|r| {
        let e = if r.status() == StatusCode::PAYLOAD_TOO_LARGE {
            ServiceError::TooLarge(format!(
                "the request body is over the {}-byte limit",
                app.config.limits.max_request_bytes
            ))
        } else {
            ServiceError::InvalidArgument(format!("cannot read the body: {r}"))
        };
        counted(app, e)
    })?;
    if b.is_empty() {
        return Ok(T::default());
    }
    serde_json::from_slice(&b).map_err(|e| {
        counted(
            app,
            ServiceError::InvalidArgument(format!(
                "the body is not a valid {what} (proto3 JSON): {e}"
            )),
        )
    })
}

fn done<T: serde::Serialize>(app: &App, r: Result<T, ServiceError>) -> ApiResult {
    match r {
        Ok(v) => json(app, &v),
        Err(e) => Err(counted(app, e)),
    }
}

/// The router.
pub fn router(app: Arc<App>) -> Router {
    let limits = app.config.limits.clone();
    let control = Router::new()
        .route("/v1/scenes", post(create_scene).get(list_scenes))
        .route("/v1/scenes/{id}", get(get_scene).delete(delete_scene))
        .route("/v1/scenes/{id}/control", post(control_scene))
        .route("/v1/scenes/{id}/state", get(scene_state))
        .route("/v1/scenes/{id}/characters", post(spawn))
        .route("/v1/scenes/{id}/characters/{cid}", delete(despawn))
        .route("/v1/scenes/{id}/commands", post(commands))
        .route("/v1/scenes/{id}/scenario", post(run_scenario))
        .route("/v1/scenes/{id}/tickets", post(create_ticket))
        .route("/v1/scenes/{id}/stream", get(stream))
        .route("/v1/scenes/{id}/frame.png", get(frame_png))
        .route("/v1/scenes/{id}/frame.jpg", get(frame_jpg))
        .route("/v1/scenes/{id}/frames", get(frame_stream))
        .route("/v1/assets", get(list_assets))
        .route("/v1/assets/{hash}", get(asset_bytes))
        .route("/v1/assets/{hash}/info", get(asset_info))
        .route("/v1/tenants", post(create_tenant))
        .route("/v1/tenants/{id}/tokens", post(create_token))
        .layer(DefaultBodyLimit::max(limits.max_request_bytes));
    let upload = Router::new()
        .route("/v1/assets", post(upload))
        .layer(DefaultBodyLimit::max(limits.max_upload_bytes));
    Router::new()
        .merge(control)
        .merge(upload)
        // Outside the body limits: the limits count decompressed bytes, so a small gzip
        // that expands past them is refused (413) without being inflated into memory.
        .layer(RequestDecompressionLayer::new())
        .route("/healthz", get(|| async { "ok\n" }))
        .route("/readyz", get(readyz))
        .route("/metrics", get(metrics))
        .route("/", get(index))
        .route(
            "/viewer",
            get(|| async { axum::response::Redirect::permanent("/viewer/") }),
        )
        .nest_service("/viewer/", viewer(&app))
        .fallback(not_found)
        .with_state(app)
}

/// The metrics-only router (for a separate metrics address).
pub fn metrics_router(app: Arc<App>) -> Router {
    Router::new()
        .route("/metrics", get(metrics))
        .with_state(app)
}

async fn not_found() -> ApiError {
    ApiError(ServiceError::NotFound(
        "no such route; the API is under /v1/ (docs/service.md)".into(),
    ))
}

async fn readyz(State(app): State<AppState>) -> Response {
    if app.shutting_down.load(std::sync::atomic::Ordering::Relaxed) {
        (StatusCode::SERVICE_UNAVAILABLE, "shutting down\n").into_response()
    } else {
        "ready\n".into_response()
    }
}

async fn metrics(State(app): State<AppState>) -> Response {
    (
        [(
            header::CONTENT_TYPE,
            "text/plain; version=0.0.4; charset=utf-8",
        )],
        app.metrics.render(),
    )
        .into_response()
}

/// The built web viewer's files, or a page saying how to build it.
fn viewer(app: &App) -> axum::routing::MethodRouter {
    let dir = app.config.viewer_dir.clone();
    if dir.join("index.html").is_file() {
        axum::routing::get_service(tower_http::services::ServeDir::new(dir))
    } else {
        let msg = format!(
            "the web viewer is not built ({} has no index.html): run `npm ci && npm run build:viewer` \
             in clients/web, or point --viewer-dir at a build",
            dir.display()
        );
        get(move || async move { (StatusCode::NOT_FOUND, msg).into_response() })
    }
}

async fn index() -> Response {
    (
        [(header::CONTENT_TYPE, "text/html; charset=utf-8")],
        "<!doctype html><title>rigstream</title><h1>rigstream</h1>\
         <p>JSON API under <code>/v1/</code>, WebSocket streams at \
         <code>/v1/scenes/{id}/stream</code>, metrics at <code>/metrics</code>, \
         the viewer at <a href=\"/viewer/\">/viewer/</a>. See docs/service.md.</p>",
    )
        .into_response()
}

async fn create_scene(
    State(app): State<AppState>,
    h: HeaderMap,
    b: Result<Bytes, BytesRejection>,
) -> ApiResult {
    let p = principal(&app, &h)?;
    let req: pb::CreateSceneRequest = body(&app, b, "CreateSceneRequest")?;
    done(&app, app.create_scene(&p, req).await)
}

async fn list_scenes(State(app): State<AppState>, h: HeaderMap) -> ApiResult {
    let p = principal(&app, &h)?;
    done(&app, app.list_scenes(&p))
}

async fn get_scene(State(app): State<AppState>, h: HeaderMap, Path(id): Path<String>) -> ApiResult {
    let p = principal(&app, &h)?;
    done(&app, app.get_scene(&p, &id))
}

async fn delete_scene(
    State(app): State<AppState>,
    h: HeaderMap,
    Path(id): Path<String>,
) -> ApiResult {
    let p = principal(&app, &h)?;
    done(&app, app.delete_scene(&p, &id).await)
}

/// A handler for `POST /v1/scenes/{id}/…` whose JSON body is `$ty` with the scene id taken
/// from the path, answered by `App::$method`.
macro_rules! scene_body_handler {
    ($name:ident, $ty:ident, $method:ident) => {
        async fn $name(
            State(app): State<AppState>,
            h: HeaderMap,
            Path(id): Path<String>,
            b: Result<Bytes, BytesRejection>,
        ) -> ApiResult {
            let p = principal(&app, &h)?;
            let mut req: pb::$ty = body(&app, b, stringify!($ty))?;
            req.scene_id = id;
            done(&app, app.$method(&p, req).await)
        }
    };
}

scene_body_handler!(control_scene, SceneControlRequest, control_scene);
scene_body_handler!(spawn, SpawnCharacterRequest, spawn);
scene_body_handler!(commands, CommandRequest, commands);
scene_body_handler!(run_scenario, RunScenarioRequest, run_scenario);

#[derive(Debug, Deserialize)]
struct TickQuery {
    #[serde(default)]
    tick: u64,
}

async fn scene_state(
    State(app): State<AppState>,
    h: HeaderMap,
    Path(id): Path<String>,
    q: Result<Query<TickQuery>, axum::extract::rejection::QueryRejection>,
) -> ApiResult {
    let p = principal(&app, &h)?;
    let Query(q) =
        q.map_err(|e| counted(&app, ServiceError::InvalidArgument(format!("query: {e}"))))?;
    done(&app, app.scene_state(&p, &id, q.tick).await)
}

async fn despawn(
    State(app): State<AppState>,
    h: HeaderMap,
    Path((id, cid)): Path<(String, String)>,
) -> ApiResult {
    let p = principal(&app, &h)?;
    let character_id = cid.parse().map_err(|_| {
        counted(
            &app,
            ServiceError::InvalidArgument(format!("character id `{cid}` is not a number")),
        )
    })?;
    done(
        &app,
        app.despawn(
            &p,
            pb::DespawnCharacterRequest {
                scene_id: id,
                character_id,
                idempotency_key: String::new(),
            },
        )
        .await,
    )
}

async fn create_ticket(
    State(app): State<AppState>,
    h: HeaderMap,
    Path(id): Path<String>,
) -> ApiResult {
    let p = principal(&app, &h)?;
    done(
        &app,
        app.create_ticket(&p, pb::CreateTicketRequest { scene_id: id }),
    )
}

#[derive(Debug, Deserialize)]
struct UploadQuery {
    name: Option<String>,
    #[serde(default)]
    unit_scale: f32,
}

async fn upload(
    State(app): State<AppState>,
    h: HeaderMap,
    q: Result<Query<UploadQuery>, axum::extract::rejection::QueryRejection>,
    b: Result<Bytes, BytesRejection>,
) -> ApiResult {
    let p = principal(&app, &h)?;
    let Query(q) =
        q.map_err(|e| counted(&app, ServiceError::InvalidArgument(format!("query: {e}"))))?;
    let data = b.map_err(|r| {
        counted(
            &app,
            if r.status() == StatusCode::PAYLOAD_TOO_LARGE {
                ServiceError::TooLarge(format!(
                    "the upload is over the {}-byte limit",
                    app.config.limits.max_upload_bytes
                ))
            } else {
                ServiceError::InvalidArgument(format!("cannot read the upload: {r}"))
            },
        )
    })?;
    let name = q.name.ok_or_else(|| {
        counted(
            &app,
            ServiceError::InvalidArgument("add ?name=<file name> to the upload URL".into()),
        )
    })?;
    done(
        &app,
        app.upload(
            &p,
            pb::UploadAssetRequest {
                name,
                format: String::new(),
                data: data.to_vec(),
                unit_scale: q.unit_scale,
            },
        )
        .await,
    )
}

async fn list_assets(State(app): State<AppState>, h: HeaderMap) -> ApiResult {
    let p = principal(&app, &h)?;
    done(&app, app.list_assets(&p).await)
}

async fn asset_info(
    State(app): State<AppState>,
    h: HeaderMap,
    Path(hash): Path<String>,
) -> ApiResult {
    let p = principal(&app, &h)?;
    done(&app, app.asset(&p, &hash).await)
}

async fn asset_bytes(
    State(app): State<AppState>,
    h: HeaderMap,
    Path(hash): Path<String>,
) -> ApiResult {
    let p = principal(&app, &h)?;
    let (format, bytes) = app
        .asset_bytes(&p, &hash)
        .await
        .map_err(|e| counted(&app, e))?;
    let mime = match format.as_str() {
        "glb" => "model/gltf-binary",
        "gltf" => "model/gltf+json",
        _ => "application/octet-stream",
    };
    Ok(([(header::CONTENT_TYPE, mime)], bytes).into_response())
}

async fn create_tenant(
    State(app): State<AppState>,
    h: HeaderMap,
    b: Result<Bytes, BytesRejection>,
) -> ApiResult {
    let p = principal(&app, &h)?;
    let req: pb::CreateTenantRequest = body(&app, b, "CreateTenantRequest")?;
    done(&app, app.create_tenant(&p, req))
}

async fn create_token(
    State(app): State<AppState>,
    h: HeaderMap,
    Path(id): Path<String>,
    b: Result<Bytes, BytesRejection>,
) -> ApiResult {
    let p = principal(&app, &h)?;
    let mut req: pb::CreateTokenRequest = body(&app, b, "CreateTokenRequest")?;
    req.tenant_id = id;
    done(&app, app.create_token(&p, req))
}

#[derive(Debug, Deserialize)]
struct StreamQuery {
    ticket: Option<String>,
}

async fn stream(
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

type UpgradeResult =
    Result<WebSocketUpgrade, axum::extract::ws::rejection::WebSocketUpgradeRejection>;

/// A WebSocket request's upgrade and query, or the error naming which is wrong.
fn ws_request<Q>(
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

/// Who opens a WebSocket on scene `id`: an allowed Origin (browsers), then a single-use
/// ticket or a bearer token, with view scope on an existing scene.
fn ws_principal(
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
    app.scene(&p, id).map_err(|e| counted(app, e))?;
    Ok(p)
}

async fn close(socket: &mut WebSocket, code: u32, reason: &str) {
    let mut reason = reason.to_owned();
    while reason.len() > 120 {
        reason.pop();
    }
    let _ = socket
        .send(Message::Close(Some(CloseFrame {
            code: code as u16,
            reason: reason.into(),
        })))
        .await;
}

fn client_message(m: &Message) -> Result<Option<pb::ClientMessage>, (u32, String)> {
    match m {
        Message::Binary(b) => pb::ClientMessage::decode(b.as_ref())
            .map(Some)
            .map_err(|e| (close_code::PROTOCOL, format!("not a ClientMessage: {e}"))),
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

async fn serve_socket(app: Arc<App>, p: Principal, scene_id: String, mut socket: WebSocket) {
    // The first message must be `subscribe`.
    let first = tokio::time::timeout(Duration::from_secs(10), socket.recv()).await;
    let req = match first {
        Err(_) => {
            return close(
                &mut socket,
                close_code::PROTOCOL,
                "no subscribe message within 10 s",
            )
            .await;
        }
        Ok(None) => return,
        Ok(Some(Err(e))) => {
            let (c, r) = read_error(&e);
            return close(&mut socket, c, &r).await;
        }
        Ok(Some(Ok(m))) => match client_message(&m) {
            Ok(Some(pb::ClientMessage {
                message: Some(pb::client_message::Message::Subscribe(s)),
            })) => s,
            Ok(_) => {
                return close(
                    &mut socket,
                    close_code::PROTOCOL,
                    "the first message must be `subscribe`",
                )
                .await;
            }
            Err((c, r)) => return close(&mut socket, c, &r).await,
        },
    };
    if !req.scene_id.is_empty() && req.scene_id != scene_id {
        return close(
            &mut socket,
            close_code::BAD_REQUEST,
            "subscribe.scene_id differs from the URL's scene",
        )
        .await;
    }
    let req = pb::SubscribeRequest {
        scene_id: scene_id.clone(),
        ..req
    };
    let (mut sub, _slot) = match app.subscribe(&p, req, "ws").await {
        Ok(s) => s,
        Err(e) => {
            let code = match e {
                ServiceError::QuotaExceeded(_) => close_code::QUOTA,
                ServiceError::NotFound(_) => close_code::SCENE_GONE,
                ServiceError::PermissionDenied(_) | ServiceError::Unauthenticated(_) => {
                    close_code::UNAUTHORIZED
                }
                ServiceError::Unavailable(_) => close_code::GOING_AWAY,
                _ => close_code::BAD_REQUEST,
            };
            return close(&mut socket, code, &e.to_string()).await;
        }
    };
    let bytes = app.metrics.bytes_of("ws");
    let per_s = NonZeroU32::new(app.config.limits.ws_messages_per_s).unwrap_or(NonZeroU32::MIN);
    let burst = NonZeroU32::new(per_s.get().saturating_mul(2)).unwrap_or(per_s);
    let write_timeout = Duration::from_secs_f32(app.config.limits.max_behind_s);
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
    let (mut sink, mut stream) = futures_util::StreamExt::split(socket);
    let (ended_tx, mut ended) = tokio::sync::oneshot::channel::<Option<(u32, String)>>();
    let control = sub.control.clone();
    let app_r = app.clone();
    let reader = tokio::spawn(async move {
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
                app_r.metrics.count_close("rate_limited");
                break Some((
                    close_code::POLICY,
                    "too many messages per second".to_owned(),
                ));
            }
            match client_message(&m) {
                Ok(Some(pb::ClientMessage {
                    message: Some(pb::client_message::Message::Resync(_)),
                })) => control
                    .resync
                    .store(true, std::sync::atomic::Ordering::Relaxed),
                Ok(Some(_)) => {
                    break Some((
                        close_code::PROTOCOL,
                        "already subscribed; only `resync` may follow".to_owned(),
                    ));
                }
                Ok(None) => {}
                Err(e) => break Some(e),
            }
        };
        let _ = ended_tx.send(verdict);
    });
    let close_frame = |code: u32, reason: &str| {
        let mut reason = reason.to_owned();
        while reason.len() > 120 {
            reason.pop();
        }
        Message::Close(Some(CloseFrame {
            code: code as u16,
            reason: reason.into(),
        }))
    };
    loop {
        tokio::select! {
            batch = sub.rx.recv() => {
                let Some(batch) = batch else { break };
                let send = async {
                    for m in &batch {
                        let b = m.encode_to_vec();
                        bytes.inc_by(b.len() as u64);
                        sink.feed(Message::Binary(b.into())).await?;
                    }
                    sink.flush().await
                };
                match tokio::time::timeout(write_timeout, send).await {
                    Ok(Ok(())) => {}
                    Ok(Err(_)) => {
                        reader.abort();
                        return;
                    }
                    Err(_) => {
                        app.metrics.count_close("write_timeout");
                        reader.abort();
                        return;
                    }
                }
            }
            verdict = &mut ended => {
                if let Ok(Some((code, reason))) = verdict {
                    let _ = sink.send(close_frame(code, &reason)).await;
                }
                return;
            }
        }
    }
    reader.abort();
    match sub.control.close_reason() {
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

type FrameQueryResult =
    Result<Query<crate::render::FrameQuery>, axum::extract::rejection::QueryRejection>;

async fn frame_png(
    State(app): State<AppState>,
    h: HeaderMap,
    Path(id): Path<String>,
    q: FrameQueryResult,
) -> ApiResult {
    frame(app, h, id, q, pb::ImageFormat::Png).await
}

async fn frame_jpg(
    State(app): State<AppState>,
    h: HeaderMap,
    Path(id): Path<String>,
    q: FrameQueryResult,
) -> ApiResult {
    frame(app, h, id, q, pb::ImageFormat::Jpeg).await
}

async fn frame(
    app: AppState,
    h: HeaderMap,
    id: String,
    q: FrameQueryResult,
    format: pb::ImageFormat,
) -> ApiResult {
    let p = principal(&app, &h)?;
    let Query(q) =
        q.map_err(|e| counted(&app, ServiceError::InvalidArgument(format!("query: {e}"))))?;
    let req = q.to_request(&id, format).map_err(|e| counted(&app, e))?;
    let r = app
        .render_frame(&p, req)
        .await
        .map_err(|e| counted(&app, e))?;
    app.metrics.count_call("OK");
    let mime = if format == pb::ImageFormat::Jpeg {
        "image/jpeg"
    } else {
        "image/png"
    };
    Ok((
        [
            (header::CONTENT_TYPE, mime.to_owned()),
            (
                header::HeaderName::from_static("x-rigstream-tick"),
                r.tick.to_string(),
            ),
            (header::CACHE_CONTROL, "no-store".to_owned()),
        ],
        r.image,
    )
        .into_response())
}

/// A stream of rendered frames (each binary message one `RenderResponse`): rendered at the
/// asked rate; while the client has not taken the last frame, frames are skipped (counted in
/// `skipped`), and a client behind for longer than `max_behind_s` is closed with 4001.
async fn frame_stream(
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
                let code = match e {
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
