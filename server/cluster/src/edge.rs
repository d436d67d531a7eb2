//! `rigstream edge`: the same API as `rigstream serve`, with every scene a handle to the
//! sim that owns it. Each [`Msg`] a handle gets becomes a call on the bus to the scene's
//! subject; a call that finds no owner (a new scene not placed yet, or a dead owner's scene
//! before its lease runs out) is tried again for [`OWNER_WAIT`]. A subscription's frames
//! come from the owner on a subject of its own; when the owner stops answering the
//! subscription's pings it is opened again on the scene's next owner under a new id, and the
//! client gets that owner's `CharacterAdded`s and keyframes and goes on.

use std::sync::Arc;
use std::sync::atomic::Ordering::Relaxed;
use std::time::{Duration, Instant};

use async_nats::Client;
use async_nats::client::RequestErrorKind;
use futures_util::StreamExt;
use prost::Message;
use rigstream_proto::v1 as pb;
use rigstream_service::ServiceError;
use rigstream_service::app::App;
use rigstream_service::metrics::{Metrics, ReasonLabel};
use rigstream_service::role::Role;
use rigstream_service::scene::{Accepted, Msg, SceneHandle, SubControl, Subscription, close_code};
use rigstream_service::store::SceneRow;
use tokio::sync::{mpsc, watch};

use crate::reply::outcome;
use crate::wire::{self, Body, Control, OpCall, SubscribeCall};

/// How long a call waits for a scene to have an owner: longer than a lease's TTL plus a
/// placement pass, so a dead owner's scene is answered by the next one.
pub const OWNER_WAIT: Duration = Duration::from_secs(10);

/// A subscription's queue on the edge (batches); a client this far behind is closed with
/// 4001, as `serve` closes one that stays behind.
const QUEUE: usize = 256;

/// How long a render is waited for (the owner's GPU worker queues them).
const RENDER_WAIT: Duration = Duration::from_secs(30);

/// How long an operation's answer is waited for; after it the outcome is unknown.
const OP_WAIT: Duration = Duration::from_secs(60);

/// How often a subscription's owner is pinged; two missed pings move the subscription.
const PING_EVERY: Duration = Duration::from_millis(500);

/// The edge role.
#[derive(Debug)]
pub struct EdgeRole {
    bus: Client,
    metrics: std::sync::OnceLock<Arc<Metrics>>,
}

impl EdgeRole {
    /// The role over a connected bus.
    pub fn new(bus: Client) -> Arc<EdgeRole> {
        Arc::new(EdgeRole {
            bus,
            metrics: std::sync::OnceLock::new(),
        })
    }
}

impl Role for EdgeRole {
    fn remote_scene(
        &self,
        row: &SceneRow,
    ) -> Option<rigstream_service::error::Result<Arc<SceneHandle>>> {
        let metrics = self
            .metrics
            .get_or_init(|| Arc::new(Metrics::default()))
            .clone();
        Some(Remote::start(self.bus.clone(), row, metrics))
    }

    fn scenes_are_remote(&self) -> bool {
        true
    }

    fn started(&self, app: &Arc<App>) {
        let _ = self.metrics.set(app.metrics.clone());
        let app = app.clone();
        tokio::spawn(async move {
            let mut every = tokio::time::interval(crate::sim::PLACE_EVERY);
            loop {
                every.tick().await;
                if let Err(e) = app.adopt_scenes().await {
                    tracing::warn!(
                        "the shared store cannot be read ({e}); scene list not refreshed"
                    );
                    app.metrics.cluster_store_errors.inc();
                }
            }
        });
    }

    fn not_ready(&self) -> Option<String> {
        crate::bus::not_ready(&self.bus)
    }
}

/// One remote scene on this edge.
#[derive(Clone)]
struct Remote {
    bus: Client,
    tenant: String,
    scene: String,
    metrics: Arc<Metrics>,
    /// Set when the scene is shut down here: its subscriptions end.
    closed: watch::Sender<Option<pb::Close>>,
    /// The handle's live numbers.
    info: Arc<rigstream_service::scene::SceneInfo>,
}

