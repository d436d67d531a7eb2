//! The scene thread: [`start`] builds the scene (state snapshot, then journal replay) and
//! runs [`Actor::run`], which ticks on a real-time fixed period and handles messages from
//! the scene's [`SceneHandle`] between ticks.

use std::collections::{HashMap, VecDeque};
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex, mpsc};
use std::time::{Duration, Instant};

use rigstream_proto::v1 as pb;
use tokio::sync::oneshot;

use super::handle::{Accepted, Msg, SceneHandle, SceneInfo, SubControl, Subscription};
use super::membership::{self, ChainTable};
use super::ops::Op;
use super::sim::Sim;
use super::subscriber::{Sub, SubOptions, SubState};
use crate::config::Limits;
use crate::error::{Result, ServiceError};
use crate::library::AssetLibrary;
use crate::metrics::Metrics;
use crate::store::{JournalRow, Snapshot, Store};

/// Everything a scene thread starts from.
#[derive(Debug, Clone)]
pub struct SceneSpec {
    /// Id.
    pub id: String,
    /// Owner.
    pub tenant_id: String,
    /// Name.
    pub name: String,
    /// First scenario revision.
    pub scenario: String,
    /// Tick rate (overrides the scenario's when not 0).
    pub tick_rate_hz: u32,
}

/// The scene thread's state.
pub(super) struct Actor {
    pub id: String,
    pub sim: Sim,
    pub store: Arc<Store>,
    pub metrics: Arc<Metrics>,
    pub info: Arc<SceneInfo>,
    /// The last journal sequence number.
    pub seq: u64,
    /// Responses by idempotency key.
    pub idem: HashMap<String, Vec<u8>>,
    pub subs: Vec<Sub>,
    pub chains: ChainTable,
    /// Viewer budgets: the grid and tiers of the subscribers that sent a view.
    pub views: super::viewers::ViewStage,
    /// The [`ChainTable`] version the world's pose demand was set from (none: not yet, so
    /// the world evaluates every character).
    pub demand_version: Option<u64>,
    /// The scene's own metric series.
    pub scene_metrics: crate::metrics::SceneMetrics,
    pub pending_state: Vec<(u64, oneshot::Sender<Result<pb::SceneState>>)>,
    pub limits: Limits,
    /// The step or seek being run in slices, if any.
    pub advancing: Option<Advancing>,
    /// Messages that came while advancing and wait for its end (everything but reads),
    /// handled in order then. Empty whenever nothing is advancing.
    pub queued: VecDeque<Msg>,
    /// The scene's lease in a shared store (none in a store of one process).
    pub lease: Option<super::lease::Held>,
}

/// How long one slice of a step or seek runs before the scene thread serves reads.
const SLICE: Duration = Duration::from_millis(50);

/// What an accepted step or seek leaves to run: its ticks, whether they publish (a step's
/// do, a seek's jump), and the epoch before it.
pub(super) struct TicksToRun {
    ticks: u64,
    publish: bool,
    epoch: u64,
}

/// An accepted step or seek whose ticks are run in slices of [`SLICE`]; its caller is
/// answered when the last tick is done.
pub(super) struct Advancing {
    /// Ticks left to run.
    left: u64,
    /// The tick it ends on.
    target: u64,
    /// A step publishes every tick it runs (subscribers see it play); a seek jumps, and its
    /// subscribers resync at the end.
    publish: bool,
    /// The epoch before the operation (a seek changes it: chains are dropped at the end).
    epoch: u64,
    /// The answer, sent at the end.
    accepted: Accepted,
    reply: oneshot::Sender<Result<Accepted>>,
}

