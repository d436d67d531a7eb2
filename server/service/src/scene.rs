//! One scene: a simulated world on its own thread, advancing on a real-time fixed tick,
//! applying control operations between ticks, journaling them, and fanning encoded frames
//! out to its subscribers (encoded once per chain per tick, sent through bounded queues).
//!
//! Everything a scene does to its world goes through [`Sim::execute`], both live and when a
//! restart replays the journal, so a replay computes the same ticks bit for bit.

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, mpsc};
use std::time::{Duration, Instant};

use prost::Message;
use rayon::prelude::*;
use rigstream_anim::Transform;
use rigstream_anim::glam::Vec3;
use rigstream_codec::{
    ChainKey, ChainSource, Channels, CharacterChains, PoseRef, Profile, channels_from_clip,
};
use rigstream_proto::v1 as pb;
use rigstream_scenario::{Runner, Scenario};
use rigstream_sim::{CharacterAsset, Command, IkChain, LayerDef, NO_CLIP};
use tokio::sync::oneshot;

use crate::config::Limits;
use crate::convert;
use crate::error::{Result, ServiceError};
use crate::library::{AssetLibrary, Imported};
use crate::metrics::Metrics;
use crate::store::{JournalRow, Snapshot, Store};

/// WebSocket close codes (also the `Close.code` of gRPC streams).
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

/// A journaled operation on a scene: the request exactly as the client sent it.
#[derive(Debug, Clone, PartialEq)]
pub enum Op {
    /// Controller commands.
    Commands(pb::CommandRequest),
    /// Spawn a character.
    Spawn(pb::SpawnCharacterRequest),
    /// Despawn a character.
    Despawn(pb::DespawnCharacterRequest),
    /// Pause, step, seek, tick rate.
    Control(pb::SceneControlRequest),
    /// Replace the scene's content with a scenario (the clock restarts at 0).
    Scenario(pb::RunScenarioRequest),
}

impl Op {
    fn kind(&self) -> &'static str {
        match self {
            Op::Commands(_) => "commands",
            Op::Spawn(_) => "spawn",
            Op::Despawn(_) => "despawn",
            Op::Control(_) => "control",
            Op::Scenario(_) => "scenario",
        }
    }

    fn encode(&self) -> Vec<u8> {
        match self {
            Op::Commands(m) => m.encode_to_vec(),
            Op::Spawn(m) => m.encode_to_vec(),
            Op::Despawn(m) => m.encode_to_vec(),
            Op::Control(m) => m.encode_to_vec(),
            Op::Scenario(m) => m.encode_to_vec(),
        }
    }

    fn decode(kind: &str, body: &[u8]) -> Result<Op> {
        let e = |e: prost::DecodeError| ServiceError::Internal(format!("journal row: {e}"));
        Ok(match kind {
            "commands" => Op::Commands(pb::CommandRequest::decode(body).map_err(e)?),
            "spawn" => Op::Spawn(pb::SpawnCharacterRequest::decode(body).map_err(e)?),
            "despawn" => Op::Despawn(pb::DespawnCharacterRequest::decode(body).map_err(e)?),
            "control" => Op::Control(pb::SceneControlRequest::decode(body).map_err(e)?),
            "scenario" => Op::Scenario(pb::RunScenarioRequest::decode(body).map_err(e)?),
            other => {
                return Err(ServiceError::Internal(format!(
                    "journal row of unknown kind `{other}`"
                )));
            }
        })
    }

    fn idempotency_key(&self) -> &str {
        match self {
            Op::Commands(m) => &m.idempotency_key,
            Op::Spawn(m) => &m.idempotency_key,
            Op::Despawn(m) => &m.idempotency_key,
            Op::Control(m) => &m.idempotency_key,
            Op::Scenario(m) => &m.idempotency_key,
        }
    }
}

/// What an accepted operation answers: the response (an encoded `Ack` or
/// `SpawnCharacterResponse`) and, unless it repeats an idempotency key, its journal commit.
#[derive(Debug)]
pub struct Accepted {
    /// Encoded response.
    pub response: Vec<u8>,
    /// Resolves when the journal row is committed.
    pub commit: Option<oneshot::Receiver<Result<()>>>,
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
}

/// Shared between a subscription's transport and its scene.
#[derive(Debug, Default)]
pub struct SubControl {
    /// The client asked for keyframes.
    pub resync: AtomicBool,
    /// Why the server ended the subscription (read once the queue ends).
    pub close: Mutex<Option<pb::Close>>,
}

impl SubControl {
    /// The close reason, if the server closed the subscription.
    pub fn close_reason(&self) -> Option<pb::Close> {
        self.close
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .clone()
    }

    fn set_close(&self, code: u32, reason: &str) {
        *self
            .close
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner) = Some(pb::Close {
            code,
            reason: reason.to_owned(),
        });
    }
}

/// A tick's messages for one subscriber (characters added, then the frame).
pub type Batch = Vec<pb::ServerMessage>;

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

enum Msg {
    Op(Op, oneshot::Sender<Result<Accepted>>),
    State(u64, oneshot::Sender<Result<pb::SceneState>>),
    Subscribe(
        Box<pb::SubscribeRequest>,
        String,
        oneshot::Sender<Result<Subscription>>,
    ),
    Shutdown(pb::Close, oneshot::Sender<()>),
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
    tx: Mutex<mpsc::Sender<Msg>>,
}

impl SceneHandle {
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

    /// Applies an operation; the answer comes once it is applied (commit pending).
    ///
    /// # Errors
    /// What the scene refuses.
    pub async fn op(&self, op: Op) -> Result<Accepted> {
        self.ask(|tx| Msg::Op(op, tx)).await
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
        }
    }
}

/// What characters of one kind need on the wire.
#[derive(Debug)]
struct AssetEntry {
    imported: Arc<Imported>,
    source: ChainSource,
}

