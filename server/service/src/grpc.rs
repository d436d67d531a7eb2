//! The gRPC adapter: ControlService, StreamService and RenderService over [`App`], plus the standard health
//! and reflection services. StreamService is served by [`crate::grpc_stream::StreamServer`], which
//! writes the scene's encoded messages as they are.

use std::sync::Arc;
use std::time::Duration;

use rigstream_proto::v1 as pb;
use rigstream_proto::v1::control_service_server::ControlService;
use rigstream_proto::v1::live_service_server::LiveService;
use rigstream_proto::v1::render_service_server::RenderService;
use tonic::{Request, Response, Status};

use crate::app::App;
use crate::auth::Principal;
use crate::error::ServiceError;
use crate::grpc_stream::{Encoded, EncodedStream};

/// Both rigstream services.
#[derive(Debug, Clone)]
pub struct Grpc {
    app: Arc<App>,
}

impl Grpc {
    /// Over the app.
    pub fn new(app: Arc<App>) -> Self {
        Self { app }
    }

    fn principal<T>(&self, r: &Request<T>) -> Result<Principal, Status> {
        let header = r
            .metadata()
            .get("authorization")
            .and_then(|v| v.to_str().ok());
        let p = self
            .app
            .auth
            .verify_header(header)
            .map_err(|e| self.count(e))?;
        self.app.auth.check_rate(&p).map_err(|e| self.count(e))?;
        Ok(p)
    }

    fn count(&self, e: ServiceError) -> Status {
        self.app.metrics.count_call(e.status_name());
        e.to_status()
    }

    fn done<T>(&self, r: Result<T, ServiceError>) -> Result<Response<T>, Status> {
        match r {
            Ok(v) => {
                self.app.metrics.count_call("OK");
                Ok(Response::new(v))
            }
            Err(e) => Err(self.count(e)),
        }
    }
}

#[tonic::async_trait]
impl ControlService for Grpc {
    async fn create_scene(
        &self,
        r: Request<pb::CreateSceneRequest>,
    ) -> Result<Response<pb::Scene>, Status> {
        let p = self.principal(&r)?;
        self.done(self.app.create_scene(&p, r.into_inner()).await)
    }

    async fn list_scenes(
        &self,
        r: Request<pb::ListScenesRequest>,
    ) -> Result<Response<pb::ListScenesResponse>, Status> {
        let p = self.principal(&r)?;
        self.done(self.app.list_scenes(&p))
    }

    async fn get_scene(&self, r: Request<pb::SceneRef>) -> Result<Response<pb::Scene>, Status> {
        let p = self.principal(&r)?;
        self.done(self.app.get_scene(&p, &r.get_ref().scene_id))
    }

    async fn delete_scene(&self, r: Request<pb::SceneRef>) -> Result<Response<pb::Ack>, Status> {
        let p = self.principal(&r)?;
        self.done(self.app.delete_scene(&p, &r.get_ref().scene_id).await)
    }

    async fn control_scene(
        &self,
        r: Request<pb::SceneControlRequest>,
    ) -> Result<Response<pb::Ack>, Status> {
        let p = self.principal(&r)?;
        self.done(self.app.control_scene(&p, r.into_inner()).await)
    }

    async fn get_scene_state(
        &self,
        r: Request<pb::SceneRef>,
    ) -> Result<Response<pb::SceneState>, Status> {
        let p = self.principal(&r)?;
        let q = r.into_inner();
        self.done(self.app.scene_state(&p, &q.scene_id, q.tick).await)
    }

    async fn spawn_character(
        &self,
        r: Request<pb::SpawnCharacterRequest>,
    ) -> Result<Response<pb::SpawnCharacterResponse>, Status> {
        let p = self.principal(&r)?;
        self.done(self.app.spawn(&p, r.into_inner()).await)
    }

    async fn despawn_character(
        &self,
        r: Request<pb::DespawnCharacterRequest>,
    ) -> Result<Response<pb::Ack>, Status> {
        let p = self.principal(&r)?;
        self.done(self.app.despawn(&p, r.into_inner()).await)
    }

    async fn send_commands(
        &self,
        r: Request<pb::CommandRequest>,
    ) -> Result<Response<pb::Ack>, Status> {
        let p = self.principal(&r)?;
        self.done(self.app.commands(&p, r.into_inner()).await)
    }

    async fn run_scenario(
        &self,
        r: Request<pb::RunScenarioRequest>,
    ) -> Result<Response<pb::Ack>, Status> {
        let p = self.principal(&r)?;
        self.done(self.app.run_scenario(&p, r.into_inner()).await)
    }

    async fn upload_asset(
        &self,
        r: Request<pb::UploadAssetRequest>,
    ) -> Result<Response<pb::AssetInfo>, Status> {
        let p = self.principal(&r)?;
        self.done(self.app.upload(&p, r.into_inner()).await)
    }

