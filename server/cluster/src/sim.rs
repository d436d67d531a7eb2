//! `rigstream sim`: runs scenes whose leases it holds in the shared store, takes over the
//! scenes of a dead sim once their leases run out ([`App::adopt_scenes`], every
//! [`PLACE_EVERY`]), and answers each of its scenes' calls on the bus: operations
//! (answered once journaled in the shared store), state, and subscriptions, whose frames it
//! publishes to the subscribing edge.

use std::collections::HashMap;
use std::sync::Arc;
use std::time::{Duration, Instant};

use async_nats::Client;
use futures_util::StreamExt;
use prost::Message;
use rigstream_proto::v1 as pb;
use rigstream_service::ServiceError;
use rigstream_service::app::App;
use rigstream_service::metrics::{Metrics, ReasonLabel};
use rigstream_service::role::Role;
use rigstream_service::scene::{Op, SceneHandle, Subscription};
use rigstream_service::store::SceneRow;

use crate::reply::reply;
use crate::wire::{self, Body, Control, Frames, Info};

/// How often a sim looks for scenes to take (and for scenes it lost).
pub const PLACE_EVERY: Duration = Duration::from_millis(300);

/// How often a scene's live numbers are published.
const INFO_EVERY: Duration = Duration::from_millis(250);

/// A subscription whose edge sent nothing (no control, no ping) this long is dropped.
const EDGE_SILENT: Duration = Duration::from_secs(5);

/// The sim role.
#[derive(Debug)]
pub struct SimRole {
    bus: Client,
}

impl SimRole {
    /// The role over a connected bus.
    pub fn new(bus: Client) -> Arc<SimRole> {
        Arc::new(SimRole { bus })
    }
}

/// The bridges of the scenes running here, by scene: the handle bridged and its task.
type Bridges = HashMap<String, (Arc<SceneHandle>, tokio::task::AbortHandle)>;

/// Bridges every scene running here that is not bridged yet, and ends the bridges of scenes
/// that stopped (deleted, or their lease lost).
fn bridge_new(bus: &Client, app: &Arc<App>, bridged: &mut Bridges) {
    use std::sync::atomic::Ordering::Relaxed;
    let handles = app.scene_handles();
    // The very handle, not its id: a scene that stopped and was taken again here has a
    // new handle, and the old bridge must not answer through the dead one.
    bridged.retain(|_, (bridged_handle, task)| {
        let running = !bridged_handle.info.stopped.load(Relaxed)
            && handles.iter().any(|h| Arc::ptr_eq(h, bridged_handle));
        if !running {
            task.abort();
        }
        running
    });
    for h in handles {
        if bridged.contains_key(&h.id) || h.info.stopped.load(Relaxed) {
            continue;
        }
        let task = tokio::spawn(bridge(bus.clone(), h.clone(), app.clone()));
        bridged.insert(h.id.clone(), (h, task.abort_handle()));
    }
}

impl Role for SimRole {
    fn remote_scene(
        &self,
        _row: &SceneRow,
    ) -> Option<rigstream_service::error::Result<Arc<SceneHandle>>> {
        None
    }

    fn scenes_are_remote(&self) -> bool {
        false
    }

    fn started(&self, app: &Arc<App>) {
        if let Some(sdk) = crate::agones::sdk_from_env() {
            tokio::spawn(crate::agones::run(sdk, app.clone()));
        }
        let (app, bus) = (app.clone(), self.bus.clone());
        tokio::spawn(async move {
            let mut every = tokio::time::interval(PLACE_EVERY);
            let mut bridged = Bridges::new();
            loop {
                every.tick().await;
                if crate::bus::not_ready(&bus).is_none()
                    && let Err(e) = app.adopt_scenes().await
                {
                    // No scene is taken without the store: the lease is its proof.
                    tracing::error!(
                        "placement: the shared store cannot be read ({e}); no scenes are taken"
                    );
                    app.metrics.cluster_store_errors.inc();
                }
                bridge_new(&bus, &app, &mut bridged);
            }
        });
    }

    fn not_ready(&self) -> Option<String> {
        crate::bus::not_ready(&self.bus)
    }
}

fn dropped(metrics: &Metrics, why: wire::Dropped) {
    metrics
        .cluster_dropped
        .get_or_create(&ReasonLabel {
            reason: why.label().into(),
        })
        .inc();
}