/// Builds a scene (replaying its journal) and starts its thread. Blocking: call it off the
/// async threads.
///
/// # Errors
/// [`ServiceError::InvalidArgument`] for a scenario that does not load.
pub fn start(
    spec: SceneSpec,
    store: Arc<Store>,
    library: Arc<AssetLibrary>,
    metrics: Arc<Metrics>,
    limits: Limits,
) -> Result<Arc<SceneHandle>> {
    // The lease first, then the journal: what a takeover reads is final for the old epoch.
    let mut lease = super::lease::take(&store, &spec.id)?;
    // Renewed meanwhile: a restore may take longer than the lease runs.
    let built = super::lease::renewing(lease.as_mut(), &store, || {
        let journal = store.journal(&spec.id)?;
        Actor::build(&spec, &journal, store.clone(), library, metrics, limits)
    });
    let mut actor = match built {
        Ok(a) => a,
        Err(e) => {
            if let Some(held) = &lease {
                let _ = store.release_lease(held.lease());
            }
            return Err(e);
        }
    };
    actor.lease = lease.map(|mut held| {
        held.publish_to(actor.info.clone());
        held
    });
    let (tx, rx) = mpsc::channel();
    let handle = Arc::new(SceneHandle {
        id: spec.id.clone(),
        tenant_id: spec.tenant_id.clone(),
        name: spec.name.clone(),
        info: actor.info.clone(),
        tx: Mutex::new(tx),
    });
    actor.publish_info();
    actor.metrics.scenes.inc();
    let info = actor.info.clone();
    std::thread::Builder::new()
        .name(format!("scene-{}", spec.id))
        .spawn(move || {
            actor.run(rx);
            info.stopped.store(true, Ordering::Relaxed);
        })
        .map_err(|e| ServiceError::Internal(format!("scene thread: {e}")))?;
    Ok(handle)
}

impl Actor {
    /// The scene as its store left it: the latest usable state snapshot (or the first
    /// scenario revision), the journal rows after it replayed, and the replay checked
    /// against the latest tick digest.
    pub(super) fn build(
        spec: &SceneSpec,
        journal: &[JournalRow],
        store: Arc<Store>,
        library: Arc<AssetLibrary>,
        metrics: Arc<Metrics>,
        limits: Limits,
    ) -> Result<Actor> {
        let (mut sim, from_seq) =
            restore_or_load(spec, &store, library, &metrics, &limits, journal)?;
        let (seq, idem) = replay_journal(&mut sim, journal, from_seq)?;
        check_replay(&spec.id, &mut sim, &store, &metrics, seq)?;
        let _ = check_revision_assets(&spec.id, &sim, &store);
        metrics.replayed_ticks.inc_by(sim.steps);
        tracing::info!(scene = %spec.id, tick = sim.tick(), from_state_snapshot = from_seq > 0, replayed_ticks = sim.steps, "scene restored");
        let scene_metrics = metrics.scene(&spec.id, &spec.tenant_id);
        Ok(Actor {
            id: spec.id.clone(),
            sim,
            store,
            metrics,
            info: Arc::new(SceneInfo::default()),
            seq,
            idem,
            subs: Vec::new(),
            chains: ChainTable::default(),
            views: super::viewers::ViewStage::default(),
            demand_version: None,
            scene_metrics,
            pending_state: Vec::new(),
            limits,
            advancing: None,
            queued: VecDeque::new(),
            lease: None,
        })
    }

    /// Publishes the live numbers the handle reads.
    pub(super) fn publish_info(&self) {
        let w = &self.sim.runner.scenario.world;
        self.info.tick.store(w.tick(), Ordering::Relaxed);
        self.info.paused.store(self.sim.paused, Ordering::Relaxed);
        self.info.tick_rate_hz.store(w.tick_hz(), Ordering::Relaxed);
        let drawn = super::assets::drawn_assets(&self.sim.assets);
        let mut shared = self
            .info
            .drawn
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        if shared.len() != drawn.len()
            || drawn
                .iter()
                .any(|(h, a)| !shared.get(h).is_some_and(|b| Arc::ptr_eq(a, b)))
        {
            *shared = drawn;
        }
        drop(shared);
        let n = w.characters().len() as u32;
        self.scene_metrics.characters.set(i64::from(n));
        self.scene_metrics.subscribers.set(self.subs.len() as i64);
        let old = self.info.characters.swap(n, Ordering::Relaxed);
        self.metrics
            .characters
            .inc_by(i64::from(n) - i64::from(old));
    }