fn chain_source(a: &CharacterAsset) -> ChainSource {
    let n = a.skeleton.joint_count();
    let mut channels = vec![Channels::NONE; n];
    for clip in &a.clips {
        for (c, k) in channels
            .iter_mut()
            .zip(channels_from_clip(&a.skeleton, clip))
        {
            c.rotation |= k.rotation;
            c.translation |= k.translation;
            c.scale |= k.scale;
        }
    }
    for chain in &a.ik {
        let joints: Vec<u16> = match chain {
            IkChain::TwoBone { root, mid, .. } => vec![*root, *mid],
            IkChain::LookAt { joint, .. } => vec![*joint],
        };
        for j in joints {
            channels[j as usize].rotation = true;
        }
    }
    ChainSource {
        parents: a.skeleton.parents().to_vec(),
        rest: a.skeleton.rest_pose().to_vec(),
        channels,
        world: Channels::ALL,
        morph_defaults: a.skeleton.default_morph_weights(),
        physics: false,
    }
}

fn asset_key(a: &Arc<CharacterAsset>) -> usize {
    Arc::as_ptr(a) as usize
}

/// The deterministic part of a scene: its world and everything that changes it.
struct Sim {
    tenant_id: String,
    library: Arc<AssetLibrary>,
    runner: Runner,
    scenario_text: String,
    assets: HashMap<usize, Arc<AssetEntry>>,
    by_hash: HashMap<String, Arc<CharacterAsset>>,
    /// What a saved state calls each asset: `scenario:<name>` or `hash:<sha256>`.
    keys: HashMap<usize, String>,
    /// Operations since the last scenario load, for seeking back.
    history: Vec<(u64, Op)>,
    paused: bool,
    /// Bumped whenever the world is rebuilt or jumps: subscribers resync.
    epoch: u64,
    limits: Limits,
}

/// What an operation did, beyond its response.
struct Outcome {
    /// The tick it applies at.
    tick: u64,
    /// Spawned character.
    character: Option<u32>,
    /// Ticks to step now (step).
    advance: u64,
}

const SCENE_PATH: &str = "scene.toml";

/// A scene's saved state (the `state_snapshots` rows).
#[derive(serde::Serialize, serde::Deserialize)]
struct SavedScene {
    scenario: String,
    paused: bool,
    history: Vec<(u64, String, Vec<u8>)>,
    runner: rigstream_scenario::RunnerState,
}

fn scenario_keys(runner: &Runner) -> HashMap<usize, String> {
    runner
        .scenario
        .assets
        .iter()
        .map(|(n, a)| (asset_key(a), format!("scenario:{n}")))
        .collect()
}

/// A loaded scenario: its runner, the wire side of its assets, and its assets by hash.
type Loaded = (
    Runner,
    HashMap<usize, Arc<AssetEntry>>,
    HashMap<String, Arc<CharacterAsset>>,
);

fn load_scenario(library: &AssetLibrary, tenant: &str, text: &str) -> Result<Loaded> {
    let resolved = std::cell::RefCell::new(HashMap::<String, Arc<Imported>>::new());
    let resolve = |file: &str, _unit_scale: f32| {
        let imported = library.resolve(tenant, file)?;
        let asset = (*imported.asset).clone();
        resolved.borrow_mut().insert(file.to_owned(), imported);
        Ok(asset)
    };
    let scenario = Scenario::from_str_with(text, Path::new(SCENE_PATH), 0, &resolve)
        .map_err(|e| ServiceError::InvalidArgument(format!("scenario {e}")))?;
    let resolved = resolved.into_inner();
    let mut assets = HashMap::new();
    let mut by_hash = HashMap::new();
    for (name, ca) in &scenario.assets {
        let Some(imported) = scenario.asset_files.get(name).and_then(|f| resolved.get(f)) else {
            continue;
        };
        assets.insert(
            asset_key(ca),
            Arc::new(AssetEntry {
                imported: imported.clone(),
                source: chain_source(ca),
            }),
        );
        by_hash
            .entry(imported.row.hash.clone())
            .or_insert_with(|| ca.clone());
    }
    Ok((Runner::new(scenario), assets, by_hash))
}

impl Sim {
    fn new(library: Arc<AssetLibrary>, tenant: &str, text: &str, limits: Limits) -> Result<Sim> {
        let (runner, assets, by_hash) = load_scenario(&library, tenant, text)?;
        let keys = scenario_keys(&runner);
        Ok(Sim {
            tenant_id: tenant.to_owned(),
            library,
            runner,
            scenario_text: text.to_owned(),
            assets,
            by_hash,
            keys,
            history: Vec::new(),
            paused: false,
            epoch: 0,
            limits,
        })
    }

    fn tick(&self) -> u64 {
        self.runner.scenario.world.tick()
    }

    fn step(&mut self) {
        self.runner.step();
        // Commands that turned invalid by their tick (a despawned character, an impulse on a
        // bone that still follows the animation): logged, not kept (the list would grow for
        // as long as the scene runs).
        for refused in self.runner.refused.drain(..) {
            tracing::warn!("command refused at its tick: {refused}");
        }
    }

    fn advance_to(&mut self, tick: u64) {
        while self.tick() < tick {
            self.step();
        }
    }

    fn character_asset(&self, id: u64) -> Result<Arc<CharacterAsset>> {
        u32::try_from(id)
            .ok()
            .and_then(|id| self.runner.scenario.world.character(id))
            .map(|c| c.asset.clone())
            .ok_or_else(|| {
                ServiceError::NotFound(format!(
                    "no character {id} in this scene; GET its state for the ids"
                ))
            })
    }

    fn asset_for_hash(&mut self, hash: &str) -> Result<Arc<CharacterAsset>> {
        if let Some(a) = self.by_hash.get(hash) {
            return Ok(a.clone());
        }
        let imported = self.library.get(&self.tenant_id, hash)?;
        let a = &imported.asset;
        let mut ca = CharacterAsset::new(
            imported.row.name.clone(),
            a.skeleton.clone(),
            a.clips.clone(),
            vec![LayerDef {
                name: "base".into(),
                ..Default::default()
            }],
            None,
        )
        .map_err(|e| ServiceError::InvalidArgument(format!("asset {hash}: {e}")))?;
        ca.morph_names = a.morph_target_names.iter().flatten().cloned().collect();
        let ca = Arc::new(ca);
        self.assets.insert(
            asset_key(&ca),
            Arc::new(AssetEntry {
                imported: imported.clone(),
                source: chain_source(&ca),
            }),
        );
        self.by_hash.insert(hash.to_owned(), ca.clone());
        self.keys.insert(asset_key(&ca), format!("hash:{hash}"));
        Ok(ca)
    }

