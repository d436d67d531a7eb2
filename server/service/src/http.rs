//! The HTTP adapter (axum): the JSON control API under `/v1/` in the canonical proto3 JSON
//! mapping, WebSocket streaming, health, readiness and metrics. Errors are one JSON shape,
//! `{"error": {"code", "status", "message"}}`.

use std::sync::Arc;

use axum::Router;
use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::{DefaultBodyLimit, Path, Query, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::{delete, get, post};
use rigstream_proto::v1 as pb;
use serde::Deserialize;
use serde::de::DeserializeOwned;
use tower_http::decompression::RequestDecompressionLayer;

use crate::app::App;
use crate::auth::Principal;
use crate::error::ServiceError;

/// The routers' state.
pub(crate) type AppState = Arc<App>;

/// An error response in the one JSON shape.
pub(crate) struct ApiError(ServiceError);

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

/// A route's answer.
pub(crate) type ApiResult = Result<Response, ApiError>;

fn json<T: serde::Serialize>(app: &App, v: &T) -> ApiResult {
    app.metrics.count_call("OK");
    let value = serde_json::to_value(v)
        .map_err(|e| ServiceError::Internal(format!("response encoding: {e}")))?;
    Ok(axum::Json(value).into_response())
}

/// The bearer token's principal.
pub(crate) fn principal(app: &App, headers: &HeaderMap) -> Result<Principal, ApiError> {
    let h = headers
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok());
    let p = app.auth.verify_header(h).map_err(|e| counted(app, e))?;
    app.auth.check_rate(&p).map_err(|e| counted(app, e))?;
    Ok(p)
}

/// Counts a refused call by its status.
pub(crate) fn counted(app: &App, e: ServiceError) -> ApiError {
    app.metrics.count_call(e.status_name());
    ApiError(e)
}

pub(crate) fn body<T: DeserializeOwned + Default>(
    app: &App,
    b: Result<Bytes, BytesRejection>,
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
    rigstream_api::parse_json_body(&b).map_err(|e| counted(app, e.into()))
}

