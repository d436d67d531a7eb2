//! The gate every rigstream gRPC call passes before tonic decodes its message: the bearer
//! token is checked first (a tokenless call is refused without a byte of its body read),
//! then the one request message is read within the size limit and the body-read timeout
//! (every rigstream method takes one message; a second one refuses the call, and the
//! unread rest of the stream is reset), an upload is admitted under the bytes-in-flight
//! budget by the length its message's prefix declares, and a message tonic cannot decode is
//! answered INVALID_ARGUMENT rather than tonic's INTERNAL. `StreamService/Watch` (and
//! `LiveService/PushPoses`, its rate held by `crate::live::LivePush`) is a
//! client-streaming method: after its token its body passes as it comes, each message held
//! to `max_request_bytes` by tonic's decoder and the stream's own message-rate cap
//! ([`crate::grpc::Grpc::watch`]). Health and reflection pass as they are.

use std::convert::Infallible;
use std::sync::Arc;
use std::task::{Context, Poll};
use std::time::Duration;

use http_body_util::BodyExt;
use prost::bytes::{Bytes, BytesMut};
use tonic::body::Body;
use tonic::codegen::{BoxFuture, Service, http};

use crate::admission::UploadPermit;
use crate::app::App;
use crate::error::ServiceError;

/// The method whose message is an upload (its own size limit, and admission).
const UPLOAD_PATH: &str = "/rigstream.v1.ControlService/UploadAsset";

/// The bidirectional method, whose body is a stream of messages.
const WATCH_PATH: &str = "/rigstream.v1.StreamService/Watch";

/// The live push method, a client stream (its messages held to `live_message_bytes` by
/// tonic's decoder, its rate by [`crate::live::LivePush`]).
const PUSH_PATH: &str = "/rigstream.v1.LiveService/PushPoses";

/// The gRPC message prefix: a compression flag and a big-endian length.
const PREFIX: usize = 5;

/// The layer that puts a [`GrpcGate`] in front of the gRPC routes.
#[derive(Debug, Clone)]
pub struct GrpcGateLayer {
    app: Arc<App>,
}

impl GrpcGateLayer {
    /// Over the app (its auth, limits and upload budget).
    pub fn new(app: Arc<App>) -> Self {
        Self { app }
    }
}

impl<S> tower::Layer<S> for GrpcGateLayer {
    type Service = GrpcGate<S>;

    fn layer(&self, inner: S) -> GrpcGate<S> {
        GrpcGate {
            inner,
            app: self.app.clone(),
        }
    }
}

/// See the module docs.
#[derive(Debug, Clone)]
pub struct GrpcGate<S> {
    inner: S,
    app: Arc<App>,
}

impl<S> Service<http::Request<Body>> for GrpcGate<S>
where
    S: Service<http::Request<Body>, Response = http::Response<Body>, Error = Infallible>
        + Clone
        + Send
        + 'static,
    S::Future: Send + 'static,
{
    type Response = http::Response<Body>;
    type Error = Infallible;
    type Future = BoxFuture<Self::Response, Self::Error>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, req: http::Request<Body>) -> Self::Future {
        // The clone that was made ready is the one that serves this call.
        let fresh = self.inner.clone();
        let mut inner = std::mem::replace(&mut self.inner, fresh);
        if !req.uri().path().starts_with("/rigstream.v1.") {
            return Box::pin(inner.call(req));
        }
        let app = self.app.clone();
        Box::pin(async move {
            let (req, permit) = match admit(&app, req).await {
                Ok(r) => r,
                Err(e) => {
                    app.metrics.count_call(e.status_name());
                    return Ok(e.to_status().into_http());
                }
            };
            let resp = inner.call(req).await?;
            drop(permit);
            Ok(decode_error_as_invalid_argument(&app, resp))
        })
    }
}

/// The token, then the message read whole: the request to hand to tonic, and the upload's
/// place in the budget (held until the call is answered).
async fn admit(
    app: &App,
    req: http::Request<Body>,
) -> Result<(http::Request<Body>, Option<UploadPermit>), ServiceError> {
    let token = req
        .headers()
        .get("authorization")
        .and_then(|v| v.to_str().ok());
    app.auth.verify_header(token)?;
    if req.uri().path() == WATCH_PATH || req.uri().path() == PUSH_PATH {
        return Ok((req, None));
    }
    let l = &app.config.limits;
    let upload = req.uri().path() == UPLOAD_PATH;
    let limit = if upload {
        l.max_upload_bytes + (64 << 10)
    } else {
        l.max_request_bytes
    };
    let (parts, body) = req.into_parts();
    let within = Duration::from_secs(u64::from(l.body_read_timeout_s));
    let (message, permit) = tokio::time::timeout(within, read_one(app, body, limit, upload))
        .await
        .map_err(|_| {
            ServiceError::InvalidArgument(format!(
                "the request message did not arrive within {} s \
                 (limits.body_read_timeout_s); send it whole",
                l.body_read_timeout_s
            ))
        })??;
    let body = Body::new(http_body_util::Full::new(message));
    Ok((http::Request::from_parts(parts, body), permit))
}

/// Reads the body to its end, refusing a message over `limit` at its prefix (before its
/// bytes are read) and any byte past the first message.
async fn read_one(
    app: &App,
    mut body: Body,
    limit: usize,
    upload: bool,
) -> Result<(Bytes, Option<UploadPermit>), ServiceError> {
    let mut buf = BytesMut::new();
    let mut whole = None;
    let mut permit = None;
    while let Some(frame) = body.frame().await {
        let frame = frame.map_err(|e| {
            ServiceError::InvalidArgument(format!("cannot read the request: {}", e.message()))
        })?;
        let Ok(data) = frame.into_data() else {
            continue;
        };
        buf.extend_from_slice(&data);
        if whole.is_none() && buf.len() >= PREFIX {
            let len = u32::from_be_bytes([buf[1], buf[2], buf[3], buf[4]]) as usize;
            if len > limit {
                return Err(ServiceError::TooLarge(format!(
                    "the request message is {len} bytes, over the {limit}-byte limit"
                )));
            }
            if upload {
                permit = Some(app.uploads.try_admit(len as u64)?);
            }
            whole = Some(PREFIX + len);
            buf.reserve((PREFIX + len).saturating_sub(buf.len()));
        }
        if whole.is_some_and(|w| buf.len() > w) {
            return Err(ServiceError::InvalidArgument(
                "one request message per call: the stream was reset after a second one".into(),
            ));
        }
    }
    Ok((buf.freeze(), permit))
}

/// tonic answers a message it cannot decode with INTERNAL (`failed to decode Protobuf
/// message`, in a trailers-only response); the client sent it, so INVALID_ARGUMENT.
fn decode_error_as_invalid_argument(
    app: &App,
    mut resp: http::Response<Body>,
) -> http::Response<Body> {
    let h = resp.headers();
    let decode = h.get("grpc-status").is_some_and(|s| s == "13")
        && h.get("grpc-message")
            .and_then(|m| m.to_str().ok())
            .is_some_and(|m| m.starts_with("failed%20to%20decode%20Protobuf%20message"));
    if decode {
        app.metrics.count_call("INVALID_ARGUMENT");
        resp.headers_mut()
            .insert("grpc-status", http::HeaderValue::from_static("3"));
    }
    resp
}