impl Remote {
    /// A handle for `row`, with the thread that forwards its messages and the task that
    /// keeps its live numbers.
    fn start(
        bus: Client,
        row: &SceneRow,
        metrics: Arc<Metrics>,
    ) -> rigstream_service::error::Result<Arc<SceneHandle>> {
        let (handle, rx) = SceneHandle::detached(&row.id, &row.tenant_id, &row.name);
        handle.info.tick_rate_hz.store(row.tick_rate_hz, Relaxed);
        let remote = Remote {
            bus,
            tenant: row.tenant_id.clone(),
            scene: row.id.clone(),
            metrics,
            closed: watch::channel(None).0,
            info: handle.info.clone(),
        };
        let rt = tokio::runtime::Handle::current();
        let info = rt.spawn(remote.clone().follow_info(handle.info.clone()));
        std::thread::Builder::new()
            .name(format!("edge-{}", row.id))
            .spawn(move || {
                // Ends when the app drops the handle (the scene was deleted).
                while let Ok(m) = rx.recv() {
                    rt.spawn(remote.clone().forward(m));
                }
                info.abort();
            })
            .map_err(|e| ServiceError::Internal(format!("edge thread: {e}")))?;
        Ok(handle)
    }

    async fn forward(self, m: Msg) {
        match m {
            Msg::Op(op, max, reply) => {
                let call = OpCall {
                    kind: op.kind().into(),
                    body: op.encode(),
                    max_characters: max as u64,
                };
                let r = self.call(Body::Op(call)).await.map(|response| Accepted {
                    response,
                    // The owner answers once the row is committed in the shared store.
                    commit: None,
                });
                let _ = reply.send(r);
            }
            Msg::State(tick, reply) => {
                let r = self.call(Body::State(tick)).await.and_then(|b| {
                    pb::SceneState::decode(b.as_slice())
                        .map_err(|e| ServiceError::Internal(format!("state from the owner: {e}")))
                });
                let _ = reply.send(r);
            }
            Msg::Subscribe(req, transport, reply) => {
                let _ = reply.send(self.subscribe(*req, transport).await);
            }
            Msg::Render(req, reply) => {
                let r = self
                    .call_with(
                        Body::Render(req.encode_to_vec()),
                        RENDER_WAIT,
                        false,
                        Instant::now() + OWNER_WAIT,
                    )
                    .await
                    .and_then(|b| {
                        pb::RenderResponse::decode(b.as_slice()).map_err(|e| {
                            ServiceError::Internal(format!("render from the owner: {e}"))
                        })
                    });
                let _ = reply.send(r);
            }
            Msg::Refresh(done) => {
                match self.call(Body::Info(wire::Info::default())).await {
                    Ok(b) => match wire::Info::decode(b.as_slice()) {
                        Ok(i) => store_info(&self.info, &i),
                        Err(_) => self.dropped(wire::Dropped::Malformed),
                    },
                    Err(e) => {
                        tracing::debug!(scene = %self.scene, "live numbers not refreshed: {e}")
                    }
                }
                let _ = done.send(());
            }
            Msg::Shutdown(close, done) => {
                // The scene was deleted, or this edge stops: its own subscriptions end; the
                // owner stops the scene itself when the store says it was deleted.
                let _ = self.closed.send(Some(close));
                let _ = done.send(());
            }
        }
    }

    /// A call on the scene's subject, tried again while no owner answers.
    async fn call(&self, body: Body) -> Result<Vec<u8>, ServiceError> {
        // An operation that timed out may have been applied: it is not sent again (the
        // client retries with its idempotency key). A state read is sent again to
        // whichever owner answers.
        let (attempt, again) = match body {
            // Long enough for the longest step or seek the scene runs in slices.
            Body::Op(_) => (OP_WAIT, false),
            _ => (Duration::from_secs(1), true),
        };
        self.call_with(body, attempt, again, Instant::now() + OWNER_WAIT)
            .await
    }