    /// The fencing epoch of the scene's writes, when it holds a lease.
    fn fence(&self) -> Option<u64> {
        self.lease.as_ref().map(|l| l.lease().epoch)
    }

    fn save_state(&self) {
        match self.sim.save() {
            Ok(bytes) => self.store.state_snapshot_fenced(
                &self.id,
                self.seq,
                self.sim.tick(),
                bytes,
                self.fence(),
            ),
            Err(e) => tracing::error!(scene = %self.id, "{e}"),
        }
    }

    fn snapshot(&mut self) {
        let digest = checkpoint_digest(&mut self.sim);
        let s = Snapshot {
            scene_id: self.id.clone(),
            seq: self.seq,
            tick: self.sim.tick(),
            digest,
        };
        self.store.snapshot_fenced(s, self.fence());
    }

    /// The thread's loop: a message or the next tick, whichever comes first; while a step
    /// or seek runs, a slice of it, then the reads that came meanwhile.
    fn run(mut self, rx: mpsc::Receiver<Msg>) {
        let mut next = Instant::now();
        loop {
            if !self.keep_lease() {
                return;
            }
            if self.advancing.is_some() {
                self.advance_slice();
                while let Ok(m) = rx.try_recv() {
                    self.while_advancing(m);
                }
                if self.advancing.is_none() {
                    next = Instant::now();
                    if self.drain_queued() {
                        return;
                    }
                }
                continue;
            }
            let period =
                Duration::from_secs_f64(1.0 / f64::from(self.sim.runner.scenario.world.tick_hz()));
            let wait = if self.sim.paused {
                Duration::from_millis(50)
            } else {
                next.saturating_duration_since(Instant::now())
            };
            match rx.recv_timeout(wait) {
                Ok(m) => {
                    let was_paused = self.sim.paused;
                    if self.dispatch(m) {
                        return;
                    }
                    if was_paused && !self.sim.paused {
                        next = Instant::now();
                    }
                    continue;
                }
                Err(mpsc::RecvTimeoutError::Timeout) => {}
                Err(mpsc::RecvTimeoutError::Disconnected) => return,
            }
            if self.sim.paused {
                if self.subs.iter().any(|s| s.state.behind_since.is_some()) {
                    let now = self.sim.tick();
                    self.fan_out(now, true);
                }
                continue;
            }
            if Instant::now() < next {
                continue;
            }
            self.tick_live();
            next += period;
            let late = Instant::now().saturating_duration_since(next);
            if late > period {
                self.metrics.tick_overruns.inc();
                next = Instant::now();
            }
        }
    }

    /// Renews the scene's lease when due; on losing it, closes the subscribers (they
    /// reconnect to the new owner) and answers `false`: the thread ends without writing.
    fn keep_lease(&mut self) -> bool {
        let Some(held) = self.lease.as_mut() else {
            return true;
        };
        // A write that failed or was fenced: the journal may lack what was applied here,
        // so the scene is restored from the store (here or by another sim).
        let write_failed = self.store.take_write_failure(&self.id);
        if !write_failed && held.keep(&self.store) {
            return true;
        }
        tracing::warn!(scene = %self.id, epoch = held.lease().epoch, write_failed, "the scene's lease was lost or its write failed: stepping down");
        let _ = self.store.release_lease(held.lease());
        self.metrics.lease_step_downs.inc();
        self.close_all(&pb::Close {
            code: super::close_code::GOING_AWAY,
            reason: "the scene moved to another server (its lease was taken over); reconnect"
                .into(),
        });
        self.metrics.scenes.dec();
        self.metrics.forget_scene(&self.scene_metrics);
        false
    }

    /// Handles a message; true when it stopped the scene.
    fn dispatch(&mut self, m: Msg) -> bool {
        if let Msg::Shutdown(close, reply) = m {
            self.stop(&close);
            let _ = reply.send(());
            return true;
        }
        self.handle(m);
        false
    }

