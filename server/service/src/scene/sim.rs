//! The deterministic part of a scene: its world, the assets it plays, and what a saved
//! state holds. Operations change it only through [`Sim::execute`] (`execute.rs`), live and
//! in replay alike.

use std::collections::HashMap;
use std::sync::Arc;

use rigstream_proto::v1 as pb;
use rigstream_scenario::Runner;
use rigstream_sim::{CharacterAsset, LayerDef};

use super::assets::{AssetTable, load_scenario};
use super::ops::Op;
use crate::config::Limits;
use crate::convert;
use crate::error::{Result, ServiceError};
use crate::library::AssetLibrary;
use crate::store::JournalRow;

/// The deterministic part of a scene: its world and everything that changes it.
pub(super) struct Sim {
    pub tenant_id: String,
    pub library: Arc<AssetLibrary>,
    pub runner: Runner,
    pub scenario_text: String,
    pub assets: AssetTable,
    /// Operations since the last scenario load, for seeking back: the tick each came
    /// after, the operation, and its journal row (0: not known).
    pub history: Vec<(u64, Op, u64)>,
    /// The journal row of the operation [`Sim::execute`] runs now (set by its caller).
    pub op_seq: u64,
    pub paused: bool,
    /// Bumped whenever the world is rebuilt or jumps: subscribers resync.
    pub epoch: u64,
    pub limits: Limits,
    /// Ticks this `Sim` has computed since it was built or restored (a restart's replay
    /// cost, `rigstream_replayed_ticks_total`).
    pub steps: u64,
}

/// The `kind` of a saved history entry that names a journal row (its number, as text).
const LIVE_REF: &str = "journal-row";

/// A saved history entry: an operation as it was, or the journal row [`LIVE_REF`] names.
fn history_entry(
    t: u64,
    kind: &str,
    body: &[u8],
    journal: &[JournalRow],
) -> Result<(u64, Op, u64)> {
    if kind != LIVE_REF {
        return Op::decode(kind, body).map(|op| (t, op, 0));
    }
    let seq: u64 = std::str::from_utf8(body)
        .ok()
        .and_then(|s| s.parse().ok())
        .ok_or_else(|| ServiceError::Internal("state snapshot: a bad journal-row entry".into()))?;
    let row = journal
        .binary_search_by_key(&seq, |r| r.seq)
        .ok()
        .map(|i| &journal[i])
        .filter(|r| r.kind == "live" && r.after_tick == t)
        .ok_or_else(|| {
            ServiceError::Internal(format!(
                "state snapshot: journal row {seq} is gone or is not the live push after tick {t}"
            ))
        })?;
    Op::decode(&row.kind, &row.body).map(|op| (t, op, seq))
}

/// A scene's saved state (the `state_snapshots` rows).
#[derive(serde::Serialize, serde::Deserialize)]
struct SavedScene {
    scenario: String,
    paused: bool,
    history: Vec<(u64, String, Vec<u8>)>,
    runner: rigstream_scenario::RunnerState,
}

impl Sim {
    /// A scene at tick 0 of a scenario.
    pub fn new(
        library: Arc<AssetLibrary>,
        tenant: &str,
        text: &str,
        limits: Limits,
    ) -> Result<Sim> {
        let (runner, assets) = load_scenario(&library, tenant, text)?;
        Ok(Sim {
            tenant_id: tenant.to_owned(),
            library,
            runner,
            scenario_text: text.to_owned(),
            assets,
            history: Vec::new(),
            op_seq: 0,
            paused: false,
            epoch: 0,
            limits,
            steps: 0,
        })
    }

    /// The world's tick.
    pub fn tick(&self) -> u64 {
        self.runner.scenario.world.tick()
    }

    /// Runs one tick.
    pub fn step(&mut self) {
        self.runner.step();
        self.steps += 1;
        // Commands that turned invalid by their tick (a despawned character, an impulse on a
        // bone that still follows the animation): logged, not kept (the list would grow for
        // as long as the scene runs).
        for refused in self.runner.refused.drain(..) {
            tracing::warn!("command refused at its tick: {refused}");
        }
    }

    /// Runs ticks until `tick`.
    pub fn advance_to(&mut self, tick: u64) {
        while self.tick() < tick {
            self.step();
        }
    }