    /// The scene's saved state (JSON): scenario, pause, seek history and the runner.
    fn save(&self) -> Result<Vec<u8>> {
        let keys = &self.keys;
        let snap = SavedScene {
            scenario: self.scenario_text.clone(),
            paused: self.paused,
            history: self
                .history
                .iter()
                .map(|(t, op)| (*t, op.kind().to_owned(), op.encode()))
                .collect(),
            runner: self
                .runner
                .save(|a| keys.get(&asset_key(a)).cloned().unwrap_or_default()),
        };
        serde_json::to_vec(&snap)
            .map_err(|e| ServiceError::Internal(format!("state snapshot: {e}")))
    }

    /// A scene continued from a saved state.
    fn restore(
        library: Arc<AssetLibrary>,
        tenant: &str,
        bytes: &[u8],
        limits: Limits,
    ) -> Result<Sim> {
        let snap: SavedScene = serde_json::from_slice(bytes)
            .map_err(|e| ServiceError::Internal(format!("state snapshot: {e}")))?;
        let mut sim = Sim::new(library, tenant, &snap.scenario, limits)?;
        for c in &snap.runner.world.characters {
            if let Some(hash) = c.asset.strip_prefix("hash:") {
                sim.asset_for_hash(hash)?;
            }
        }
        let by_key: HashMap<String, Arc<CharacterAsset>> = {
            let mut m: HashMap<String, Arc<CharacterAsset>> = sim
                .runner
                .scenario
                .assets
                .iter()
                .map(|(n, a)| (format!("scenario:{n}"), a.clone()))
                .collect();
            for (h, a) in &sim.by_hash {
                m.entry(format!("hash:{h}")).or_insert_with(|| a.clone());
            }
            m
        };
        sim.runner
            .restore(snap.runner, |k| by_key.get(k).cloned())
            .map_err(|e| ServiceError::Internal(e.to_string()))?;
        sim.paused = snap.paused;
        sim.history = snap
            .history
            .into_iter()
            .map(|(t, kind, body)| Op::decode(&kind, &body).map(|op| (t, op)))
            .collect::<Result<_>>()?;
        Ok(sim)
    }

    fn rebuild(&mut self, text: &str) -> Result<()> {
        let (runner, assets, by_hash) = load_scenario(&self.library, &self.tenant_id, text)?;
        self.keys = scenario_keys(&runner);
        self.runner = runner;
        self.assets = assets;
        self.by_hash = by_hash;
        self.scenario_text = text.to_owned();
        self.epoch += 1;
        Ok(())
    }

    /// Applies an operation to the world (live and in replay alike).
    fn execute(&mut self, op: &Op) -> Result<Outcome> {
        let now = self.tick();
        let next = now + 1;
        let mut out = Outcome {
            tick: next,
            character: None,
            advance: 0,
        };
        match op {
            Op::Commands(req) => {
                if req.commands.len() > self.limits.commands_per_request {
                    return Err(ServiceError::TooLarge(format!(
                        "{} commands in one request; the limit is {}",
                        req.commands.len(),
                        self.limits.commands_per_request
                    )));
                }
                let at = if req.at_tick == 0 { next } else { req.at_tick };
                if at <= now {
                    return Err(ServiceError::InvalidArgument(format!(
                        "at_tick {at} is in the past: the scene is at tick {now}"
                    )));
                }
                if at - now > self.limits.max_jump_ticks {
                    return Err(ServiceError::InvalidArgument(format!(
                        "at_tick {at} is more than {} ticks ahead",
                        self.limits.max_jump_ticks
                    )));
                }
                let mut resolved: Vec<(u32, Command)> = Vec::with_capacity(req.commands.len());
                for (i, c) in req.commands.iter().enumerate() {
                    let asset = self.character_asset(c.character_id).map_err(|e| {
                        ServiceError::InvalidArgument(format!("commands[{i}]: {e}"))
                    })?;
                    let cmd = convert::command(&asset, c).map_err(|e| {
                        ServiceError::InvalidArgument(format!("commands[{i}]: {e}"))
                    })?;
                    resolved.push((c.character_id as u32, cmd));
                }
                for (id, cmd) in resolved {
                    self.runner
                        .scenario
                        .world
                        .schedule(at, id, cmd)
                        .map_err(|e| ServiceError::InvalidArgument(e.to_string()))?;
                }
                out.tick = at;
            }
            Op::Spawn(req) => {
                let count = self.runner.scenario.world.characters().len();
                if count >= rigstream_scenario::MAX_CHARACTERS as usize {
                    return Err(ServiceError::QuotaExceeded(format!(
                        "a scene holds at most {} characters",
                        rigstream_scenario::MAX_CHARACTERS
                    )));
                }
                let asset = self.asset_for_hash(&req.asset_hash)?;
                let world = match &req.world {
                    Some(w) => convert::from_transform(w)?,
                    None => Transform::IDENTITY,
                };
                let clip = if req.clip.is_empty() {
                    None
                } else {
                    Some(convert::clip(&asset, &req.clip)?)
                };
                let id = self.runner.scenario.world.spawn(asset, world);
                if let Some(clip) = clip {
                    self.runner
                        .scenario
                        .world
                        .schedule(next, id, Command::play_looping(clip))
                        .map_err(|e| ServiceError::Internal(e.to_string()))?;
                }
                out.character = Some(id);
            }
            Op::Despawn(req) => {
                self.character_asset(req.character_id)?;
                self.runner
                    .scenario
                    .world
                    .despawn(req.character_id as u32)
                    .map_err(|e| ServiceError::NotFound(e.to_string()))?;
            }
            Op::Control(req) => {
                use pb::scene_control_request::Action;
                let action = req.action.as_ref().ok_or_else(|| {
                    ServiceError::InvalidArgument(
                        "set one of pause, step, seek_tick, tick_rate_hz".into(),
                    )
                })?;
                match *action {
                    Action::Pause(p) => {
                        self.paused = p;
                        out.tick = now;
                    }
                    Action::Step(n) => {
                        if !self.paused {
                            return Err(ServiceError::FailedPrecondition(
                                "step needs a paused scene: pause it first".into(),
                            ));
                        }
                        if n == 0 || u64::from(n) > self.limits.max_jump_ticks {
                            return Err(ServiceError::InvalidArgument(format!(
                                "step must be 1..={} ticks, got {n}",
                                self.limits.max_jump_ticks
                            )));
                        }
                        out.advance = u64::from(n);
                        out.tick = now + u64::from(n);
                    }
                    Action::SeekTick(t) => {
                        if t.abs_diff(now) > self.limits.max_jump_ticks {
                            return Err(ServiceError::InvalidArgument(format!(
                                "seek_tick {t} is more than {} ticks from tick {now}",
                                self.limits.max_jump_ticks
                            )));
                        }
                        if t < now {
                            let keep: Vec<(u64, Op)> = self
                                .history
                                .iter()
                                .filter(|(after, _)| *after < t)
                                .cloned()
                                .collect();
                            let text = self.scenario_text.clone();
                            self.rebuild(&text)?;
                            let paused = self.paused;
                            for (after, op) in &keep {
                                self.advance_to(*after);
                                let o = self.execute(op)?;
                                for _ in 0..o.advance {
                                    self.step();
                                }
                            }
                            self.paused = paused;
                            self.history = keep;
                        }
                        self.advance_to(t);
                        self.epoch += 1;
                        out.tick = t;
                        return Ok(out);
                    }
                    Action::TickRateHz(hz) => {
                        self.runner
                            .scenario
                            .world
                            .set_tick_hz(hz)
                            .map_err(|e| ServiceError::InvalidArgument(e.to_string()))?;
                    }
                }
            }
            Op::Scenario(req) => {
                if req.scenario.len() > 1 << 20 {
                    return Err(ServiceError::TooLarge(
                        "a scenario is at most 1 MiB of TOML".into(),
                    ));
                }
                self.rebuild(&req.scenario)?;
                self.history.clear();
                out.tick = 1;
                return Ok(out);
            }
        }
        if !matches!(
            op,
            Op::Control(pb::SceneControlRequest {
                action: Some(pb::scene_control_request::Action::Pause(_)),
                ..
            })
        ) {
            self.history.push((now, op.clone()));
        }
        Ok(out)
    }