    /// A message that came while a step or seek runs: state requests are answered now (a
    /// step's subscriptions open now too), everything else waits for its end.
    fn while_advancing(&mut self, m: Msg) {
        let publishing = self.advancing.as_ref().is_some_and(|a| a.publish);
        match m {
            Msg::State(tick, reply) => self.state_at(tick, reply),
            Msg::Refresh(reply) => {
                self.publish_info();
                let _ = reply.send(());
            }
            Msg::Subscribe(..) if publishing => self.handle(m),
            other => self.queued.push_back(other),
        }
    }

    /// Handles the messages that waited for a step or seek, in order, until one starts
    /// another; true when one stopped the scene.
    fn drain_queued(&mut self) -> bool {
        while self.advancing.is_none() {
            let Some(m) = self.queued.pop_front() else {
                break;
            };
            if self.dispatch(m) {
                return true;
            }
        }
        false
    }

    /// Runs the current step or seek for one [`SLICE`] (at least a tick); at its last tick,
    /// finishes the operation and answers its caller.
    fn advance_slice(&mut self) {
        let t0 = Instant::now();
        loop {
            let publish = match &self.advancing {
                Some(a) if a.left > 0 => a.publish,
                _ => break,
            };
            if publish {
                self.tick_live();
            } else {
                self.sim.step();
            }
            if let Some(a) = self.advancing.as_mut() {
                a.left -= 1;
            }
            if t0.elapsed() >= SLICE {
                break;
            }
        }
        if self.advancing.as_ref().is_some_and(|a| a.left == 0)
            && let Some(a) = self.advancing.take()
        {
            self.finish_op(a.epoch, true);
            let _ = a.reply.send(Ok(a.accepted));
        } else {
            self.publish_info();
        }
    }

    /// Closes every subscriber with `close`, writes the final snapshots.
    fn stop(&mut self, close: &pb::Close) {
        self.close_all(close);
        self.snapshot();
        self.save_state();
        // Let go at once: another process can take the scene without waiting for the TTL.
        // Writes still queued carry this epoch and are refused once it has.
        if let Some(held) = &self.lease {
            let _ = self.store.release_lease(held.lease());
        }
        self.metrics.scenes.dec();
        self.metrics
            .characters
            .dec_by(i64::from(self.info.characters.load(Ordering::Relaxed)));
        self.metrics.forget_scene(&self.scene_metrics);
    }

    /// One tick of the world and its publication, timed.
    pub(super) fn tick_live(&mut self) {
        let t0 = Instant::now();
        self.sim.step();
        self.after_tick();
        let seconds = t0.elapsed().as_secs_f64();
        self.metrics.tick_seconds.observe(seconds);
        self.scene_metrics.tick_seconds.observe(seconds);
    }

    /// What follows a tick: publication, snapshots, live numbers, waiting state requests.
    pub(super) fn after_tick(&mut self) {
        let tick = self.sim.tick();
        self.publish(tick);
        // Inside a step or seek the journal's last row (`self.seq`) is that operation, not
        // yet fully applied: a snapshot taken now would be labelled as if it were, and a
        // restore from it would skip the operation's remaining ticks. Its snapshots are
        // taken when it finishes (`finish_op`).
        let mid_op = self.advancing.is_some();
        if !mid_op && tick.is_multiple_of(self.limits.snapshot_every_ticks) {
            self.snapshot();
        }
        if !mid_op && tick.is_multiple_of(self.limits.state_snapshot_every_ticks) {
            self.save_state();
        }
        self.publish_info();
        let mut i = 0;
        while i < self.pending_state.len() {
            if self.pending_state[i].0 <= tick {
                let (_, reply) = self.pending_state.swap_remove(i);
                let _ = reply.send(Ok(self.sim.state(&self.id)));
            } else {
                i += 1;
            }
        }
    }