    /// [`Remote::call`] with each attempt's timeout, whether a timed-out one is sent
    /// again, and the deadline.
    async fn call_with(
        &self,
        body: Body,
        attempt: Duration,
        again_on_timeout: bool,
        deadline: Instant,
    ) -> Result<Vec<u8>, ServiceError> {
        let kind = match &body {
            Body::Op(_) => "forwarded_op",
            Body::State(_) => "forwarded_state",
            Body::Info(_) => "forwarded_info",
            Body::Render(_) => "forwarded_render",
            _ => "forwarded_subscribe",
        };
        self.metrics
            .cluster_calls
            .get_or_create(&ReasonLabel {
                reason: kind.into(),
            })
            .inc();
        let subject = wire::calls(&self.tenant, &self.scene);
        let payload: bytes::Bytes = wire::envelope(&self.tenant, &self.scene, body).into();
        loop {
            let request = async_nats::Request::new()
                .payload(payload.clone())
                .timeout(Some(attempt));
            match self.bus.send_request(subject.clone(), request).await {
                Ok(m) => {
                    return match wire::open(&m.payload, &self.tenant, &self.scene) {
                        // The owner let go of the scene before applying it: its next owner.
                        Ok(Body::Reply(r))
                            if crate::reply::moved(&r) && Instant::now() < deadline =>
                        {
                            tokio::time::sleep(Duration::from_millis(50)).await;
                            continue;
                        }
                        Ok(Body::Reply(r)) => outcome(r),
                        Ok(_) => Err(ServiceError::Internal("the owner answered no reply".into())),
                        Err(why) => {
                            self.dropped(why);
                            Err(ServiceError::Unavailable(format!(
                                "scene {}: the owner's answer was dropped ({}); retry",
                                self.scene,
                                why.label()
                            )))
                        }
                    };
                }
                // Nobody got it (or it does not matter who did): safe to send again.
                Err(e)
                    if Instant::now() < deadline
                        && (e.kind() == RequestErrorKind::NoResponders
                            || (again_on_timeout && e.kind() == RequestErrorKind::TimedOut)) =>
                {
                    tokio::time::sleep(Duration::from_millis(50)).await;
                }
                Err(e) if e.kind() == RequestErrorKind::TimedOut && !again_on_timeout => {
                    return Err(ServiceError::Unavailable(format!(
                        "scene {}: the owner did not answer within {} s; the operation may have \
                         been applied: retry it with its idempotency key",
                        self.scene,
                        attempt.as_secs()
                    )));
                }
                Err(e) => {
                    return Err(ServiceError::Unavailable(format!(
                        "scene {}: no sim answers for it now ({e}); retry",
                        self.scene
                    )));
                }
            }
        }
    }

    fn dropped(&self, why: wire::Dropped) {
        self.metrics
            .cluster_dropped
            .get_or_create(&ReasonLabel {
                reason: why.label().into(),
            })
            .inc();
    }

    /// Opens the subscription on the owner and starts relaying it.
    async fn subscribe(
        &self,
        req: pb::SubscribeRequest,
        transport: String,
    ) -> Result<Subscription, ServiceError> {
        let request = req.encode_to_vec();
        let (frames, sub_id, ack) = self.open_on_owner(&request, &transport).await?;
        let ack = pb::SubscribeAck::decode(ack.as_slice())
            .map_err(|e| ServiceError::Internal(format!("subscribe ack from the owner: {e}")))?;
        let (tx, rx) = mpsc::channel(QUEUE);
        let control = Arc::new(SubControl::default());
        let relay = Relay {
            remote: self.clone(),
            request,
            transport,
            control: control.clone(),
            tx,
            last_view: std::sync::Mutex::new(None),
        };
        tokio::spawn(relay.run(frames, sub_id));
        Ok(Subscription { ack, rx, control })
    }

    /// Subscribes to a new frames subject, then asks the owner to open the subscription
    /// there: `(frames, sub id, the owner's ack)`.
    async fn open_on_owner(
        &self,
        request: &[u8],
        transport: &str,
    ) -> Result<(async_nats::Subscriber, String, Vec<u8>), ServiceError> {
        let deadline = Instant::now() + OWNER_WAIT;
        loop {
            // A new id each attempt: an owner that got a timed-out attempt publishes to a
            // subject nobody reads, and its pump ends when no control reaches it.
            let sub_id = self.bus.new_inbox().replace("_INBOX.", "");
            let mut frames = self
                .bus
                .subscribe(wire::frames(&sub_id))
                .await
                .map_err(|e| ServiceError::Unavailable(format!("bus: {e}")))?;
            let call = Body::Subscribe(SubscribeCall {
                request: request.to_vec(),
                transport: transport.into(),
                sub_id: sub_id.clone(),
            });
            match self
                .call_with(call, Duration::from_secs(1), false, deadline)
                .await
            {
                Ok(ack) => return Ok((frames, sub_id, ack)),
                Err(ServiceError::Unavailable(_)) if Instant::now() < deadline => {
                    let _ = frames.unsubscribe().await;
                }
                Err(e) => return Err(e),
            }
        }
    }