    fn state(&self, scene_id: &str) -> pb::SceneState {
        let world = &self.runner.scenario.world;
        let t = world.tick() as f32 / world.tick_hz() as f32;
        let v = |p: [f32; 3]| pb::Vec3 {
            x: p[0],
            y: p[1],
            z: p[2],
        };
        pb::SceneState {
            scenario_camera: self
                .runner
                .scenario
                .camera_at(t)
                .map(|(p, target, fov)| pb::Camera {
                    position: Some(v(p)),
                    target: Some(v(target)),
                    fov_y_deg: fov,
                }),
            scene_id: scene_id.to_owned(),
            tick: world.tick(),
            digest: self.runner.digest_hex(),
            characters: world
                .characters()
                .iter()
                .map(|c| pb::CharacterState {
                    character_id: u64::from(c.id),
                    asset_hash: self
                        .assets
                        .get(&asset_key(&c.asset))
                        .map(|e| e.imported.row.hash.clone())
                        .unwrap_or_default(),
                    world: Some(convert::transform(&c.world)),
                    local: c.pose.iter().map(convert::transform).collect(),
                    physics_weight: c.physics_weight,
                    morph_weights: c.morph.clone(),
                })
                .collect(),
        }
    }
}

enum Filter {
    All,
    Ids(BTreeSet<u32>),
    Sphere(Vec3, f32),
}

struct Sub {
    filter: Filter,
    profile: Profile,
    rate: u32,
    joints: Option<Vec<String>>,
    events: bool,
    tx: tokio::sync::mpsc::Sender<Batch>,
    control: Arc<SubControl>,
    members: BTreeMap<u32, ChainKey>,
    fresh: BTreeSet<u32>,
    removed: Vec<u64>,
    event_buf: Vec<pb::Event>,
    behind_since: Option<u64>,
    skipped: u64,
    epoch: u64,
    gauge: prometheus_client::metrics::gauge::Gauge,
}

/// The scene thread's state.
struct Actor {
    id: String,
    sim: Sim,
    store: Arc<Store>,
    metrics: Arc<Metrics>,
    info: Arc<SceneInfo>,
    seq: u64,
    idem: HashMap<String, Vec<u8>>,
    subs: Vec<Sub>,
    chains: HashMap<u32, CharacterChains>,
    refs: HashMap<(u32, ChainKey), usize>,
    pending_state: Vec<(u64, oneshot::Sender<Result<pb::SceneState>>)>,
    limits: Limits,
}

fn response_bytes(o: &Outcome, seq: u64) -> Vec<u8> {
    let ack = pb::Ack {
        tick: o.tick,
        journal_seq: seq,
    };
    match o.character {
        Some(id) => pb::SpawnCharacterResponse {
            character_id: u64::from(id),
            ack: Some(ack),
        }
        .encode_to_vec(),
        None => ack.encode_to_vec(),
    }
}

fn now_unix_ns() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as i64)
}

/// Everything a scene thread starts from.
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