    fn handle(&mut self, m: Msg) {
        match m {
            Msg::Op(op, max_characters, reply) => match self.accept(op, max_characters) {
                Ok((accepted, None)) => {
                    let _ = reply.send(Ok(accepted));
                }
                Ok((accepted, Some(run))) => {
                    self.advancing = Some(Advancing {
                        left: run.ticks,
                        target: self.sim.tick() + run.ticks,
                        publish: run.publish,
                        epoch: run.epoch,
                        accepted,
                        reply,
                    });
                }
                Err(e) => {
                    let _ = reply.send(Err(e));
                }
            },
            Msg::State(tick, reply) => self.state_at(tick, reply),
            Msg::Refresh(reply) => {
                self.publish_info();
                let _ = reply.send(());
            }
            Msg::Render(_, reply) => {
                let _ = reply.send(Err(ServiceError::Internal(
                    "a scene of this process is rendered by the app, not its thread".into(),
                )));
            }
            Msg::Subscribe(req, transport, reply) => {
                let r = self.add_subscriber(&req, &transport);
                let joined = r.is_ok();
                let _ = reply.send(r);
                if joined && self.sim.paused {
                    self.join_paused();
                }
            }
            Msg::Shutdown(..) => {}
        }
    }

    /// Answers a state request now, refuses it, or keeps it until its tick.
    fn state_at(&mut self, tick: u64, reply: oneshot::Sender<Result<pb::SceneState>>) {
        let now = self.sim.tick();
        if tick == 0 || tick == now {
            let _ = reply.send(Ok(self.sim.state(&self.id)));
        } else if tick < now {
            let _ = reply.send(Err(ServiceError::FailedPrecondition(format!(
                "tick {tick} is past (the scene is at {now}); only the current state is kept: seek to it"
            ))));
        } else if self.sim.paused
            && !self
                .advancing
                .as_ref()
                .is_some_and(|a| a.publish && tick <= a.target)
        {
            let _ = reply.send(Err(ServiceError::FailedPrecondition(format!(
                "the scene is paused at tick {now}; step it to reach {tick}"
            ))));
        } else {
            self.pending_state.retain(|(_, r)| !r.is_closed());
            self.pending_state.push((tick, reply));
        }
    }

    /// Checks a new operation ([`Sim::check_acceptance`]), applies it and journals it (an
    /// idempotency key seen before answers as it did then, unapplied and unchecked). A
    /// step or seek comes back with the [`TicksToRun`]: the actor runs them in slices and
    /// answers at the end.
    fn accept(&mut self, op: Op, max_characters: usize) -> Result<(Accepted, Option<TicksToRun>)> {
        let key = op.idempotency_key().to_owned();
        if !key.is_empty() {
            if key.len() > 128 {
                return Err(ServiceError::InvalidArgument(
                    "idempotency_key is at most 128 bytes".into(),
                ));
            }
            if let Some(r) = self.idem.get(&key) {
                let accepted = Accepted {
                    response: r.clone(),
                    commit: None,
                };
                return Ok((accepted, None));
            }
        }
        self.sim.check_acceptance(&op, max_characters)?;
        let after = self.sim.tick();
        let epoch = self.sim.epoch;
        self.sim.op_seq = self.seq + 1;
        let outcome = self.sim.execute(&op)?;
        if let Op::Scenario(req) = &op {
            match self.store.add_scenario_revision(&self.id, &req.scenario) {
                Ok(()) => {
                    let _ = check_revision_assets(&self.id, &self.sim, &self.store);
                }
                Err(e) => tracing::error!("scenario revision not stored: {e}"),
            }
        }
        self.seq += 1;
        let response = outcome.response_bytes(self.seq);
        let row = JournalRow {
            scene_id: self.id.clone(),
            seq: self.seq,
            after_tick: after,
            kind: op.kind().to_owned(),
            body: op.encode(),
            idempotency_key: (!key.is_empty()).then(|| key.clone()),
            response: response.clone(),
        };
        let commit = match &self.lease {
            Some(held) => self.store.append_journal_fenced(row, held.lease())?,
            None => self.store.append_journal(row)?,
        };
        if !key.is_empty() {
            self.idem.insert(key, response.clone());
        }
        let accepted = Accepted {
            response,
            commit: Some(commit),
        };
        if outcome.advance > 0 {
            // A step publishes each tick; a seek (which changed the epoch) jumps.
            let publish = self.sim.epoch == epoch;
            let run = TicksToRun {
                ticks: outcome.advance,
                publish,
                epoch,
            };
            return Ok((accepted, Some(run)));
        }
        self.finish_op(epoch, matches!(op, Op::Control(_)));
        Ok((accepted, None))
    }

