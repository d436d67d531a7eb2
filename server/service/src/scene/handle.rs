//! What the rest of the service holds of a scene: the [`SceneHandle`] that sends its thread
//! messages, the live [`SceneInfo`], and a subscription's queue and [`SubControl`]; the close
//! codes a stream ends with.

use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, mpsc};
use std::time::Duration;

use rigstream_proto::v1 as pb;
use tokio::sync::oneshot;

use super::ops::Op;
use crate::error::{Result, ServiceError};

/// WebSocket close codes (also the `Close.code` of gRPC streams).
/// [`ServiceError::close_code`] maps a refused request to one of them.
pub mod close_code {
    /// The server is shutting down.
    pub const GOING_AWAY: u32 = 1001;
    /// A client message broke the protocol (not protobuf, not `subscribe` first).
    pub const PROTOCOL: u32 = 1002;
    /// Rate limit or policy (e.g. Origin) violation.
    pub const POLICY: u32 = 1008;
    /// A client message over the size limit.
    pub const TOO_BIG: u32 = 1009;
    /// A server error.
    pub const INTERNAL: u32 = 1011;
    /// The subscriber stayed behind too long.
    pub const FELL_BEHIND: u32 = 4001;
    /// Not authorised for the scene.
    pub const UNAUTHORIZED: u32 = 4003;
    /// The scene does not exist or was deleted.
    pub const SCENE_GONE: u32 = 4004;
    /// The subscribe request is invalid.
    pub const BAD_REQUEST: u32 = 4400;
    /// A quota is used up.
    pub const QUOTA: u32 = 4429;
}

/// What an accepted operation answers: the response (an encoded `Ack` or
/// `SpawnCharacterResponse`) and, unless it repeats an idempotency key, its journal commit.
#[derive(Debug)]
pub struct Accepted {
    /// Encoded response.
    pub response: Vec<u8>,
    /// Resolves when the journal row is committed.
    pub commit: Option<oneshot::Receiver<rigstream_store::Result<()>>>,
}

/// Live numbers of a scene, readable without asking its thread.
#[derive(Debug, Default)]
pub struct SceneInfo {
    /// Current tick.
    pub tick: AtomicU64,
    /// Paused.
    pub paused: AtomicBool,
    /// Tick rate.
    pub tick_rate_hz: AtomicU32,
    /// Characters.
    pub characters: AtomicU32,
    /// The scene's assets by content hash, as it draws them (its `scale` and `up_axis`
    /// applied): what a server render of the scene uploads.
    pub drawn: std::sync::Mutex<std::collections::HashMap<String, Arc<crate::library::Imported>>>,
    /// The scene's thread has ended (it was shut down, or its lease was lost).
    pub stopped: AtomicBool,
    /// Until when (Unix ms) the scene's lease in a shared store is known to be held: its
    /// last renewal plus the TTL. 0: no lease (a store of one process).
    pub lease_valid_until_ms: AtomicU64,
}

impl SceneInfo {
    /// Whether this process may answer for the scene now: it runs, and its lease (if any)
    /// has not run out since its last renewal. A process stopped past its lease answers
    /// nothing until it renewed again or stepped down, so it never speaks for a scene
    /// another process may have taken.
    pub fn may_answer(&self) -> bool {
        if self.stopped.load(Ordering::Relaxed) {
            return false;
        }
        let until = self.lease_valid_until_ms.load(Ordering::Relaxed);
        until == 0 || unix_ms() < until
    }
}

/// The clock leases are compared on, Unix milliseconds.
pub(crate) fn unix_ms() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as u64)
}

/// Shared between a subscription's transport and its scene.
#[derive(Debug, Default)]
pub struct SubControl {
    /// The client asked for keyframes.
    pub resync: AtomicBool,
    /// Why the server ended the subscription (read once the queue ends).
    pub close: Mutex<Option<pb::Close>>,
    /// The views the client sent: admitted on the transport's task as they arrive, taken
    /// by the scene thread at its next tick.
    views: Mutex<ViewInbox>,
}

/// A subscription's view updates between its transport and its scene.
#[derive(Debug)]
struct ViewInbox {
    /// The rate limit and the last valid view (`rigstream_view::ViewUpdates`).
    updates: rigstream_view::ViewUpdates,
    /// The clock the rate limit counts on.
    since: std::time::Instant,
    /// The last valid view the scene has not taken yet.
    pending: Option<rigstream_view::View>,
    /// The same view as the client sent it, until a remote scene's forwarder takes it.
    pending_wire: Option<pb::View>,
}