    async fn get_asset(&self, r: Request<pb::AssetRef>) -> Result<Response<pb::AssetInfo>, Status> {
        let p = self.principal(&r)?;
        self.done(self.app.asset(&p, &r.get_ref().hash).await)
    }

    async fn list_assets(
        &self,
        r: Request<pb::ListAssetsRequest>,
    ) -> Result<Response<pb::ListAssetsResponse>, Status> {
        let p = self.principal(&r)?;
        self.done(self.app.list_assets(&p).await)
    }

    async fn create_tenant(
        &self,
        r: Request<pb::CreateTenantRequest>,
    ) -> Result<Response<pb::Tenant>, Status> {
        let p = self.principal(&r)?;
        self.done(self.app.create_tenant(&p, r.into_inner()))
    }

    async fn create_token(
        &self,
        r: Request<pb::CreateTokenRequest>,
    ) -> Result<Response<pb::Token>, Status> {
        let p = self.principal(&r)?;
        self.done(self.app.create_token(&p, r.into_inner()))
    }

    async fn create_ticket(
        &self,
        r: Request<pb::CreateTicketRequest>,
    ) -> Result<Response<pb::Ticket>, Status> {
        let p = self.principal(&r)?;
        self.done(self.app.create_ticket(&p, r.into_inner()))
    }
}

/// The gRPC status that ends a stream the server closed.
fn close_status(c: &pb::Close) -> Status {
    use crate::scene::close_code as cc;
    let code = match c.code {
        cc::GOING_AWAY => tonic::Code::Unavailable,
        cc::FELL_BEHIND => tonic::Code::ResourceExhausted,
        cc::SCENE_GONE => tonic::Code::NotFound,
        _ => tonic::Code::Aborted,
    };
    Status::new(code, c.reason.clone())
}

impl Grpc {
    /// StreamService's `Subscribe`: the acknowledgement, then every batch the scene queues
    /// (already encoded), then the close reason, if the server ended the stream.
    pub(crate) async fn subscribe(
        &self,
        r: Request<pb::SubscribeRequest>,
    ) -> Result<Response<EncodedStream>, Status> {
        let p = self.principal(&r)?;
        let (sub, slot) = self
            .app
            .subscribe(&p, r.into_inner(), "grpc")
            .await
            .map_err(|e| self.count(e))?;
        let bytes = self.app.metrics.bytes_of("grpc");
        let stream = async_stream(move |tx| async move {
            let _slot = slot;
            write_subscription(sub, &bytes, &tx).await;
        });
        Ok(Response::new(stream))
    }

    /// StreamService's `Watch`: the first message must be `subscribe` (within 10 s), then
    /// the stream is `Subscribe`'s while the client's `view` and `resync` messages are read
    /// beside it, at most `ws_messages_per_s` a second (a burst of twice that) as on the
    /// WebSocket: past it the call ends RESOURCE_EXHAUSTED. A refused view gets a
    /// `ViewRejected` in the stream, which goes on with the last valid view.
    pub(crate) async fn watch(
        &self,
        r: Request<tonic::Streaming<pb::WatchRequest>>,
    ) -> Result<Response<EncodedStream>, Status> {
        let p = self.principal(&r)?;
        let mut incoming = r.into_inner();
        let first = tokio::time::timeout(Duration::from_secs(10), incoming.message()).await;
        let bad = |m: &str| self.count(ServiceError::InvalidArgument(m.to_owned()));
        let req = match first {
            Err(_) => return Err(bad("no subscribe message within 10 s")),
            Ok(Err(status)) => return Err(status),
            Ok(Ok(Some(pb::WatchRequest {
                message: Some(pb::watch_request::Message::Subscribe(s)),
            }))) => s,
            Ok(Ok(_)) => return Err(bad("the first message must be `subscribe`")),
        };
        let (sub, slot) = self
            .app
            .subscribe(&p, req, "grpc")
            .await
            .map_err(|e| self.count(e))?;
        let bytes = self.app.metrics.bytes_of("grpc");
        let app = self.app.clone();
        let stream = async_stream(move |tx| async move {
            let _slot = slot;
            let reader = tokio::spawn(read_watch(app, incoming, sub.control.clone(), tx.clone()));
            write_subscription(sub, &bytes, &tx).await;
            reader.abort();
        });
        Ok(Response::new(stream))
    }
}

/// A subscription's messages into a gRPC stream: the acknowledgement, every batch the
/// scene queues (already encoded), then the close reason, if the server ended the stream.
async fn write_subscription(
    mut sub: crate::scene::Subscription,
    bytes: &prometheus_client::metrics::counter::Counter,
    tx: &tokio::sync::mpsc::Sender<Result<Encoded, Status>>,
) {
    let ack = pb::ServerMessage {
        message: Some(pb::server_message::Message::Ack(sub.ack.clone())),
    };
    if tx.send(Ok(Encoded::from(&ack))).await.is_err() {
        return;
    }
    while let Some(batch) = sub.rx.recv().await {
        for m in batch {
            bytes.inc_by(m.len() as u64);
            if tx.send(Ok(Encoded(m))).await.is_err() {
                return;
            }
        }
    }
    if let Some(c) = sub.control.close_reason() {
        let close = pb::ServerMessage {
            message: Some(pb::server_message::Message::Close(c.clone())),
        };
        let _ = tx.send(Ok(Encoded::from(&close))).await;
        let _ = tx.send(Err(close_status(&c))).await;
    }
}