    /// What follows an operation once its ticks are run: a new epoch drops the chains and
    /// publishes the tick (subscribers resync), a control call writes a checkpoint and a
    /// state snapshot (labelled with its own journal row, now applied).
    fn finish_op(&mut self, epoch: u64, control: bool) {
        if self.sim.epoch != epoch {
            self.chains.clear();
            self.after_tick();
        }
        if control {
            self.snapshot();
            self.save_state();
        }
        self.publish_info();
    }

    /// Adds a subscriber; its members join on its first due tick.
    pub(super) fn add_subscriber(
        &mut self,
        req: &pb::SubscribeRequest,
        transport: &str,
    ) -> Result<Subscription> {
        let options = SubOptions::from_request(req)?;
        options.check_joints(self.sim.assets.held())?;
        let (tx, rx) = tokio::sync::mpsc::channel(self.limits.subscriber_queue);
        let control = Arc::new(SubControl::default());
        let gauge = self.metrics.subscribers_of(transport);
        gauge.inc();
        let ack = pb::SubscribeAck {
            scene_id: self.id.clone(),
            tick_rate_hz: self.sim.runner.scenario.world.tick_hz(),
            rate_divisor: options.rate,
            profile: options.wire_profile() as i32,
        };
        self.subs.push(Sub {
            options,
            tx,
            control: control.clone(),
            gauge,
            state: SubState {
                epoch: self.sim.epoch,
                ..SubState::default()
            },
            viewer: None,
        });
        Ok(Subscription { ack, rx, control })
    }

    fn close_all(&mut self, close: &pb::Close) {
        for s in self.subs.drain(..) {
            s.control.set_close(close.code, &close.reason);
            membership::release_all(s, &mut self.chains);
        }
        self.chains.clear();
    }
}

/// The scene's simulation from its latest usable state snapshot, or from its first scenario
/// revision; with the journal sequence number the snapshot covers (0: none).
fn restore_or_load(
    spec: &SceneSpec,
    store: &Store,
    library: Arc<AssetLibrary>,
    metrics: &Metrics,
    limits: &Limits,
    journal: &[JournalRow],
) -> Result<(Sim, u64)> {
    let saved = store.last_state_snapshot(&spec.id).map_err(|e| {
        damaged(format!(
            "its latest state snapshot row cannot be read ({e})"
        ))
    })?;
    let restored = saved.and_then(|(seq, tick, bytes)| {
        match Sim::restore(library.clone(), &spec.tenant_id, &bytes, limits.clone(), journal) {
            Ok(sim) => Some((sim, seq)),
            Err(e) => {
                tracing::error!(scene = %spec.id, tick, "state snapshot not usable, replaying from the start: {e}");
                None
            }
        }
    });
    if let Some(restored) = restored {
        metrics.state_restores.inc();
        return Ok(restored);
    }
    let mut sim = Sim::new(library, &spec.tenant_id, &spec.scenario, limits.clone())
        .map_err(|e| damaged(format!("its scenario no longer loads: {}", e.detail())))?;
    if spec.tick_rate_hz != 0 {
        sim.runner
            .scenario
            .world
            .set_tick_hz(spec.tick_rate_hz)
            .map_err(|e| ServiceError::InvalidArgument(e.to_string()))?;
    }
    Ok((sim, 0))
}

/// A stored state that cannot be restored: the scene is listed damaged with this reason.
fn damaged(reason: String) -> ServiceError {
    ServiceError::FailedPrecondition(reason)
}