/// Serves one scene's calls until the scene stops, and publishes its live numbers.
async fn bridge(bus: Client, h: Arc<SceneHandle>, app: Arc<App>) {
    let metrics = app.metrics.clone();
    let info_task = tokio::spawn(publish_info(bus.clone(), h.clone()));
    let mut calls = match bus.subscribe(wire::calls(&h.tenant_id, &h.id)).await {
        Ok(s) => s,
        Err(e) => {
            tracing::error!(scene = %h.id, "cannot subscribe to the scene's calls: {e}");
            info_task.abort();
            return;
        }
    };
    while let Some(m) = calls.next().await {
        if !h.info.may_answer() {
            // Stopped past its lease (or stepping down): the scene may be another's now.
            metrics
                .cluster_calls
                .get_or_create(&ReasonLabel {
                    reason: "unanswered_lease_unsure".into(),
                })
                .inc();
            continue;
        }
        let Some(reply_to) = m.reply.clone() else {
            dropped(&metrics, wire::Dropped::WrongBody);
            continue;
        };
        let body = match wire::open(&m.payload, &h.tenant_id, &h.id) {
            Ok(b) => b,
            Err(why) => {
                dropped(&metrics, why);
                continue;
            }
        };
        let (bus, h, app) = (bus.clone(), h.clone(), app.clone());
        tokio::spawn(async move {
            let answer = match answer(&bus, &h, body, &app).await {
                Some(a) => a,
                None => return,
            };
            let mut bytes = wire::envelope(&h.tenant_id, &h.id, Body::Reply(sent_back(&h, answer)));
            let max = bus.server_info().max_payload;
            if bytes.len() > max {
                let too_big = ServiceError::TooLarge(format!(
                    "the answer is {} bytes, past the message bus's max_payload of {max}: ask \
                     for less (a smaller frame, a JPEG) or raise NATS's max_payload",
                    bytes.len()
                ));
                bytes = wire::envelope(&h.tenant_id, &h.id, Body::Reply(reply(Err(too_big))));
            }
            let _ = bus.publish(reply_to, bytes.into()).await;
        });
    }
    info_task.abort();
}

/// One call's answer (`None`: the body is not a call, dropped).
async fn answer(
    bus: &Client,
    h: &Arc<SceneHandle>,
    body: Body,
    app: &Arc<App>,
) -> Option<Result<Vec<u8>, ServiceError>> {
    let metrics = &app.metrics;
    let kind = match &body {
        Body::Op(_) => "op",
        Body::State(_) => "state",
        Body::Subscribe(_) => "subscribe",
        Body::Info(_) => "info",
        Body::Render(_) => "render",
        _ => {
            dropped(metrics, wire::Dropped::WrongBody);
            return None;
        }
    };
    metrics
        .cluster_calls
        .get_or_create(&ReasonLabel {
            reason: format!("answered_{kind}"),
        })
        .inc();
    let r = match body {
        Body::Op(call) => apply(h, call).await,
        Body::State(tick) => h.state(tick).await.map(|s| s.encode_to_vec()),
        Body::Subscribe(call) => subscribe(bus, h, call, metrics.clone()).await,
        Body::Info(_) => Ok(info_of(h).encode_to_vec()),
        Body::Render(req) => render(app, h, &req).await,
        _ => return None,
    };
    Some(r)
}

/// An answer as it goes back: a scene that stopped here meanwhile (it stepped down, or this
/// sim shuts down) applied nothing, and says so, so the edge asks its next owner.
fn sent_back(h: &SceneHandle, r: Result<Vec<u8>, ServiceError>) -> wire::Reply {
    match r {
        Err(ServiceError::NotFound(m))
            if h.info.stopped.load(std::sync::atomic::Ordering::Relaxed) =>
        {
            wire::Reply {
                ok: Vec::new(),
                error: Some(wire::Failure {
                    kind: crate::reply::MOVED.into(),
                    message: m,
                }),
            }
        }
        other => reply(other),
    }
}

/// Renders a frame of the scene here (the edge checked the caller's scope and tenant).
async fn render(app: &App, h: &SceneHandle, req: &[u8]) -> Result<Vec<u8>, ServiceError> {
    let mut req = pb::RenderRequest::decode(req)
        .map_err(|e| ServiceError::InvalidArgument(format!("render request from the bus: {e}")))?;
    req.scene_id.clone_from(&h.id);
    let p = rigstream_service::auth::Principal {
        tenant_id: h.tenant_id.clone(),
        token_id: "edge".into(),
        scope: rigstream_service::auth::Scope::View,
    };
    Ok(app.render_frame(&p, req).await?.encode_to_vec())
}