    /// Keeps the handle's live numbers from the owner's publications.
    async fn follow_info(self, info: Arc<rigstream_service::scene::SceneInfo>) {
        let Ok(mut sub) = self
            .bus
            .subscribe(wire::info(&self.tenant, &self.scene))
            .await
        else {
            return;
        };
        while let Some(m) = sub.next().await {
            match wire::open(&m.payload, &self.tenant, &self.scene) {
                Ok(Body::Info(i)) => store_info(&info, &i),
                Ok(_) => self.dropped(wire::Dropped::WrongBody),
                Err(why) => self.dropped(why),
            }
        }
    }
}

/// A scene's live numbers as its owner sent them.
fn store_info(info: &rigstream_service::scene::SceneInfo, i: &wire::Info) {
    info.tick.store(i.tick, Relaxed);
    info.paused.store(i.paused, Relaxed);
    info.tick_rate_hz.store(i.tick_rate_hz, Relaxed);
    info.characters.store(i.characters, Relaxed);
}

/// One subscription relayed from its owner to the client's queue.
struct Relay {
    remote: Remote,
    request: Vec<u8>,
    transport: String,
    control: Arc<SubControl>,
    tx: mpsc::Sender<rigstream_service::scene::Batch>,
    /// The client's last view, sent again to a new owner.
    last_view: std::sync::Mutex<Option<pb::View>>,
}

/// What ends a relay: a close for the client, or nothing (the client went away).
type Ending = Option<(u32, String)>;

/// Not a close code: the owner let go of the scene, so the relay moves to the next owner.
const MOVE: u32 = 0;

impl Relay {
    async fn run(self, mut frames: async_nats::Subscriber, mut sub_id: String) {
        let mut closed = self.remote.closed.subscribe();
        let mut ping = tokio::time::interval(PING_EVERY);
        let mut poll = tokio::time::interval(Duration::from_millis(20));
        let mut missed = 0;
        // The owner numbers its messages from 1; a new subscription starts again at 1.
        let mut next_seq = 1;
        let ending: Ending = loop {
            tokio::select! {
                m = frames.next() => {
                    let Some(m) = m else { break Some((close_code::GOING_AWAY, "the bus closed".into())) };
                    match self.deliver(&m.payload, &mut next_seq) {
                        Some(Some((MOVE, why))) => {
                            tracing::info!(scene = %self.remote.scene, "subscription reopened: {why}");
                            if let Err(e) = self.move_to_owner(&mut frames, &mut sub_id).await {
                                break Some((close_code::GOING_AWAY, format!("the scene's owner stopped and no other took it ({e}); reconnect")));
                            }
                            (missed, next_seq) = (0, 1);
                        }
                        Some(end) => break end,
                        None => {}
                    }
                }
                _ = poll.tick() => {
                    if self.tx.is_closed() {
                        break None;
                    }
                    self.send_controls(&sub_id).await;
                }
                _ = ping.tick() => {
                    let pinged = tokio::time::timeout(
                        PING_EVERY,
                        self.remote.bus.request(wire::controls(&sub_id), bytes::Bytes::new()),
                    ).await;
                    missed = if matches!(pinged, Ok(Ok(_))) { 0 } else { missed + 1 };
                    if missed >= 2 {
                        match self.move_to_owner(&mut frames, &mut sub_id).await {
                            Ok(()) => (missed, next_seq) = (0, 1),
                            Err(e) => break Some((close_code::GOING_AWAY, format!("the scene's owner is gone and no other took it ({e}); reconnect"))),
                        }
                    }
                }
                _ = closed.changed() => {
                    let c = closed.borrow().clone().unwrap_or_default();
                    break Some((c.code, c.reason));
                }
            }
        };
        self.finish(&sub_id, ending).await;
    }