    /// The asset of character `id`.
    pub fn character_asset(&self, id: u64) -> Result<Arc<CharacterAsset>> {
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

    /// The asset uploaded with `hash`, imported into the scene on first use (one base layer).
    pub fn asset_for_hash(&mut self, hash: &str) -> Result<Arc<CharacterAsset>> {
        if let Some(a) = self.assets.by_hash(hash) {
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
        self.assets.add_uploaded(hash, &ca, imported.clone());
        Ok(ca)
    }

    /// The scene's saved state (JSON): scenario, pause, seek history and the runner; refused
    /// when a float in it is not finite (`finite.rs`: JSON could not read it back). A live
    /// push in the history is saved as its journal row's number ([`LIVE_REF`]), not its
    /// samples: a take's samples are most of its journal, and would be written again at
    /// every state snapshot.
    pub fn save(&self) -> Result<Vec<u8>> {
        let assets = &self.assets;
        let snap = SavedScene {
            scenario: self.scenario_text.clone(),
            paused: self.paused,
            history: self
                .history
                .iter()
                .map(|(t, op, seq)| match op {
                    Op::Live(_) if *seq > 0 => (*t, LIVE_REF.to_owned(), seq.to_string().into()),
                    _ => (*t, op.kind().to_owned(), op.encode()),
                })
                .collect(),
            runner: self.runner.save(|a| assets.save_key(a)),
        };
        super::finite::check_finite(&snap).map_err(|e| ServiceError::Internal(e.to_string()))?;
        serde_json::to_vec(&snap)
            .map_err(|e| ServiceError::Internal(format!("state snapshot: {e}")))
    }

    /// A scene continued from a saved state (`journal`: the scene's rows, where the live
    /// pushes of its history are read).
    pub fn restore(
        library: Arc<AssetLibrary>,
        tenant: &str,
        bytes: &[u8],
        limits: Limits,
        journal: &[JournalRow],
    ) -> Result<Sim> {
        let snap: SavedScene = serde_json::from_slice(bytes)
            .map_err(|e| ServiceError::Internal(format!("state snapshot: {e}")))?;
        let mut sim = Sim::new(library, tenant, &snap.scenario, limits)?;
        for c in &snap.runner.world.characters {
            if let Some(hash) = c.asset.strip_prefix("hash:") {
                sim.asset_for_hash(hash)?;
            }
        }
        let by_key = sim.assets_by_save_key();
        sim.runner
            .restore(snap.runner, |k| by_key.get(k).cloned())
            .map_err(|e| ServiceError::Internal(e.to_string()))?;
        sim.paused = snap.paused;
        sim.history = snap
            .history
            .into_iter()
            .map(|(t, kind, body)| history_entry(t, &kind, &body, journal))
            .collect::<Result<_>>()?;
        Ok(sim)
    }

    /// Every name a saved state may call an asset by: `scenario:<name>`, and `hash:<sha256>`
    /// for every asset the scene knows by hash.
    fn assets_by_save_key(&self) -> HashMap<String, Arc<CharacterAsset>> {
        let mut m: HashMap<String, Arc<CharacterAsset>> = self
            .runner
            .scenario
            .assets
            .iter()
            .map(|(n, a)| (format!("scenario:{n}"), a.clone()))
            .collect();
        for (h, a) in self.assets.hashed() {
            m.entry(format!("hash:{h}")).or_insert_with(|| a.clone());
        }
        m
    }

    /// Replaces the world with a fresh load of `text` (a new epoch).
    pub fn rebuild(&mut self, text: &str) -> Result<()> {
        let (runner, assets) = load_scenario(&self.library, &self.tenant_id, text)?;
        self.runner = runner;
        self.assets = assets;
        self.scenario_text = text.to_owned();
        self.epoch += 1;
        Ok(())
    }

    /// The state `GET /state` and `GetState` answer.
    pub fn state(&mut self, scene_id: &str) -> pb::SceneState {
        // Every pose of the tick, those no subscriber watched evaluated now.
        self.runner.scenario.world.ensure_all_poses();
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
                        .entry(&c.asset)
                        .map(|e| e.imported.row.hash.clone())
                        .unwrap_or_default(),
                    world: Some(convert::transform(&c.world)),
                    local: c.pose.iter().map(convert::transform).collect(),
                    physics_weight: c.physics_weight,
                    morph_weights: c.morph.clone(),
                    name: self
                        .runner
                        .scenario
                        .names
                        .get(c.id as usize)
                        .cloned()
                        .unwrap_or_default(),
                })
                .collect(),
        }
    }
}