/// Applies an operation and answers once its journal row is committed in the shared store.
async fn apply(h: &SceneHandle, call: wire::OpCall) -> Result<Vec<u8>, ServiceError> {
    let op = Op::decode(&call.kind, &call.body)
        .map_err(|e| ServiceError::InvalidArgument(format!("operation from the bus: {e}")))?;
    let max = usize::try_from(call.max_characters).unwrap_or(usize::MAX);
    let accepted = h.op(op, max).await?;
    if let Some(commit) = accepted.commit {
        commit
            .await
            .map_err(|_| ServiceError::Internal("the journal writer stopped".into()))??;
    }
    Ok(accepted.response)
}

async fn subscribe(
    bus: &Client,
    h: &Arc<SceneHandle>,
    call: wire::SubscribeCall,
    metrics: Arc<Metrics>,
) -> Result<Vec<u8>, ServiceError> {
    let req = pb::SubscribeRequest::decode(call.request.as_slice()).map_err(|e| {
        ServiceError::InvalidArgument(format!("subscribe request from the bus: {e}"))
    })?;
    let controls = bus
        .subscribe(wire::controls(&call.sub_id))
        .await
        .map_err(|e| ServiceError::Unavailable(format!("bus: {e}")))?;
    let sub = h.subscribe(req, &call.transport).await?;
    let ack = sub.ack.encode_to_vec();
    tokio::spawn(pump(
        bus.clone(),
        h.clone(),
        sub,
        controls,
        call.sub_id,
        metrics,
    ));
    Ok(ack)
}

/// Publishes a subscription's batches to its edge and applies the edge's controls, until
/// the scene ends it, the edge unsubscribes, or the edge goes silent.
async fn pump(
    bus: Client,
    h: Arc<SceneHandle>,
    mut sub: Subscription,
    mut controls: async_nats::Subscriber,
    sub_id: String,
    metrics: Arc<Metrics>,
) {
    let subject = wire::frames(&sub_id);
    let mut seq = 0;
    let mut heard = Instant::now();
    let mut check = tokio::time::interval(Duration::from_secs(1));
    loop {
        tokio::select! {
            batch = sub.rx.recv() => {
                seq += 1;
                let frames = match batch {
                    Some(b) => Frames { messages: b.iter().map(|m| m.to_vec()).collect(), end: None, seq },
                    None => Frames { messages: Vec::new(), end: Some(sub.control.close_reason().unwrap_or(pb::Close {
                        code: rigstream_service::scene::close_code::GOING_AWAY,
                        reason: "the subscription ended".into(),
                    })), seq },
                };
                let end = frames.end.is_some();
                let bytes = wire::envelope(&h.tenant_id, &h.id, Body::Frames(frames));
                if bus.publish(subject.clone(), bytes.into()).await.is_err() || end {
                    break;
                }
            }
            m = controls.next() => {
                let Some(m) = m else { break };
                heard = Instant::now();
                if let Some(reply_to) = m.reply.clone() {
                    // A liveness ping (its payload is empty).
                    let _ = bus.publish(reply_to, bytes::Bytes::new()).await;
                    continue;
                }
                match wire::open(&m.payload, &h.tenant_id, &h.id) {
                    Ok(Body::Control(c)) => {
                        if apply_control(&sub, &c) {
                            break;
                        }
                    }
                    Ok(_) => dropped(&metrics, wire::Dropped::WrongBody),
                    Err(why) => dropped(&metrics, why),
                }
            }
            _ = check.tick() => {
                if heard.elapsed() > EDGE_SILENT {
                    tracing::info!(scene = %h.id, sub_id, "the subscriber's edge went silent: subscription dropped");
                    break;
                }
            }
        }
    }
}

/// Applies an edge's control; `true` when the subscriber went away.
fn apply_control(sub: &Subscription, c: &Control) -> bool {
    if c.resync {
        sub.control
            .resync
            .store(true, std::sync::atomic::Ordering::Relaxed);
    }
    if let Some(v) = &c.view {
        // The edge admitted it already; the scene's own admission runs again here.
        let _ = sub.control.offer_view(v);
    }
    c.unsubscribe
}

/// The scene's live numbers now.
fn info_of(h: &SceneHandle) -> Info {
    use std::sync::atomic::Ordering::Relaxed;
    let i = &h.info;
    Info {
        tick: i.tick.load(Relaxed),
        paused: i.paused.load(Relaxed),
        tick_rate_hz: i.tick_rate_hz.load(Relaxed),
        characters: i.characters.load(Relaxed),
    }
}

async fn publish_info(bus: Client, h: Arc<SceneHandle>) {
    let subject = wire::info(&h.tenant_id, &h.id);
    let mut every = tokio::time::interval(INFO_EVERY);
    loop {
        every.tick().await;
        let info = info_of(&h);
        let bytes = wire::envelope(&h.tenant_id, &h.id, Body::Info(info));
        let _ = bus.publish(subject.clone(), bytes.into()).await;
    }
}
