//! Live pushes over WebSocket (`GET /v1/scenes/{id}/live`), for sources that cannot open a
//! gRPC client stream (a page capturing from a webcam): each binary message is one
//! `PushPosesRequest` (the scene is the URL's; the first names the character and carries
//! `start`), admitted and applied as [`App::live_push`] does for `LiveService.PushPoses`,
//! and answered with the stream's `PushPosesResponse` so far. The first refusal closes the
//! socket with its close code and a reason naming the field; what came before stays
//! recorded.

use std::sync::Arc;

use axum::extract::ws::{Message, WebSocket};
use axum::extract::{Path, Query, State};
use axum::http::HeaderMap;
use futures_util::{SinkExt, StreamExt};
use prost::Message as _;
use rigstream_proto::v1 as pb;

use crate::app::App;
use crate::auth::Principal;
use crate::error::ServiceError;
use crate::http::{ApiResult, AppState, counted};
use crate::live::LivePush;
use crate::scene::close_code;
use crate::ws::{StreamQuery, UpgradeResult, close_frame, ws_caller, ws_request};

/// `GET /v1/scenes/{id}/live`: the push socket's upgrade (a bearer token, or a ticket for
/// the scene; control scope is checked with the first message).
pub(crate) async fn live(
    State(app): State<AppState>,
    h: HeaderMap,
    Path(id): Path<String>,
    q: Result<Query<StreamQuery>, axum::extract::rejection::QueryRejection>,
    ws: UpgradeResult,
) -> ApiResult {
    let (ws, Query(q)) = ws_request(&app, ws, q)?;
    let p = ws_caller(&app, &h, &id, q.ticket.as_deref())?;
    app.scene(&p, &id).map_err(|e| counted(&app, e))?;
    let limit = app.config.limits.live_message_bytes;
    let ws = ws.max_message_size(limit).max_frame_size(limit);
    let app2 = app.clone();
    Ok(ws.on_upgrade(move |socket| serve(app2, p, id, socket)))
}

/// The close code of a refused push message (a rate or quota refusal is 4429).
fn refusal(e: &ServiceError) -> (u32, String) {
    let code = match e {
        ServiceError::RateLimited(_) => close_code::QUOTA,
        e => e.close_code(),
    };
    (code, format!("{}: {e}", e.status_name()))
}

/// One message of the socket: decoded, the URL's scene filled in, pushed.
async fn push_one(
    app: &App,
    p: &Principal,
    push: &mut LivePush,
    scene_id: &str,
    m: Message,
) -> Result<Option<pb::PushPosesResponse>, (u32, String)> {
    let bytes = match m {
        Message::Binary(b) => b,
        Message::Text(_) => {
            return Err((
                close_code::PROTOCOL,
                "send binary protobuf PushPosesRequest frames, not text".into(),
            ));
        }
        _ => return Ok(None),
    };
    let mut req = pb::PushPosesRequest::decode(bytes.as_ref()).map_err(|e| {
        (
            close_code::PROTOCOL,
            format!(
                "INVALID_ARGUMENT: not a PushPosesRequest ({e}); the samples before it are recorded"
            ),
        )
    })?;
    if !req.scene_id.is_empty() && req.scene_id != scene_id {
        return Err(refusal(&ServiceError::InvalidArgument(format!(
            "scene_id `{}` is not this socket's scene `{scene_id}`",
            req.scene_id
        ))));
    }
    req.scene_id = scene_id.to_owned();
    app.live_push(p, push, req).await.map_err(|e| refusal(&e))?;
    Ok(Some(push.reply()))
}

/// The socket until the client closes it or a message is refused.
async fn serve(app: Arc<App>, p: Principal, scene_id: String, socket: WebSocket) {
    let (mut tx, mut rx) = socket.split();
    let mut push = LivePush::default();
    while let Some(m) = rx.next().await {
        let m = match m {
            Ok(m) => m,
            Err(e) => {
                let why = (close_code::TOO_BIG, format!("OUT_OF_RANGE: {e}"));
                let _ = tx.send(close_frame(why.0, &why.1)).await;
                return;
            }
        };
        if matches!(m, Message::Close(_)) {
            break;
        }
        match push_one(&app, &p, &mut push, &scene_id, m).await {
            Ok(Some(reply)) => {
                if tx
                    .send(Message::Binary(reply.encode_to_vec().into()))
                    .await
                    .is_err()
                {
                    return;
                }
            }
            Ok(None) => {}
            Err((code, reason)) => {
                let _ = tx.send(close_frame(code, &reason)).await;
                return;
            }
        }
    }
    let _ = app.live_finish(&mut push).await;
    let _ = tx.send(close_frame(1000, "done")).await;
}
