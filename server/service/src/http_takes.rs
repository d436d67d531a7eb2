//! The JSON API's routes for takes: mocap bakes (`POST /v1/mocap/bake`), a take's markers,
//! and its review room's tickets and WebSocket.

use axum::Router;
use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::{Path, State};
use axum::http::HeaderMap;
use axum::routing::{delete, get, post};

use crate::http::{ApiResult, AppState, body, done, principal};

/// The routes, merged into the control router (its body limit applies).
pub(crate) fn routes() -> Router<AppState> {
    Router::new()
        .route("/v1/mocap/bake", post(bake_mocap))
        .route(
            "/v1/assets/{hash}/markers",
            get(list_markers).post(add_marker),
        )
        .route("/v1/assets/{hash}/markers/{mid}", delete(delete_marker))
        .route("/v1/reviews/{hash}/tickets", post(review_ticket))
        .route("/v1/reviews/{hash}/ws", get(crate::ws::review))
}

async fn list_markers(
    State(app): State<AppState>,
    h: HeaderMap,
    Path(hash): Path<String>,
) -> ApiResult {
    let p = principal(&app, &h)?;
    done(
        &app,
        app.list_markers(&p, &hash)
            .await
            .map(|m| serde_json::json!({ "markers": m })),
    )
}

async fn add_marker(
    State(app): State<AppState>,
    h: HeaderMap,
    Path(hash): Path<String>,
    b: Result<Bytes, BytesRejection>,
) -> ApiResult {
    let p = principal(&app, &h)?;
    let m: crate::markers::NewMarker = body(&app, b)?;
    done(&app, app.add_marker(&p, &hash, m).await)
}

async fn delete_marker(
    State(app): State<AppState>,
    h: HeaderMap,
    Path((hash, mid)): Path<(String, i64)>,
) -> ApiResult {
    let p = principal(&app, &h)?;
    done(
        &app,
        app.delete_marker(&p, &hash, mid)
            .await
            .map(|()| serde_json::json!({})),
    )
}

/// A single-use ticket for a take's review room (the browser's WebSocket cannot send a
/// bearer header).
async fn review_ticket(
    State(app): State<AppState>,
    h: HeaderMap,
    Path(hash): Path<String>,
) -> ApiResult {
    let p = principal(&app, &h)?;
    let r = async {
        p.require(crate::auth::Scope::View)?;
        let (a, t, hh) = (app.clone(), p.tenant_id.clone(), hash.clone());
        crate::app::blocking(move || a.library.get(&t, &hh).map(|_| ())).await?;
        let (ticket, _) = app.auth.create_ticket(&p, &format!("review:{hash}"))?;
        Ok(serde_json::json!({ "ticket": ticket }))
    }
    .await;
    done(&app, r)
}

async fn bake_mocap(
    State(app): State<AppState>,
    h: HeaderMap,
    b: Result<Bytes, BytesRejection>,
) -> ApiResult {
    let p = principal(&app, &h)?;
    let req: crate::mocap::BakeRequest = body(&app, b)?;
    done(&app, app.bake_mocap(&p, req).await)
}