/// Builds a scene (replaying its journal) and starts its thread. Blocking: call it off the
/// async threads.
///
/// # Errors
/// [`ServiceError::InvalidArgument`] for a scenario that does not load.
pub fn start(
    spec: SceneSpec,
    journal: Vec<JournalRow>,
    store: Arc<Store>,
    library: Arc<AssetLibrary>,
    metrics: Arc<Metrics>,
    limits: Limits,
) -> Result<Arc<SceneHandle>> {
    let saved = store.last_state_snapshot(&spec.id)?;
    let restored = saved.and_then(|(seq, tick, bytes)| {
        match Sim::restore(library.clone(), &spec.tenant_id, &bytes, limits.clone()) {
            Ok(sim) => Some((sim, seq)),
            Err(e) => {
                tracing::error!(scene = %spec.id, tick, "state snapshot not usable, replaying from the start: {e}");
                None
            }
        }
    });
    let (mut sim, from_seq) = match restored {
        Some((sim, seq)) => {
            metrics.state_restores.inc();
            (sim, seq)
        }
        None => {
            let mut sim = Sim::new(library, &spec.tenant_id, &spec.scenario, limits.clone())?;
            if spec.tick_rate_hz != 0 {
                sim.runner
                    .scenario
                    .world
                    .set_tick_hz(spec.tick_rate_hz)
                    .map_err(|e| ServiceError::InvalidArgument(e.to_string()))?;
            }
            (sim, 0)
        }
    };
    let mut idem = HashMap::new();
    let mut seq = 0;
    for row in &journal {
        if let Some(k) = &row.idempotency_key {
            idem.insert(k.clone(), row.response.clone());
        }
        seq = row.seq;
        if row.seq <= from_seq {
            continue;
        }
        sim.advance_to(row.after_tick);
        let op = Op::decode(&row.kind, &row.body)?;
        match sim.execute(&op) {
            Ok(o) => {
                for _ in 0..o.advance {
                    sim.step();
                }
            }
            Err(e) => {
                tracing::error!(scene = %spec.id, seq = row.seq, "journal row refused on replay: {e}")
            }
        }
    }
    if let Some(snap) = store.last_snapshot(&spec.id, seq)? {
        sim.advance_to(snap.tick);
        if sim.tick() == snap.tick && sim.runner.digest_hex() != snap.digest {
            metrics.replay_mismatches.inc();
            tracing::error!(scene = %spec.id, tick = snap.tick, "replay digest differs from the snapshot");
        }
    }
    let info = Arc::new(SceneInfo::default());
    let (tx, rx) = mpsc::channel();
    let handle = Arc::new(SceneHandle {
        id: spec.id.clone(),
        tenant_id: spec.tenant_id.clone(),
        name: spec.name.clone(),
        info: info.clone(),
        tx: Mutex::new(tx),
    });
    let actor = Actor {
        id: spec.id.clone(),
        sim,
        store,
        metrics,
        info,
        seq,
        idem,
        subs: Vec::new(),
        chains: HashMap::new(),
        refs: HashMap::new(),
        pending_state: Vec::new(),
        limits,
    };
    actor.publish_info();
    actor.metrics.scenes.inc();
    std::thread::Builder::new()
        .name(format!("scene-{}", spec.id))
        .spawn(move || actor.run(rx))
        .map_err(|e| ServiceError::Internal(format!("scene thread: {e}")))?;
    Ok(handle)
}

impl Actor {
    fn publish_info(&self) {
        let w = &self.sim.runner.scenario.world;
        self.info.tick.store(w.tick(), Ordering::Relaxed);
        self.info.paused.store(self.sim.paused, Ordering::Relaxed);
        self.info.tick_rate_hz.store(w.tick_hz(), Ordering::Relaxed);
        let n = w.characters().len() as u32;
        let old = self.info.characters.swap(n, Ordering::Relaxed);
        self.metrics
            .characters
            .inc_by(i64::from(n) - i64::from(old));
    }

    fn save_state(&self) {
        match self.sim.save() {
            Ok(bytes) => self
                .store
                .state_snapshot(&self.id, self.seq, self.sim.tick(), bytes),
            Err(e) => tracing::error!(scene = %self.id, "{e}"),
        }
    }

    fn snapshot(&self) {
        self.store.snapshot(Snapshot {
            scene_id: self.id.clone(),
            seq: self.seq,
            tick: self.sim.tick(),
            digest: self.sim.runner.digest_hex(),
        });
    }