/// Replays the journal rows after `from_seq` (every row's response is remembered by its
/// idempotency key); returns the last sequence number and those responses. A row that no
/// longer decodes or applies (an asset gone from the store) is an error: the scene would
/// not be the one its clients were answered for.
fn replay_journal(
    sim: &mut Sim,
    journal: &[JournalRow],
    from_seq: u64,
) -> Result<(u64, HashMap<String, Vec<u8>>)> {
    let mut idem = HashMap::new();
    let mut seq = 0;
    for row in journal {
        if let Some(k) = &row.idempotency_key {
            idem.insert(k.clone(), row.response.clone());
        }
        seq = row.seq;
        if row.seq <= from_seq {
            continue;
        }
        sim.advance_to(row.after_tick);
        sim.op_seq = row.seq;
        let op = Op::decode(&row.kind, &row.body).map_err(|e| {
            damaged(format!(
                "journal row {} ({}) cannot be decoded ({})",
                row.seq,
                row.kind,
                e.detail()
            ))
        })?;
        let o = sim.execute(&op).map_err(|e| {
            damaged(format!(
                "journal row {} ({}) no longer applies: {}",
                row.seq,
                row.kind,
                e.detail()
            ))
        })?;
        for _ in 0..o.advance {
            sim.step();
        }
    }
    Ok((seq, idem))
}

/// Runs to the latest tick digest the store holds and compares (a mismatch is counted and
/// logged: the replay computed other ticks than the live scene did).
fn check_replay(
    scene: &str,
    sim: &mut Sim,
    store: &Store,
    metrics: &Metrics,
    seq: u64,
) -> Result<()> {
    if let Some(snap) = store.last_snapshot(scene, seq)? {
        sim.advance_to(snap.tick);
        if sim.tick() != snap.tick {
            return Ok(());
        }
        if !snap.digest.starts_with(CHECKPOINT_VERSION) {
            // Written before the digest covered state words (`rigstream_sim::digest`): its
            // value cannot be recomputed, so it is not compared.
            tracing::info!(scene = %scene, tick = snap.tick, "checkpoint from an older digest definition: not compared");
        } else if checkpoint_digest(sim) != snap.digest {
            metrics.replay_mismatches.inc();
            tracing::error!(scene = %scene, tick = snap.tick, stored = %snap.digest, replayed = %checkpoint_digest(sim), "replay digest differs from the snapshot");
        }
    }
    Ok(())
}

/// The prefix of checkpoint digests written by [`checkpoint_digest`].
const CHECKPOINT_VERSION: &str = "2:";

/// A checkpoint's digest: the tick-digest chain and the pose digest of the current tick
/// (`2:CHAIN:POSES`, hex), so a replay is checked against the poses too.
fn checkpoint_digest(sim: &mut Sim) -> String {
    // Every pose of the tick, those no subscriber watched evaluated now.
    sim.runner.scenario.world.ensure_all_poses();
    format!(
        "{CHECKPOINT_VERSION}{}:{}",
        sim.runner.digest_hex(),
        sim.runner.pose_digest_hex()
    )
}

/// Compares the content hashes the scene's scenario files resolve to now with those its
/// latest revision recorded: a file name that now resolves to other bytes (an upload under
/// the same name shadowing the bundled file, a store restored from elsewhere) is warned about,
/// since the scene no longer replays what it was created with. A revision with no record yet
/// gets one. Returns the files that now resolve otherwise.
pub(super) fn check_revision_assets(scene: &str, sim: &Sim, store: &Store) -> Vec<String> {
    let now: Vec<(String, String)> = sim
        .assets
        .files
        .iter()
        .map(|(f, h)| (f.clone(), h.clone()))
        .collect();
    let recorded = match store.revision_assets(scene) {
        Ok(r) => r,
        Err(e) => {
            tracing::warn!(scene = %scene, "revision assets unreadable: {e}");
            return Vec::new();
        }
    };
    if recorded.is_empty() {
        if let Err(e) = store.record_revision_assets(scene, &now) {
            tracing::warn!(scene = %scene, "revision assets not recorded: {e}");
        }
        return Vec::new();
    }
    let mut changed = Vec::new();
    for (file, was) in &recorded {
        if let Some(is) = sim.assets.files.get(file)
            && is != was
        {
            tracing::warn!(scene = %scene, file = %file, recorded = %was, now = %is, "a scenario file now resolves to other bytes than its revision recorded");
            changed.push(file.clone());
        }
    }
    changed
}