    /// Passes one frames message to the client: `Some` when it ends the relay (or, with
    /// [`MOVE`], when the subscription must be opened again: the owner let go, or a message
    /// was lost, and the client must not get a delta whose base it never had).
    fn deliver(&self, payload: &[u8], next_seq: &mut u64) -> Option<Ending> {
        let f = match wire::open(payload, &self.remote.tenant, &self.remote.scene) {
            Ok(Body::Frames(f)) => f,
            Ok(_) => {
                self.remote.dropped(wire::Dropped::WrongBody);
                return None;
            }
            Err(why) => {
                self.remote.dropped(why);
                return None;
            }
        };
        if f.seq != *next_seq {
            self.remote
                .metrics
                .cluster_dropped
                .get_or_create(&ReasonLabel {
                    reason: "gap".into(),
                })
                .inc();
            return Some(Some((
                MOVE,
                format!(
                    "messages {} to {} were lost on the bus",
                    next_seq,
                    f.seq.saturating_sub(1)
                ),
            )));
        }
        *next_seq += 1;
        if !f.messages.is_empty() {
            let batch = f.messages.into_iter().map(bytes::Bytes::from).collect();
            match self.tx.try_send(batch) {
                Ok(()) => {}
                Err(mpsc::error::TrySendError::Full(_)) => {
                    return Some(Some((
                        close_code::FELL_BEHIND,
                        format!("the subscriber stayed {QUEUE} ticks behind; reconnect"),
                    )));
                }
                Err(mpsc::error::TrySendError::Closed(_)) => return Some(None),
            }
        }
        match f.end {
            // The owner stopped the scene without deleting it (it shut down, or lost the
            // lease): its next owner takes the subscription over.
            Some(c) if c.code == close_code::GOING_AWAY => Some(Some((MOVE, c.reason))),
            Some(c) => Some(Some((c.code, c.reason))),
            None => None,
        }
    }

    /// Forwards the client's resync request and view, if any.
    async fn send_controls(&self, sub_id: &str) {
        let resync = self.control.resync.swap(false, Relaxed);
        let view = self.control.take_view_wire();
        if let Some(v) = &view {
            *self
                .last_view
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner) = Some(*v);
        }
        if resync || view.is_some() {
            let c = Control {
                resync,
                view,
                unsubscribe: false,
            };
            self.publish_control(sub_id, c).await;
        }
    }

    async fn publish_control(&self, sub_id: &str, c: Control) {
        let bytes = wire::envelope(&self.remote.tenant, &self.remote.scene, Body::Control(c));
        let _ = self
            .remote
            .bus
            .publish(wire::controls(sub_id), bytes.into())
            .await;
    }

    /// Opens the subscription again on the scene's owner (a new one, or the same through
    /// another bus node), under a new id so the old owner's frames, if it still sends any,
    /// reach nobody.
    async fn move_to_owner(
        &self,
        frames: &mut async_nats::Subscriber,
        sub_id: &mut String,
    ) -> Result<(), ServiceError> {
        self.publish_control(
            sub_id,
            Control {
                resync: false,
                view: None,
                unsubscribe: true,
            },
        )
        .await;
        let _ = frames.unsubscribe().await;
        let (f, id, _ack) = self
            .remote
            .open_on_owner(&self.request, &self.transport)
            .await?;
        tracing::info!(scene = %self.remote.scene, old = %sub_id, new = %id, "subscription moved to the scene's owner");
        *frames = f;
        *sub_id = id;
        self.remote.metrics.cluster_resubscribes.inc();
        // The new owner starts from the request; the client's last view goes after it.
        let view = *self
            .last_view
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        if view.is_some() {
            let c = Control {
                resync: false,
                view,
                unsubscribe: false,
            };
            self.publish_control(sub_id, c).await;
        }
        Ok(())
    }

    async fn finish(&self, sub_id: &str, ending: Ending) {
        self.publish_control(
            sub_id,
            Control {
                resync: false,
                view: None,
                unsubscribe: true,
            },
        )
        .await;
        if let Some((code, reason)) = ending {
            self.control.set_remote_close(code, &reason);
        }
    }
}