/// A `Watch` call's client messages after `subscribe`: views offered to the subscription
/// (a refusal's `ViewRejected` written into the stream), resyncs flagged; a second
/// `subscribe` or a rate past the cap ends the call with its status. The client closing
/// its side leaves the stream running.
async fn read_watch(
    app: Arc<App>,
    mut incoming: tonic::Streaming<pb::WatchRequest>,
    control: Arc<crate::scene::SubControl>,
    tx: tokio::sync::mpsc::Sender<Result<Encoded, Status>>,
) {
    use governor::{Quota, RateLimiter};
    use std::num::NonZeroU32;
    let per_s = NonZeroU32::new(app.config.limits.ws_messages_per_s).unwrap_or(NonZeroU32::MIN);
    let burst = NonZeroU32::new(per_s.get().saturating_mul(2)).unwrap_or(per_s);
    let limiter = RateLimiter::direct(Quota::per_second(per_s).allow_burst(burst));
    let status = loop {
        let m = match incoming.message().await {
            Ok(Some(m)) => m,
            Ok(None) => return,
            Err(status) => break status,
        };
        if limiter.check().is_err() {
            app.metrics.count_close("rate_limited");
            break Status::resource_exhausted("too many messages per second");
        }
        match m.message {
            Some(pb::watch_request::Message::View(v)) => {
                if let Err(r) = control.offer_view(&v) {
                    app.metrics.views_rejected.inc();
                    let m = pb::ServerMessage {
                        message: Some(pb::server_message::Message::ViewRejected(r)),
                    };
                    if tx.send(Ok(Encoded::from(&m))).await.is_err() {
                        return;
                    }
                }
            }
            Some(pb::watch_request::Message::Resync(_)) => {
                control
                    .resync
                    .store(true, std::sync::atomic::Ordering::Relaxed);
            }
            Some(pb::watch_request::Message::Subscribe(_)) | None => {
                break Status::invalid_argument(
                    "already subscribed; only `view` and `resync` may follow",
                );
            }
        }
    };
    let _ = tx.send(Err(status)).await;
}

#[tonic::async_trait]
impl LiveService for Grpc {
    /// Each message admitted and applied as it comes ([`App::live_push`]); the first
    /// refusal ends the call with its status, and what came before it stays recorded.
    async fn push_poses(
        &self,
        r: Request<tonic::Streaming<pb::PushPosesRequest>>,
    ) -> Result<Response<pb::PushPosesResponse>, Status> {
        let p = self.principal(&r)?;
        let mut stream = r.into_inner();
        let mut push = crate::live::LivePush::default();
        loop {
            let m = match stream.message().await {
                Ok(Some(m)) => m,
                Ok(None) => break,
                Err(s) if s.code() == tonic::Code::OutOfRange => {
                    return Err(self.count(ServiceError::TooLarge(format!(
                        "a push message past limits.live_message_bytes ({} bytes): send \
                         fewer samples a message; the samples before it are recorded",
                        self.app.config.limits.live_message_bytes
                    ))));
                }
                Err(s) => {
                    return Err(self.count(ServiceError::InvalidArgument(format!(
                        "a push message that does not decode ({}); the samples before it \
                         are recorded",
                        s.message()
                    ))));
                }
            };
            if let Err(e) = self.app.live_push(&p, &mut push, m).await {
                return Err(self.count(e));
            }
        }
        self.done(self.app.live_finish(&mut push).await)
    }
}

#[tonic::async_trait]
impl RenderService for Grpc {
    async fn render_frame(
        &self,
        r: Request<pb::RenderRequest>,
    ) -> Result<Response<pb::RenderResponse>, Status> {
        let p = self.principal(&r)?;
        self.done(self.app.render_frame(&p, r.into_inner()).await)
    }
}

/// A stream fed by a task through a one-slot channel, so the task waits for the client (the
/// subscriber's own bounded queue is where backpressure is decided).
fn async_stream<F, Fut>(f: F) -> EncodedStream
where
    F: FnOnce(tokio::sync::mpsc::Sender<Result<Encoded, Status>>) -> Fut,
    Fut: std::future::Future<Output = ()> + Send + 'static,
{
    let (tx, rx) = tokio::sync::mpsc::channel(1);
    tokio::spawn(f(tx));
    Box::pin(tokio_stream::wrappers::ReceiverStream::new(rx))
}