impl Default for ViewInbox {
    fn default() -> Self {
        Self {
            updates: rigstream_view::ViewUpdates::new(Duration::ZERO),
            since: std::time::Instant::now(),
            pending: None,
            pending_wire: None,
        }
    }
}

impl SubControl {
    /// Offers a view update from the client: rate-limited (a bucket of
    /// [`rigstream_view::VIEW_UPDATE_BURST`] refilled at
    /// [`rigstream_view::VIEW_UPDATES_PER_S`] a second; every update takes a token), then
    /// checked field by field. An accepted one reaches the scene at its next tick.
    ///
    /// # Errors
    /// The `ViewRejected` to send; the stream goes on with the last valid view.
    pub fn offer_view(&self, view: &pb::View) -> std::result::Result<(), pb::ViewRejected> {
        let mut inbox = self
            .views
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        let now = inbox.since.elapsed();
        match inbox.updates.offer(rigstream_api::view(view), now) {
            Ok(v) => {
                let v = *v;
                inbox.pending = Some(v);
                inbox.pending_wire = Some(*view);
                Ok(())
            }
            Err(e) => Err(rigstream_api::view_rejected(&e)),
        }
    }

    /// The last valid view the client sent since the scene last asked.
    pub(super) fn take_view(&self) -> Option<rigstream_view::View> {
        self.views
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .pending
            .take()
    }

    /// The last valid view as the client sent it, for a scene another process runs (the
    /// cluster role forwards it there, where it is admitted again).
    pub fn take_view_wire(&self) -> Option<pb::View> {
        self.views
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .pending_wire
            .take()
    }

    /// Records why the subscription ends, for a scene another process runs (the cluster
    /// role relays the close the owner sent).
    pub fn set_remote_close(&self, code: u32, reason: &str) {
        self.set_close(code, reason);
    }

    /// The close reason, if the server closed the subscription.
    pub fn close_reason(&self) -> Option<pb::Close> {
        self.close
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .clone()
    }

    /// Records why the server ends the subscription (the transport sends it on).
    pub(super) fn set_close(&self, code: u32, reason: &str) {
        *self
            .close
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner) = Some(pb::Close {
            code,
            reason: reason.to_owned(),
        });
    }
}

/// A tick's messages for one subscriber (characters added, then the frame), each an encoded
/// `ServerMessage`. Subscribers with equal members share one frame's bytes: the transports
/// write them as they are.
pub type Batch = Vec<prost::bytes::Bytes>;

/// An open subscription.
#[derive(Debug)]
pub struct Subscription {
    /// The acknowledgement to send first.
    pub ack: pb::SubscribeAck,
    /// The subscriber's bounded queue.
    pub rx: tokio::sync::mpsc::Receiver<Batch>,
    /// Resync requests and the close reason.
    pub control: Arc<SubControl>,
}

/// What a scene's thread is asked to do: by its [`SceneHandle`], or, for a scene another
/// process runs, by the handle [`SceneHandle::detached`] made, whose receiver a cluster role
/// forwards.
#[derive(Debug)]
pub enum Msg {
    /// Apply an operation; the scene may hold at most this many characters after it (the
    /// tenant's quota less its other scenes' characters).
    Op(Op, usize, oneshot::Sender<Result<Accepted>>),
    /// The state at a tick (0: now).
    State(u64, oneshot::Sender<Result<pb::SceneState>>),
    /// Open a subscription (the transport's name labels its metrics).
    Subscribe(
        Box<pb::SubscribeRequest>,
        String,
        oneshot::Sender<Result<Subscription>>,
    ),
    /// Close every subscriber, write a final snapshot, stop.
    Shutdown(pb::Close, oneshot::Sender<()>),
    /// Bring [`SceneHandle::info`] up to date now (a remote scene asks its owner).
    Refresh(oneshot::Sender<()>),
    /// Render a frame where the scene runs (a remote scene's owner draws it with its own
    /// scaled assets; a scene of this process is drawn by [`crate::App::render_frame`]).
    Render(
        Box<pb::RenderRequest>,
        oneshot::Sender<Result<pb::RenderResponse>>,
    ),
}