    fn run(mut self, rx: mpsc::Receiver<Msg>) {
        let mut next = Instant::now();
        loop {
            let period =
                Duration::from_secs_f64(1.0 / f64::from(self.sim.runner.scenario.world.tick_hz()));
            let now = Instant::now();
            let wait = if self.sim.paused {
                Duration::from_millis(50)
            } else {
                next.saturating_duration_since(now)
            };
            match rx.recv_timeout(wait) {
                Ok(Msg::Shutdown(close, reply)) => {
                    self.close_all(&close);
                    self.snapshot();
                    self.save_state();
                    self.metrics.scenes.dec();
                    self.metrics
                        .characters
                        .dec_by(i64::from(self.info.characters.load(Ordering::Relaxed)));
                    let _ = reply.send(());
                    return;
                }
                Ok(m) => {
                    let was_paused = self.sim.paused;
                    self.handle(m);
                    if was_paused && !self.sim.paused {
                        next = Instant::now();
                    }
                    continue;
                }
                Err(mpsc::RecvTimeoutError::Timeout) => {}
                Err(mpsc::RecvTimeoutError::Disconnected) => return,
            }
            if self.sim.paused {
                if self.subs.iter().any(|s| s.behind_since.is_some()) {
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

    fn tick_live(&mut self) {
        let t0 = Instant::now();
        self.sim.step();
        self.after_tick();
        self.metrics
            .tick_seconds
            .observe(t0.elapsed().as_secs_f64());
    }

    fn after_tick(&mut self) {
        let tick = self.sim.tick();
        self.publish(tick);
        if tick.is_multiple_of(self.limits.snapshot_every_ticks) {
            self.snapshot();
        }
        if tick.is_multiple_of(self.limits.state_snapshot_every_ticks) {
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
            Msg::Op(op, reply) => {
                let r = self.accept(op);
                let _ = reply.send(r);
            }
            Msg::State(tick, reply) => {
                let now = self.sim.tick();
                if tick == 0 || tick == now {
                    let _ = reply.send(Ok(self.sim.state(&self.id)));
                } else if tick < now {
                    let _ = reply.send(Err(ServiceError::FailedPrecondition(format!(
                        "tick {tick} is past (the scene is at {now}); only the current state is kept: seek to it"
                    ))));
                } else if self.sim.paused {
                    let _ = reply.send(Err(ServiceError::FailedPrecondition(format!(
                        "the scene is paused at tick {now}; step it to reach {tick}"
                    ))));
                } else {
                    self.pending_state.retain(|(_, r)| !r.is_closed());
                    self.pending_state.push((tick, reply));
                }
            }
            Msg::Subscribe(req, transport, reply) => {
                let r = self.add_subscriber(*req, &transport);
                let joined = r.is_ok();
                let _ = reply.send(r);
                if joined && self.sim.paused {
                    self.join_paused();
                }
            }
            Msg::Shutdown(..) => {}
        }
    }

    fn accept(&mut self, op: Op) -> Result<Accepted> {
        let key = op.idempotency_key().to_owned();
        if !key.is_empty() {
            if key.len() > 128 {
                return Err(ServiceError::InvalidArgument(
                    "idempotency_key is at most 128 bytes".into(),
                ));
            }
            if let Some(r) = self.idem.get(&key) {
                return Ok(Accepted {
                    response: r.clone(),
                    commit: None,
                });
            }
        }
        let after = self.sim.tick();
        let epoch = self.sim.epoch;
        let outcome = self.sim.execute(&op)?;
        if let Op::Scenario(req) = &op
            && let Err(e) = self.store.add_scenario_revision(&self.id, &req.scenario)
        {
            tracing::error!("scenario revision not stored: {e}");
        }
        self.seq += 1;
        let response = response_bytes(&outcome, self.seq);
        let commit = self.store.append_journal(JournalRow {
            scene_id: self.id.clone(),
            seq: self.seq,
            after_tick: after,
            kind: op.kind().to_owned(),
            body: op.encode(),
            idempotency_key: (!key.is_empty()).then(|| key.clone()),
            response: response.clone(),
        })?;
        if !key.is_empty() {
            self.idem.insert(key, response.clone());
        }
        for _ in 0..outcome.advance {
            self.tick_live();
        }
        if self.sim.epoch != epoch {
            self.chains.clear();
            self.refs.clear();
            self.after_tick();
        }
        if matches!(op, Op::Control(_)) {
            self.snapshot();
        }
        self.publish_info();
        Ok(Accepted {
            response,
            commit: Some(commit),
        })
    }

    fn add_subscriber(
        &mut self,
        req: pb::SubscribeRequest,
        transport: &str,
    ) -> Result<Subscription> {
        let rate = if req.rate_divisor == 0 {
            1
        } else {
            req.rate_divisor
        };
        if ![1, 2, 3, 4, 6].contains(&rate) {
            return Err(ServiceError::InvalidArgument(format!(
                "rate_divisor must be 1, 2, 3, 4 or 6, got {rate}"
            )));
        }
        let profile = match pb::Profile::try_from(req.profile) {
            Ok(pb::Profile::Unspecified | pb::Profile::Preview) => Profile::Preview,
            Ok(pb::Profile::Exact) => Profile::Exact,
            Ok(pb::Profile::Raw) => Profile::Raw,
            Err(_) => {
                return Err(ServiceError::InvalidArgument(format!(
                    "profile {} is not a Profile value",
                    req.profile
                )));
            }
        };
        if req.character_ids.len() > 100_000 || req.joints.len() > 1024 {
            return Err(ServiceError::TooLarge(
                "at most 100,000 character_ids and 1,024 joints".into(),
            ));
        }
        let filter = if let Some(s) = &req.interest {
            let c = s.center.unwrap_or_default();
            if !(s.radius.is_finite()
                && s.radius >= 0.0
                && c.x.is_finite()
                && c.y.is_finite()
                && c.z.is_finite())
            {
                return Err(ServiceError::InvalidArgument(
                    "interest needs a finite center and a radius ≥ 0".into(),
                ));
            }
            Filter::Sphere(Vec3::new(c.x, c.y, c.z), s.radius)
        } else if req.character_ids.is_empty() {
            Filter::All
        } else {
            Filter::Ids(req.character_ids.iter().map(|&i| i as u32).collect())
        };
        let (tx, rx) = tokio::sync::mpsc::channel(self.limits.subscriber_queue);
        let control = Arc::new(SubControl::default());
        let gauge = self.metrics.subscribers_of(transport);
        gauge.inc();
        self.subs.push(Sub {
            filter,
            profile,
            rate,
            joints: (!req.joints.is_empty()).then(|| req.joints.clone()),
            events: req.events,
            tx,
            control: control.clone(),
            members: BTreeMap::new(),
            fresh: BTreeSet::new(),
            removed: Vec::new(),
            event_buf: Vec::new(),
            behind_since: None,
            skipped: 0,
            epoch: self.sim.epoch,
            gauge,
        });
        Ok(Subscription {
            ack: pb::SubscribeAck {
                scene_id: self.id.clone(),
                tick_rate_hz: self.sim.runner.scenario.world.tick_hz(),
                rate_divisor: rate,
                profile: match profile {
                    Profile::Exact => pb::Profile::Exact,
                    Profile::Preview => pb::Profile::Preview,
                    Profile::Raw => pb::Profile::Raw,
                } as i32,
            },
            rx,
            control,
        })
    }

    fn close_all(&mut self, close: &pb::Close) {
        for s in self.subs.drain(..) {
            s.control.set_close(close.code, &close.reason);
            s.gauge.dec();
        }
        self.chains.clear();
        self.refs.clear();
    }

    fn retain(&mut self, key: (u32, ChainKey)) {
        *self.refs.entry(key).or_insert(0) += 1;
    }

    fn release(&mut self, key: (u32, ChainKey)) {
        if let Some(n) = self.refs.get_mut(&key) {
            *n -= 1;
            if *n == 0 {
                self.refs.remove(&key);
                if let Some(c) = self.chains.get_mut(&key.0) {
                    c.release(&key.1);
                    if c.is_empty() {
                        self.chains.remove(&key.0);
                    }
                }
            }
        }
    }

    fn chain_key(&self, sub: &Sub, asset: &CharacterAsset) -> ChainKey {
        let joints = sub.joints.as_ref().and_then(|names| {
            let mut j: Vec<u16> = names
                .iter()
                .filter_map(|n| asset.skeleton.find(n).map(|i| i as u16))
                .collect();
            j.sort_unstable();
            j.dedup();
            (!j.is_empty()).then(|| Arc::<[u16]>::from(j))
        });
        ChainKey {
            profile: sub.profile,
            rate_divisor: sub.rate,
            joints,
        }
    }

    fn publish(&mut self, tick: u64) {
        // Subscribers whose transport went away.
        let mut i = 0;
        while i < self.subs.len() {
            if self.subs[i].tx.is_closed() {
                let s = self.subs.swap_remove(i);
                s.gauge.dec();
                for (id, key) in s.members {
                    self.release((id, key));
                }
            } else {
                i += 1;
            }
        }
        if self.subs.is_empty() {
            return;
        }
        let world = &self.sim.runner.scenario.world;
        // Events for subscribers that want them, kept until their next frame.
        for s in &mut self.subs {
            if !s.events {
                continue;
            }
            for e in world.events() {
                if s.event_buf.len() >= 10_000 {
                    break;
                }
                if !s.members.contains_key(&e.character) && !matches!(&s.filter, Filter::All) {
                    continue;
                }
                let asset = world.character(e.character).map(|c| c.asset.clone());
                let clip = asset
                    .as_ref()
                    .filter(|_| e.clip != NO_CLIP)
                    .and_then(|a| a.clips.get(e.clip as usize))
                    .map(|c| c.name.clone())
                    .unwrap_or_default();
                let marker = if e.kind == rigstream_sim::EventKind::MarkerReached {
                    asset
                        .as_ref()
                        .and_then(|a| a.marker_names.get(e.marker as usize).cloned())
                        .unwrap_or_default()
                } else {
                    String::new()
                };
                s.event_buf.push(pb::Event {
                    tick: e.tick,
                    sub_tick: e.sub_tick,
                    character_id: u64::from(e.character),
                    layer: u32::from(e.layer),
                    kind: convert::event_kind(e.kind) as i32,
                    clip,
                    marker,
                });
            }
        }
        // Membership (chains are made before this tick's encode).
        for si in 0..self.subs.len() {
            if tick.is_multiple_of(u64::from(self.subs[si].rate)) {
                self.update_membership(si);
            }
        }
        // Encode once per chain. Chains of equal layouts (characters of one rig on one key)
        // are sorted together and encoded 16 at a time on vector lanes; batches run in
        // parallel. A chain's bytes do not depend on which others share its batch.
        let world = &self.sim.runner.scenario.world;
        let mut due: Vec<(u64, u32, &mut rigstream_codec::Chain, PoseRef<'_>)> = Vec::new();
        for (id, chains) in self.chains.iter_mut() {
            let Some(c) = world.character(*id) else {
                continue;
            };
            let pose = pose_of(c);
            for chain in chains.due(tick) {
                due.push((chain.layout_hash(), *id, chain, pose));
            }
        }
        due.sort_by_key(|d| (d.0, d.1));
        let (ids, mut work): (Vec<u32>, Vec<_>) = due
            .into_iter()
            .map(|(_, id, chain, pose)| (id, (chain, pose)))
            .unzip();
        let failed: Vec<(u32, String)> = work
            .par_chunks_mut(rigstream_codec::encoder_batch::BATCH)
            .zip(ids.par_chunks(rigstream_codec::encoder_batch::BATCH))
            .map_init(
                rigstream_codec::BatchScratch::default,
                |scratch, (chunk, ids)| {
                    rigstream_codec::encode_chains(chunk, tick, scratch)
                        .into_iter()
                        .zip(ids)
                        .filter_map(|(r, id)| r.err().map(|e| (*id, e.to_string())))
                        .collect::<Vec<_>>()
                },
            )
            .flatten()
            .collect();
        for (id, e) in failed {
            tracing::error!(scene = %self.id, character = id, "encode failed: {e}");
        }
        self.fan_out(tick, false);
    }

    /// Brings subscriber `si`'s members up to date with its filter: characters leaving are
    /// released and listed as removed, characters entering get their chain (and are fresh).
    fn update_membership(&mut self, si: usize) {
        let epoch = self.sim.epoch;
        let mut sub = std::mem::take(&mut self.subs[si].members);
        if self.subs[si].epoch != epoch {
            self.subs[si].epoch = epoch;
            self.subs[si]
                .removed
                .extend(sub.keys().map(|&id| u64::from(id)));
            sub.clear();
            self.subs[si].fresh.clear();
        }
        let world = &self.sim.runner.scenario.world;
        // A list of ids is looked up (O(k log n)), not matched against every character.
        let desired: Vec<u32> = match &self.subs[si].filter {
            Filter::Ids(ids) => ids
                .iter()
                .copied()
                .filter(|&id| world.character(id).is_some())
                .collect(),
            filter => world
                .characters()
                .iter()
                .filter(|c| match filter {
                    Filter::Sphere(center, r) => c.world.translation.distance(*center) <= *r,
                    _ => true,
                })
                .map(|c| c.id)
                .collect(),
        };
        if desired.len() == sub.len() && desired.iter().all(|id| sub.contains_key(id)) {
            self.subs[si].members = sub;
            return;
        }
        let desired_set: BTreeSet<u32> = desired.iter().copied().collect();
        let gone: Vec<u32> = sub
            .keys()
            .filter(|id| !desired_set.contains(id))
            .copied()
            .collect();
        for id in gone {
            if let Some(key) = sub.remove(&id) {
                self.release((id, key));
            }
            self.subs[si].fresh.remove(&id);
            self.subs[si].removed.push(u64::from(id));
        }
        for id in desired {
            if sub.contains_key(&id) {
                continue;
            }
            let Some(c) = self.sim.runner.scenario.world.character(id) else {
                continue;
            };
            let asset = c.asset.clone();
            let Some(entry) = self.sim.assets.get(&asset_key(&asset)).cloned() else {
                continue;
            };
            let key = self.chain_key(&self.subs[si], &asset);
            let chains = self
                .chains
                .entry(id)
                .or_insert_with(|| CharacterChains::new(entry.source.clone()));
            if chains.chain(&key).is_err() {
                continue;
            }
            self.retain((id, key.clone()));
            sub.insert(id, key);
            self.subs[si].fresh.insert(id);
        }
        self.subs[si].members = sub;
    }

    /// A subscriber that joins a paused scene gets the current tick's keyframes at once
    /// (no tick would send it anything until the scene runs again).
    fn join_paused(&mut self) {
        let Some(si) = self.subs.len().checked_sub(1) else {
            return;
        };
        let tick = self.sim.tick();
        self.update_membership(si);
        let world = &self.sim.runner.scenario.world;
        for id in self.subs[si].members.keys() {
            let (Some(c), Some(chains)) = (world.character(*id), self.chains.get_mut(id)) else {
                continue;
            };
            let pose = pose_of(c);
            if let Err(e) = chains.encode_missing(tick, &pose) {
                tracing::error!(scene = %self.id, character = id, "encode failed: {e}");
            }
        }
        self.subs[si].behind_since = Some(tick);
        self.fan_out(tick, true);
    }

    /// Sends each due subscriber its frame for `tick`. With `catch_up`, only subscribers
    /// that fell behind get one: a resync at their chain's latest tick (used while paused,
    /// when no further tick would resync them).
    fn fan_out(&mut self, now: u64, catch_up: bool) {
        let world = &self.sim.runner.scenario.world;
        let hz = world.tick_hz();
        let max_behind = (f64::from(self.limits.max_behind_s) * f64::from(hz)) as u64;
        let mut closed = Vec::new();
        let mut to_release = Vec::new();
        for si in 0..self.subs.len() {
            let s = &mut self.subs[si];
            let rate = u64::from(s.rate);
            let tick = if catch_up { now - now % rate } else { now };
            if !tick.is_multiple_of(rate) || (catch_up && s.behind_since.is_none()) {
                continue;
            }
            if s.tx.capacity() == 0 {
                if catch_up {
                    continue;
                }
                s.skipped += 1;
                self.metrics.frames_dropped.inc();
                let since = *s.behind_since.get_or_insert(tick);
                if tick - since > max_behind {
                    s.control.set_close(
                        close_code::FELL_BEHIND,
                        &format!(
                            "the subscriber read too slowly and stayed behind for {} s; reconnect",
                            self.limits.max_behind_s
                        ),
                    );
                    closed.push(si);
                }
                continue;
            }
            let resync =
                s.behind_since.take().is_some() || s.control.resync.swap(false, Ordering::Relaxed);
            if resync {
                self.metrics.resyncs.inc();
            }
            let mut out: Batch = Vec::new();
            let mut frame = pb::Frame {
                scene_id: self.id.clone(),
                tick,
                sim_time_s: tick as f64 / f64::from(hz),
                server_time_unix_ns: now_unix_ns(),
                characters: Vec::with_capacity(s.members.len()),
                events: std::mem::take(&mut s.event_buf),
                removed_characters: std::mem::take(&mut s.removed),
                skipped_ticks: std::mem::take(&mut s.skipped),
            };
            let mut bytes = 0usize;
            let mut deferred = Vec::new();
            for (&id, key) in &s.members {
                let Some(chain) = self.chains.get_mut(&id).and_then(|c| c.get_mut(key)) else {
                    continue;
                };
                let fresh = s.fresh.contains(&id);
                let payload = if fresh || resync {
                    if fresh {
                        if bytes > self.limits.max_frame_bytes {
                            deferred.push(id);
                            continue;
                        }
                        let Some(c) = world.character(id) else {
                            continue;
                        };
                        let Some(entry) = self.sim.assets.get(&asset_key(&c.asset)) else {
                            continue;
                        };
                        let mut skeleton = entry.imported.description.clone();
                        chain.layout.write(&mut skeleton.codec_layout);
                        bytes += skeleton.encoded_len();
                        let coded_joints = if key.joints.is_some() {
                            chain.joint_map.iter().map(|&j| u32::from(j)).collect()
                        } else {
                            Vec::new()
                        };
                        out.push(pb::ServerMessage {
                            message: Some(pb::server_message::Message::CharacterAdded(
                                pb::CharacterAdded {
                                    character_id: u64::from(id),
                                    skeleton: Some(skeleton),
                                    coded_joints,
                                },
                            )),
                        });
                    }
                    match chain.join() {
                        Ok((_, k)) => k,
                        Err(_) => continue,
                    }
                } else {
                    match chain.latest() {
                        Some((t, f)) if t == tick => f,
                        _ => continue,
                    }
                };
                bytes += payload.len() + 8;
                frame.characters.push(pb::CharacterFrame {
                    character_id: u64::from(id),
                    payload,
                });
            }
            for id in &deferred {
                s.fresh.remove(id);
            }
            for id in s.members.keys() {
                s.fresh.remove(id);
            }
            for id in deferred {
                if let Some(key) = s.members.remove(&id) {
                    to_release.push((id, key));
                }
            }
            out.push(pb::ServerMessage {
                message: Some(pb::server_message::Message::Frame(frame)),
            });
            if s.tx.try_send(out).is_ok() {
                self.metrics.frames_sent.inc();
            }
        }
        for k in to_release {
            self.release(k);
        }
        for si in closed.into_iter().rev() {
            let s = self.subs.swap_remove(si);
            s.gauge.dec();
            self.metrics.count_close("fell_behind");
            for (id, key) in s.members {
                self.release((id, key));
            }
        }
    }
}

/// What the codec encodes of a character this tick.
fn pose_of(c: &rigstream_sim::Character) -> PoseRef<'_> {
    PoseRef {
        world: c.world,
        local: &c.pose,
        morph: &c.morph,
        physics: c.physics_weight,
    }
}