pub(crate) fn done<T: serde::Serialize>(app: &App, r: Result<T, ServiceError>) -> ApiResult {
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
        .route("/v1/scenes/{id}/stream", get(crate::ws::stream))
        .route("/v1/scenes/{id}/live", get(crate::ws_live::live))
        .route(
            "/v1/scenes/{id}/frame.png",
            frame_route(pb::ImageFormat::Png),
        )
        .route(
            "/v1/scenes/{id}/frame.jpg",
            frame_route(pb::ImageFormat::Jpeg),
        )
        .route("/v1/scenes/{id}/frames", get(crate::ws::frame_stream))
        .route("/v1/assets", get(list_assets))
        .route("/v1/assets/{hash}", get(asset_bytes))
        .route("/v1/assets/{hash}/info", get(asset_info))
        .merge(crate::http_takes::routes())
        .route("/v1/tenants", post(create_tenant))
        .route("/v1/tenants/{id}/tokens", post(create_token))
        .layer(DefaultBodyLimit::max(limits.max_request_bytes));
    let upload = Router::new()
        .route("/v1/assets", post(upload))
        .layer(DefaultBodyLimit::max(limits.max_upload_bytes))
        // Before the body is read: the token, then a place in the uploads' budget.
        .route_layer(axum::middleware::from_fn_with_state(
            app.clone(),
            admit_upload,
        ));
    Router::new()
        .merge(control)
        .merge(upload)
        // Outside the body limits: the limits count decompressed bytes, so a small gzip
        // that expands past them is refused (413) without being inflated into memory.
        .layer(RequestDecompressionLayer::new())
        // The decompression layer refuses an encoding it lacks with an empty 415.
        .layer(axum::middleware::map_response(unsupported_encoding_as_json))
        // A body that stops sending is cut (its handler answers 400).
        .layer(tower_http::timeout::RequestBodyTimeoutLayer::new(
            std::time::Duration::from_secs(u64::from(limits.body_read_timeout_s)),
        ))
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

/// An upload's admission, before its body is read: the bearer token (401 without reading
/// the body), the declared size (413 past `max_upload_bytes`), then a place in the uploads'
/// bytes-in-flight budget (503 with `Retry-After` while it is taken), held until the upload
/// is answered. A body without a length, or compressed, counts as `max_upload_bytes`.
async fn admit_upload(
    State(app): State<AppState>,
    req: axum::extract::Request,
    next: axum::middleware::Next,
) -> Response {
    let h = req.headers();
    let token = h.get(header::AUTHORIZATION).and_then(|v| v.to_str().ok());
    if let Err(e) = app.auth.verify_header(token) {
        return counted(&app, e).into_response();
    }
    let max = app.config.limits.max_upload_bytes as u64;
    let declared = if h.contains_key(header::CONTENT_ENCODING) {
        None
    } else {
        h.get(header::CONTENT_LENGTH)
            .and_then(|v| v.to_str().ok()?.parse::<u64>().ok())
    };
    if declared.is_some_and(|n| n > max) {
        let e = ServiceError::TooLarge(format!("the upload is over the {max}-byte limit"));
        return counted(&app, e).into_response();
    }
    let permit = match app.uploads.try_admit(declared.unwrap_or(max)) {
        Ok(p) => p,
        Err(e) => {
            let mut r = counted(&app, e).into_response();
            r.headers_mut()
                .insert(header::RETRY_AFTER, header::HeaderValue::from_static("1"));
            return r;
        }
    };
    let r = next.run(req).await;
    drop(permit);
    r
}

/// An empty 415 (a `Content-Encoding` other than gzip or identity) in the one JSON error
/// shape, saying what to send.
async fn unsupported_encoding_as_json(r: Response) -> Response {
    let empty = r
        .headers()
        .get(header::CONTENT_LENGTH)
        .is_none_or(|l| l == "0");
    if r.status() != StatusCode::UNSUPPORTED_MEDIA_TYPE || !empty {
        return r;
    }
    let body = serde_json::json!({
        "error": {
            "code": 415,
            "status": "INVALID_ARGUMENT",
            "message": "unsupported Content-Encoding: send the body gzip-encoded or uncompressed",
        }
    });
    (StatusCode::UNSUPPORTED_MEDIA_TYPE, axum::Json(body)).into_response()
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
    } else if let Some(why) = app.store.unwritable() {
        (StatusCode::SERVICE_UNAVAILABLE, format!("store: {why}\n")).into_response()
    } else if let Some(why) = app.role.as_ref().and_then(|r| r.not_ready()) {
        (StatusCode::SERVICE_UNAVAILABLE, format!("{why}\n")).into_response()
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
    let req: pb::CreateSceneRequest = body(&app, b)?;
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
            let mut req: pb::$ty = body(&app, b)?;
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
                // The body's own buffer when it is the only reference (no second copy
                // of an upload of up to `max_upload_bytes`).
                data: Vec::from(data),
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
    let req: pb::CreateTenantRequest = body(&app, b)?;
    done(&app, app.create_tenant(&p, req))
}

async fn create_token(
    State(app): State<AppState>,
    h: HeaderMap,
    Path(id): Path<String>,
    b: Result<Bytes, BytesRejection>,
) -> ApiResult {
    let p = principal(&app, &h)?;
    let mut req: pb::CreateTokenRequest = body(&app, b)?;
    req.tenant_id = id;
    done(&app, app.create_token(&p, req))
}

/// A frame route's query, or why it does not parse.
pub(crate) type FrameQueryResult =
    Result<Query<crate::render::FrameQuery>, axum::extract::rejection::QueryRejection>;

/// `GET /v1/scenes/{id}/frame.{png,jpg}`: one server-rendered frame in `format`.
fn frame_route(format: pb::ImageFormat) -> axum::routing::MethodRouter<AppState> {
    get(
        move |State(app): State<AppState>,
              h: HeaderMap,
              Path(id): Path<String>,
              q: FrameQueryResult| frame(app, h, id, q, format),
    )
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