/// A running scene, as the service holds it.
#[derive(Debug)]
pub struct SceneHandle {
    /// Id.
    pub id: String,
    /// Owner.
    pub tenant_id: String,
    /// Name.
    pub name: String,
    /// Live numbers.
    pub info: Arc<SceneInfo>,
    pub(super) tx: Mutex<mpsc::Sender<Msg>>,
}

impl SceneHandle {
    /// A handle whose messages go to the returned receiver instead of a scene thread here:
    /// an edge's handle of a scene a sim runs (the role forwards each [`Msg`] and keeps
    /// [`SceneHandle::info`] current).
    pub fn detached(
        id: &str,
        tenant_id: &str,
        name: &str,
    ) -> (Arc<SceneHandle>, mpsc::Receiver<Msg>) {
        let (tx, rx) = mpsc::channel();
        let handle = Arc::new(SceneHandle {
            id: id.to_owned(),
            tenant_id: tenant_id.to_owned(),
            name: name.to_owned(),
            info: Arc::new(SceneInfo::default()),
            tx: Mutex::new(tx),
        });
        (handle, rx)
    }

    fn send(&self, m: Msg) -> Result<()> {
        self.tx
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .send(m)
            .map_err(|_| ServiceError::NotFound(format!("scene {} has stopped", self.id)))
    }

    async fn ask<T>(&self, make: impl FnOnce(oneshot::Sender<Result<T>>) -> Msg) -> Result<T> {
        let (tx, rx) = oneshot::channel();
        self.send(make(tx))?;
        rx.await
            .map_err(|_| ServiceError::NotFound(format!("scene {} has stopped", self.id)))?
    }

    /// Applies an operation; the answer comes once it is applied (commit pending). The
    /// scene may hold at most `max_characters` after it (spawns and scenarios past that are
    /// refused, after the idempotency key is looked up).
    ///
    /// # Errors
    /// What the scene refuses.
    pub async fn op(&self, op: Op, max_characters: usize) -> Result<Accepted> {
        self.ask(|tx| Msg::Op(op, max_characters, tx)).await
    }

    /// The state at `tick` (0: now).
    ///
    /// # Errors
    /// [`ServiceError::FailedPrecondition`] for a past tick or a paused scene short of it.
    pub async fn state(&self, tick: u64) -> Result<pb::SceneState> {
        match tokio::time::timeout(Duration::from_secs(5), self.ask(|tx| Msg::State(tick, tx)))
            .await
        {
            Ok(r) => r,
            Err(_) => Err(ServiceError::Unavailable(format!(
                "tick {tick} was not reached within 5 s"
            ))),
        }
    }

    /// Opens a subscription (`transport` labels its metrics).
    ///
    /// # Errors
    /// [`ServiceError::InvalidArgument`] for a bad request.
    pub async fn subscribe(
        &self,
        req: pb::SubscribeRequest,
        transport: &str,
    ) -> Result<Subscription> {
        let t = transport.to_owned();
        self.ask(|tx| Msg::Subscribe(Box::new(req), t, tx)).await
    }

    /// Brings the live numbers up to date (for a scene another process runs, from its
    /// owner: a new scene's character count is known when this returns).
    pub async fn refresh(&self) {
        let (tx, rx) = oneshot::channel();
        if self.send(Msg::Refresh(tx)).is_ok() {
            let _ = rx.await;
        }
    }

    /// Renders a frame on the process that runs the scene (a remote scene's owner).
    ///
    /// # Errors
    /// What the owner refuses.
    pub async fn render_remote(&self, req: pb::RenderRequest) -> Result<pb::RenderResponse> {
        self.ask(|tx| Msg::Render(Box::new(req), tx)).await
    }

    /// Stops the scene: subscribers get `close`, a final snapshot is written.
    pub async fn shutdown(&self, close: pb::Close) {
        let (tx, rx) = oneshot::channel();
        if self.send(Msg::Shutdown(close, tx)).is_ok() {
            let _ = rx.await;
        }
    }

    /// The wire description.
    pub fn to_proto(&self) -> pb::Scene {
        pb::Scene {
            id: self.id.clone(),
            name: self.name.clone(),
            tick_rate_hz: self.info.tick_rate_hz.load(Ordering::Relaxed),
            tick: self.info.tick.load(Ordering::Relaxed),
            paused: self.info.paused.load(Ordering::Relaxed),
            character_count: self.info.characters.load(Ordering::Relaxed),
            status: pb::SceneStatus::Running as i32,
            damage_reason: String::new(),
        }
    }
}
