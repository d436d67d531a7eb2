//! The operations both transports serve, with authorisation, tenancy, quotas and the
//! journal's acknowledgement rule in one place. gRPC (`grpc.rs`) and the JSON API
//! (`http.rs`) are thin adapters over [`App`].

use std::collections::HashMap;
use std::sync::{Arc, Mutex, RwLock};
use std::time::Instant;

use prost::Message;
use rigstream_proto::v1 as pb;

use crate::auth::{Auth, OPERATOR_TENANT, Principal, Scope};
use crate::config::Config;
use crate::error::{Result, ServiceError};
use crate::library::AssetLibrary;
use crate::metrics::Metrics;
use crate::scene::{self, Op, SceneHandle, SceneSpec, Subscription};
use crate::store::{SceneRow, Store, hex, random_bytes};

/// The service's shared state.
#[derive(Debug)]
pub struct App {
    /// Configuration.
    pub config: Config,
    /// The store.
    pub store: Arc<Store>,
    /// Assets.
    pub library: Arc<AssetLibrary>,
    /// Tokens and tickets.
    pub auth: Auth,
    /// Metrics.
    pub metrics: Arc<Metrics>,
    scenes: RwLock<HashMap<String, Arc<SceneHandle>>>,
    /// Stored scenes that could not be restored at start, by id: listed with their reason,
    /// refused otherwise, until deleted.
    damaged: RwLock<HashMap<String, DamagedScene>>,
    subscribers: Mutex<HashMap<String, usize>>,
    /// Set once shutdown starts (readiness turns false, new work is refused).
    pub shutting_down: std::sync::atomic::AtomicBool,
    /// The GPU renderer's thread.
    pub render: crate::render::RenderWorker,
    /// The uploads' bytes-in-flight budget (both transports).
    pub uploads: crate::admission::UploadBudget,
    /// The open review rooms of takes.
    pub reviews: crate::review::Reviews,
    /// Each tenant's journal bytes of live takes.
    pub live_quota: crate::live::LiveQuota,
    /// The cluster role, when not `rigstream serve`.
    pub role: Option<Arc<dyn crate::role::Role>>,
}

/// Scene handles [`App::adopt_scenes`] dropped, each with whether its scene was deleted.
type DroppedScenes = Vec<(Arc<SceneHandle>, bool)>;

/// A stored scene whose state could not be restored at start (a state snapshot row that
/// cannot be read, a journal row that no longer decodes or applies, a scenario asset gone
/// from the store).
#[derive(Debug, Clone)]
struct DamagedScene {
    row: SceneRow,
    reason: String,
}

impl DamagedScene {
    /// The wire description: no tick, no characters, the reason.
    fn to_proto(&self) -> pb::Scene {
        pb::Scene {
            id: self.row.id.clone(),
            name: self.row.name.clone(),
            tick_rate_hz: self.row.tick_rate_hz,
            tick: 0,
            paused: true,
            character_count: 0,
            status: pb::SceneStatus::Damaged as i32,
            damage_reason: self.reason.clone(),
        }
    }

    /// What a call on the scene answers.
    fn refusal(&self) -> ServiceError {
        let id = &self.row.id;
        ServiceError::FailedPrecondition(format!(
            "scene `{id}` is damaged: {}; delete it (DELETE /v1/scenes/{id}, DeleteScene), \
             or restore what it needs (its asset, the database from a backup) and restart \
             the server",
            self.reason
        ))
    }
}

/// Releases a tenant's subscriber slot when the subscription ends.
#[derive(Debug)]
pub struct SubscriberSlot {
    app: Arc<App>,
    tenant: String,
}

impl Drop for SubscriberSlot {
    fn drop(&mut self) {
        let mut m = self
            .app
            .subscribers
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        if let Some(n) = m.get_mut(&self.tenant) {
            *n = n.saturating_sub(1);
        }
    }
}

pub(crate) async fn blocking<T: Send + 'static>(
    f: impl FnOnce() -> Result<T> + Send + 'static,
) -> Result<T> {
    tokio::task::spawn_blocking(move || {
        std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).unwrap_or_else(|_| {
            Err(ServiceError::Internal(
                "the request's worker panicked; nothing was stored".into(),
            ))
        })
    })
    .await
    .map_err(|e| ServiceError::Internal(format!("worker: {e}")))?
}

fn new_id(prefix: &str) -> Result<String> {
    Ok(format!("{prefix}{}", hex(&random_bytes(8)?)))
}

impl App {
    /// Opens the store, loads tokens and assets, and starts every stored scene (replaying
    /// its journal). On first start also creates the operator tenant and its admin token
    /// (returned, shown once) and, when configured, the demo scene.
    ///
    /// # Errors
    /// Store and scenario errors.
    pub async fn open(config: Config) -> Result<(Arc<App>, Option<String>)> {
        Self::open_as(config, None).await
    }

    /// [`App::open`] for a cluster role: an edge's scenes are handles to other processes,
    /// a sim's hold leases in the shared store.
    ///
    /// # Errors
    /// As [`App::open`].
    pub async fn open_as(
        config: Config,
        role: Option<Arc<dyn crate::role::Role>>,
    ) -> Result<(Arc<App>, Option<String>)> {
        let c = config.clone();
        let (store, first) = blocking(move || {
            let store = Arc::new(match &c.store_url {
                Some(url) => Store::connect(url, &c.data_dir)?,
                None => Store::open_checked(&c.data_dir, c.integrity_check)?,
            });
            let first = store.is_empty()?;
            let token = c.data_dir.join("admin-token");
            if first && token.exists() {
                return Err(ServiceError::StoreUnavailable(format!(
                    "the database holds no tenants but {} exists: the store was lost or \
                     replaced; restore it from a backup (a first start here would issue a \
                     new admin token)",
                    token.display()
                )));
            }
            Ok((store, first))
        })
        .await?;
        let auth = Auth::load(
            &store,
            config.limits.ticket_ttl_s,
            config.limits.control_per_s,
        )?;
        let app = Arc::new(App {
            library: Arc::new(AssetLibrary::new(store.clone())),
            store,
            auth,
            metrics: Arc::new(Metrics::default()),
            scenes: RwLock::new(HashMap::new()),
            damaged: RwLock::new(HashMap::new()),
            subscribers: Mutex::new(HashMap::new()),
            shutting_down: false.into(),
            render: crate::render::RenderWorker::start(),
            uploads: crate::admission::UploadBudget::new(config.limits.upload_bytes_in_flight),
            reviews: crate::review::Reviews::default(),
            live_quota: crate::live::LiveQuota::default(),
            role,
            config,
        });
        let mut admin = None;
        if first {
            app.store.create_tenant(OPERATOR_TENANT, "operator")?;
            let (_, secret) = app
                .auth
                .create_token(&app.store, OPERATOR_TENANT, Scope::Admin)?;
            crate::store::write_new_private(
                &app.config.data_dir.join("admin-token"),
                &format!("{secret}\n"),
            )?;
            admin = Some(secret);
        }
        let a = app.clone();
        blocking(move || a.import_bundled()).await?;
        app.restore_scenes().await?;
        if first && app.config.demo {
            let demo = app.config.assets_dir.join("demo.toml");
            let text = std::fs::read_to_string(&demo).map_err(|e| {
                ServiceError::Config(format!("demo scenario {}: {e}", demo.display()))
            })?;
            let p = Principal {
                tenant_id: OPERATOR_TENANT.into(),
                token_id: "startup".into(),
                scope: Scope::Admin,
            };
            app.create_scene(
                &p,
                pb::CreateSceneRequest {
                    name: "demo".into(),
                    tick_rate_hz: 60,
                    scenario: text,
                    idempotency_key: "demo".into(),
                },
            )
            .await?;
        }
        Ok((app, admin))
    }

    /// Whether this process's scenes all run elsewhere (an edge).
    fn scenes_are_remote(&self) -> bool {
        self.role.as_ref().is_some_and(|r| r.scenes_are_remote())
    }

    /// The scenes this process holds (a sim: those it runs; an edge: its handles).
    pub fn scene_handles(&self) -> Vec<Arc<SceneHandle>> {
        self.scenes
            .read()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .values()
            .cloned()
            .collect()
    }

    /// Brings this process's scenes in line with the shared store: drops the handles of
    /// scenes deleted elsewhere (their subscribers get 4004) or whose thread stopped (its
    /// lease was lost), and starts the stored scenes not held here: a sim those whose lease
    /// is free (a dead owner's, after its lease ran out), an edge a handle for each. Returns
    /// how many it started. The cluster roles call it periodically.
    ///
    /// # Errors
    /// Store errors.
    pub async fn adopt_scenes(self: &Arc<Self>) -> Result<usize> {
        if self
            .shutting_down
            .load(std::sync::atomic::Ordering::Relaxed)
        {
            return Ok(0);
        }
        let app = self.clone();
        let (gone, started) = blocking(move || app.adopt_blocking()).await?;
        for (h, deleted) in gone {
            if deleted {
                h.shutdown(pb::Close {
                    code: scene::close_code::SCENE_GONE,
                    reason: format!("scene {} was deleted", h.id),
                })
                .await;
            }
        }
        Ok(started)
    }

    /// [`App::adopt_scenes`]'s store part: the handles dropped (and whether deleted), and
    /// the count started.
    fn adopt_blocking(self: &Arc<Self>) -> Result<(DroppedScenes, usize)> {
        use std::sync::atomic::Ordering::Relaxed;
        let stored = self.store.live_scenes()?;
        let live: std::collections::HashSet<&str> =
            stored.iter().map(|s| s.row.id.as_str()).collect();
        let gone: Vec<(Arc<SceneHandle>, bool)> = {
            let mut scenes = self
                .scenes
                .write()
                .unwrap_or_else(std::sync::PoisonError::into_inner);
            let ids: Vec<String> = scenes
                .iter()
                .filter(|(id, h)| !live.contains(id.as_str()) || h.info.stopped.load(Relaxed))
                .map(|(id, _)| id.clone())
                .collect();
            ids.iter()
                .filter_map(|id| scenes.remove(id))
                .map(|h| {
                    let deleted = !live.contains(h.id.as_str());
                    (h, deleted)
                })
                .collect()
        };
        let mut started = 0;
        for s in stored {
            let id = s.row.id.clone();
            let held_here = self
                .scenes
                .read()
                .unwrap_or_else(std::sync::PoisonError::into_inner)
                .contains_key(&id)
                || self
                    .damaged
                    .read()
                    .unwrap_or_else(std::sync::PoisonError::into_inner)
                    .contains_key(&id);
            if held_here || s.damage.is_some() {
                continue;
            }
            if !self.scenes_are_remote()
                && scene::lease::held_elsewhere(&self.store, &id)?.is_some()
            {
                continue;
            }
            let row = s.row;
            match self.start_scene(row.clone()) {
                Ok(()) => {
                    tracing::info!(scene = %id, "scene adopted");
                    started += 1;
                }
                // Another process took the lease first, or the store did not answer: tried
                // again at the next pass, never listed damaged for it.
                Err(ServiceError::Unavailable(m) | ServiceError::StoreUnavailable(m)) => {
                    tracing::debug!(scene = %id, "not adopted now: {m}");
                }
                Err(e) => self.mark_damaged(row, &e),
            }
        }
        Ok((gone, started))
    }

    /// Starts every stored scene (replaying its journal); one that cannot be restored is
    /// kept as damaged ([`App::mark_damaged`]).
    async fn restore_scenes(self: &Arc<Self>) -> Result<()> {
        let rows = self.store.live_scenes()?;
        for stored in rows {
            let row = stored.row;
            if let Some(reason) = stored.damage {
                self.mark_damaged(row, &ServiceError::FailedPrecondition(reason));
                continue;
            }
            if !self.scenes_are_remote()
                && let Some(holder) = scene::lease::held_elsewhere(&self.store, &row.id)?
            {
                tracing::info!(scene = %row.id, holder, "the scene runs elsewhere: not started here");
                self.metrics.scenes_held_elsewhere.inc();
                continue;
            }
            let a = self.clone();
            let kept = row.clone();
            match blocking(move || a.start_scene(row)).await {
                Ok(()) => {}
                // On a shared store: another process took it first, or the store did not
                // answer; the adoption passes try again.
                Err(ServiceError::Unavailable(m) | ServiceError::StoreUnavailable(m))
                    if self.store.backend_name() == "postgres" =>
                {
                    tracing::info!(scene = %kept.id, "not started now: {m}");
                }
                Err(e) => self.mark_damaged(kept, &e),
            }
        }
        Ok(())
    }

    /// Stores the bundled assets (every glTF/GLB/BVH file of the assets directory) as
    /// public assets, once per content hash.
    fn import_bundled(&self) -> Result<()> {
        let dir = &self.config.assets_dir;
        let Ok(entries) = std::fs::read_dir(dir) else {
            return Ok(());
        };
        let mut files: Vec<_> = entries.filter_map(|e| e.ok().map(|e| e.path())).collect();
        files.sort();
        let known = self.store.assets_for(crate::store::PUBLIC_TENANT)?;
        for f in files {
            let ext = f
                .extension()
                .and_then(|e| e.to_str())
                .unwrap_or("")
                .to_ascii_lowercase();
            if !["glb", "gltf", "bvh"].contains(&ext.as_str()) {
                continue;
            }
            let name = f
                .file_name()
                .and_then(|n| n.to_str())
                .unwrap_or("")
                .to_owned();
            let bytes = std::fs::read(&f)
                .map_err(|e| ServiceError::Config(format!("bundled asset {}: {e}", f.display())))?;
            let hash = crate::store::sha256_hex(&bytes);
            if known.iter().any(|r| r.hash == hash) {
                continue;
            }
            let scale = if ext == "bvh" {
                bvh_scale(dir, &name)
            } else {
                1.0
            };
            self.library.upload(
                crate::store::PUBLIC_TENANT,
                &name,
                &bytes,
                scale,
                usize::MAX,
                u64::MAX,
            )?;
        }
        Ok(())
    }

    /// An edge's handle for a scene another edge created since the last
    /// [`App::adopt_scenes`] pass, looked up in the shared store (edges only: a sim takes
    /// scenes by lease).
    fn scene_from_store(&self, p: &Principal, id: &str) -> Option<Arc<SceneHandle>> {
        if !self.scenes_are_remote() {
            return None;
        }
        let row = self.store.live_scene(id).ok()??;
        if row.tenant_id != p.tenant_id {
            return None;
        }
        self.start_scene(row).ok()?;
        self.scenes
            .read()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .get(id)
            .cloned()
    }

    fn start_scene(&self, row: SceneRow) -> Result<()> {
        if let Some(remote) = self.role.as_ref().and_then(|r| r.remote_scene(&row)) {
            let handle = remote?;
            self.scenes
                .write()
                .unwrap_or_else(std::sync::PoisonError::into_inner)
                .insert(row.id, handle);
            return Ok(());
        }
        let handle = scene::start(
            SceneSpec {
                id: row.id.clone(),
                tenant_id: row.tenant_id,
                name: row.name,
                scenario: row.scenario,
                tick_rate_hz: row.tick_rate_hz,
            },
            self.store.clone(),
            self.library.clone(),
            self.metrics.clone(),
            self.config.limits.clone(),
        )?;
        self.scenes
            .write()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .insert(row.id, handle);
        Ok(())
    }

    /// Lists a scene that could not be restored as damaged (and counts it).
    fn mark_damaged(&self, row: SceneRow, e: &ServiceError) {
        tracing::error!(scene = %row.id, tenant = %row.tenant_id, "scene damaged, not restored: {e}");
        let reason = e.detail().to_owned();
        let id = row.id.clone();
        let old = self
            .damaged
            .write()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .insert(id, DamagedScene { row, reason });
        if old.is_none() {
            self.metrics.scenes_damaged.inc();
        }
    }

    /// The tenant's damaged scene `id`, if it is one.
    fn damaged_scene(&self, p: &Principal, id: &str) -> Option<DamagedScene> {
        self.damaged
            .read()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .get(id)
            .filter(|d| d.row.tenant_id == p.tenant_id)
            .cloned()
    }

    /// The tenant's damaged scenes, by id.
    fn tenant_damaged(&self, tenant: &str) -> Vec<DamagedScene> {
        let mut v: Vec<_> = self
            .damaged
            .read()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .values()
            .filter(|d| d.row.tenant_id == tenant)
            .cloned()
            .collect();
        v.sort_by(|a, b| a.row.id.cmp(&b.row.id));
        v
    }

    fn check_open(&self) -> Result<()> {
        if self
            .shutting_down
            .load(std::sync::atomic::Ordering::Relaxed)
        {
            Err(ServiceError::Unavailable(
                "the server is shutting down".into(),
            ))
        } else {
            Ok(())
        }
    }

    /// A changing call's common gate: not shutting down, scope. (The adapters count every
    /// authenticated call against the token's rate limit.)
    pub(crate) fn gate(&self, p: &Principal, need: Scope) -> Result<()> {
        self.check_open()?;
        p.require(need)
    }

    /// The tenant's scene (another tenant's scene is reported as not found).
    ///
    /// # Errors
    /// [`ServiceError::NotFound`]; [`ServiceError::FailedPrecondition`] for a damaged scene.
    pub fn scene(&self, p: &Principal, id: &str) -> Result<Arc<SceneHandle>> {
        let live = self
            .scenes
            .read()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .get(id)
            .filter(|s| s.tenant_id == p.tenant_id)
            .cloned();
        if let Some(s) = live {
            return Ok(s);
        }
        if let Some(s) = self.scene_from_store(p, id) {
            return Ok(s);
        }
        if let Some(d) = self.damaged_scene(p, id) {
            return Err(d.refusal());
        }
        Err(ServiceError::NotFound(format!(
            "no scene `{id}` for this tenant; GET /v1/scenes lists them"
        )))
    }

    fn tenant_scenes(&self, tenant: &str) -> Vec<Arc<SceneHandle>> {
        let mut v: Vec<_> = self
            .scenes
            .read()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .values()
            .filter(|s| s.tenant_id == tenant)
            .cloned()
            .collect();
        v.sort_by(|a, b| a.id.cmp(&b.id));
        v
    }

    fn character_count(&self, tenant: &str) -> usize {
        self.tenant_scenes(tenant)
            .iter()
            .map(|s| s.info.characters.load(std::sync::atomic::Ordering::Relaxed) as usize)
            .sum()
    }

    /// CreateScene.
    ///
    /// # Errors
    /// Scope, quota, scenario errors.
    pub async fn create_scene(
        self: &Arc<Self>,
        p: &Principal,
        req: pb::CreateSceneRequest,
    ) -> Result<pb::Scene> {
        self.gate(p, Scope::Control)?;
        check_create_scene(&req)?;
        let key = (!req.idempotency_key.is_empty()).then(|| req.idempotency_key.clone());
        let stored =
            self.tenant_scenes(&p.tenant_id).len() + self.tenant_damaged(&p.tenant_id).len();
        if stored >= self.config.limits.scenes_per_tenant {
            return Err(ServiceError::QuotaExceeded(format!(
                "the tenant has {} scenes, its quota; delete one first",
                self.config.limits.scenes_per_tenant
            )));
        }
        let scenario = if req.scenario.is_empty() {
            format!(
                "tick_rate = {}\n",
                if req.tick_rate_hz == 0 {
                    60
                } else {
                    req.tick_rate_hz
                }
            )
        } else {
            req.scenario.clone()
        };
        let row = SceneRow {
            id: new_id("sc_")?,
            tenant_id: p.tenant_id.clone(),
            name: if req.name.is_empty() {
                "scene".into()
            } else {
                req.name.clone()
            },
            tick_rate_hz: req.tick_rate_hz,
            scenario,
        };
        // Validate before storing: a scenario that does not load is refused.
        let n = self
            .probe_scenario(&p.tenant_id, row.scenario.clone())
            .await?;
        let quota = self.config.limits.characters_per_tenant;
        if self.character_count(&p.tenant_id) + n > quota {
            return Err(ServiceError::QuotaExceeded(format!(
                "{n} more characters would pass the tenant's quota of {quota}"
            )));
        }
        let app = self.clone();
        let id = blocking(move || {
            if let Some(existing) = app.store.insert_scene(&row, key.as_deref())? {
                return Ok(existing);
            }
            let id = row.id.clone();
            app.start_scene(row)?;
            Ok(id)
        })
        .await?;
        let scene = self.scene(p, &id)?;
        if self.scenes_are_remote() {
            // Its owner's numbers (the characters it made), as `serve` answers them.
            scene.refresh().await;
        }
        Ok(scene.to_proto())
    }

    /// ListScenes: the running scenes and the damaged ones, by id.
    ///
    /// # Errors
    /// Scope.
    pub fn list_scenes(&self, p: &Principal) -> Result<pb::ListScenesResponse> {
        p.require(Scope::View)?;
        let mut scenes: Vec<pb::Scene> = self
            .tenant_scenes(&p.tenant_id)
            .iter()
            .map(|s| s.to_proto())
            .chain(
                self.tenant_damaged(&p.tenant_id)
                    .iter()
                    .map(DamagedScene::to_proto),
            )
            .collect();
        scenes.sort_by(|a, b| a.id.cmp(&b.id));
        Ok(pb::ListScenesResponse { scenes })
    }

    /// GetScene (a damaged scene is described with its reason).
    ///
    /// # Errors
    /// Scope, not found.
    pub fn get_scene(&self, p: &Principal, id: &str) -> Result<pb::Scene> {
        p.require(Scope::View)?;
        if let Some(d) = self.damaged_scene(p, id) {
            return Ok(d.to_proto());
        }
        Ok(self.scene(p, id)?.to_proto())
    }

    /// DeleteScene (a damaged scene too: its rows are marked deleted, as a live one's).
    ///
    /// # Errors
    /// Scope, not found.
    pub async fn delete_scene(&self, p: &Principal, id: &str) -> Result<pb::Ack> {
        self.gate(p, Scope::Control)?;
        if self.damaged_scene(p, id).is_some() {
            self.store.delete_scene(id)?;
            let removed = self
                .damaged
                .write()
                .unwrap_or_else(std::sync::PoisonError::into_inner)
                .remove(id);
            if removed.is_some() {
                self.metrics.scenes_damaged.dec();
            }
            return Ok(pb::Ack {
                tick: 0,
                journal_seq: 0,
            });
        }
        let s = self.scene(p, id)?;
        self.store.delete_scene(id)?;
        self.live_quota.forget(&p.tenant_id, id);
        self.scenes
            .write()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .remove(id);
        let tick = s.info.tick.load(std::sync::atomic::Ordering::Relaxed);
        s.shutdown(pb::Close {
            code: scene::close_code::SCENE_GONE,
            reason: format!("scene {id} was deleted"),
        })
        .await;
        Ok(pb::Ack {
            tick,
            journal_seq: 0,
        })
    }

    async fn op(&self, p: &Principal, scene_id: &str, op: Op) -> Result<Vec<u8>> {
        let t0 = Instant::now();
        let accepted = self.submit(p, scene_id, op).await?;
        if let Some(commit) = accepted.commit {
            commit
                .await
                .map_err(|_| ServiceError::Internal("the journal writer stopped".into()))??;
            self.metrics
                .journal_commit_seconds
                .observe(t0.elapsed().as_secs_f64());
        }
        Ok(accepted.response)
    }

    /// An operation applied by its scene, its journal commit still pending.
    pub(crate) async fn submit(
        &self,
        p: &Principal,
        scene_id: &str,
        op: Op,
    ) -> Result<scene::Accepted> {
        self.gate(p, Scope::Control)?;
        // Refused before the scene applies it: an operation it cannot journal would be
        // seen by viewers and lost at the next restart.
        self.store.check_writable()?;
        let s = self.scene(p, scene_id)?;
        // The scene's share of the tenant's character quota: what its other scenes leave.
        let here = s.info.characters.load(std::sync::atomic::Ordering::Relaxed) as usize;
        let others = self.character_count(&p.tenant_id).saturating_sub(here);
        let max_characters = self
            .config
            .limits
            .characters_per_tenant
            .saturating_sub(others);
        s.op(op, max_characters).await
    }

    fn decode_ack(bytes: &[u8]) -> Result<pb::Ack> {
        pb::Ack::decode(bytes).map_err(|e| ServiceError::Internal(format!("stored response: {e}")))
    }

    /// ControlScene.
    ///
    /// # Errors
    /// Scope, not found, what the scene refuses.
    pub async fn control_scene(
        &self,
        p: &Principal,
        req: pb::SceneControlRequest,
    ) -> Result<pb::Ack> {
        let id = req.scene_id.clone();
        Self::decode_ack(&self.op(p, &id, Op::Control(req)).await?)
    }

    /// GetSceneState.
    ///
    /// # Errors
    /// Scope, not found, a tick that cannot be served.
    pub async fn scene_state(&self, p: &Principal, id: &str, tick: u64) -> Result<pb::SceneState> {
        p.require(Scope::View)?;
        self.scene(p, id)?.state(tick).await
    }

    /// SpawnCharacter.
    ///
    /// # Errors
    /// Scope, quota, unknown asset or clip.
    pub async fn spawn(
        &self,
        p: &Principal,
        req: pb::SpawnCharacterRequest,
    ) -> Result<pb::SpawnCharacterResponse> {
        let id = req.scene_id.clone();
        let bytes = self.op(p, &id, Op::Spawn(req)).await?;
        pb::SpawnCharacterResponse::decode(bytes.as_slice())
            .map_err(|e| ServiceError::Internal(format!("stored response: {e}")))
    }

    /// DespawnCharacter.
    ///
    /// # Errors
    /// Scope, not found.
    pub async fn despawn(
        &self,
        p: &Principal,
        req: pb::DespawnCharacterRequest,
    ) -> Result<pb::Ack> {
        let id = req.scene_id.clone();
        Self::decode_ack(&self.op(p, &id, Op::Despawn(req)).await?)
    }

    /// SendCommands.
    ///
    /// # Errors
    /// Scope, not found, invalid commands.
    pub async fn commands(&self, p: &Principal, req: pb::CommandRequest) -> Result<pb::Ack> {
        let id = req.scene_id.clone();
        Self::decode_ack(&self.op(p, &id, Op::Commands(req)).await?)
    }

    /// RunScenario.
    ///
    /// # Errors
    /// Scope, not found, scenario errors.
    pub async fn run_scenario(
        self: &Arc<Self>,
        p: &Principal,
        req: pb::RunScenarioRequest,
    ) -> Result<pb::Ack> {
        let id = req.scene_id.clone();
        Self::decode_ack(&self.op(p, &id, Op::Scenario(req)).await?)
    }

    /// Loads a scenario as a scene would (its asset files resolved in the tenant's library)
    /// and returns its character count. Blocking work, run off the async threads.
    async fn probe_scenario(self: &Arc<Self>, tenant: &str, text: String) -> Result<usize> {
        let app = self.clone();
        let tenant = tenant.to_owned();
        blocking(move || {
            let probe = rigstream_scenario::Scenario::from_str_with_files(
                &text,
                std::path::Path::new("scene.toml"),
                1,
                &|file: &str, _| {
                    app.library
                        .resolve(&tenant, file)
                        .map(|i| (*i.asset).clone())
                },
                &crate::scene::bundled_ragdoll_file,
            )
            .map_err(|e| ServiceError::InvalidArgument(format!("scenario {e}")))?;
            Ok(probe.world.characters().len())
        })
        .await
    }

    /// UploadAsset.
    ///
    /// # Errors
    /// Scope, size, quota, import errors.
    pub async fn upload(
        self: &Arc<Self>,
        p: &Principal,
        req: pb::UploadAssetRequest,
    ) -> Result<pb::AssetInfo> {
        self.gate(p, Scope::Control)?;
        if !matches!(req.format.as_str(), "" | "glb" | "gltf" | "bvh") {
            return Err(ServiceError::InvalidArgument(format!(
                "format `{}` is not glb, gltf or bvh",
                req.format
            )));
        }
        let app = self.clone();
        let tenant = p.tenant_id.clone();
        blocking(move || {
            let l = &app.config.limits;
            app.library
                .upload(
                    &tenant,
                    &req.name,
                    &req.data,
                    req.unit_scale,
                    l.max_upload_bytes,
                    l.upload_bytes_per_tenant,
                )
                .map(|i| i.info())
        })
        .await
    }

    /// GetAsset.
    ///
    /// # Errors
    /// Scope, not found.
    pub async fn asset(self: &Arc<Self>, p: &Principal, hash: &str) -> Result<pb::AssetInfo> {
        p.require(Scope::View)?;
        let (app, tenant, hash) = (self.clone(), p.tenant_id.clone(), hash.to_owned());
        blocking(move || app.library.get(&tenant, &hash).map(|i| i.info())).await
    }

    /// An asset's bytes (for the web viewer).
    ///
    /// # Errors
    /// Scope, not found.
    pub async fn asset_bytes(
        self: &Arc<Self>,
        p: &Principal,
        hash: &str,
    ) -> Result<(String, Vec<u8>)> {
        p.require(Scope::View)?;
        let (app, tenant, hash) = (self.clone(), p.tenant_id.clone(), hash.to_owned());
        blocking(move || {
            app.library
                .bytes(&tenant, &hash)
                .map(|(r, b)| (r.format, b))
        })
        .await
    }

    /// ListAssets.
    ///
    /// # Errors
    /// Scope.
    pub async fn list_assets(self: &Arc<Self>, p: &Principal) -> Result<pb::ListAssetsResponse> {
        p.require(Scope::View)?;
        let (app, tenant) = (self.clone(), p.tenant_id.clone());
        blocking(move || {
            Ok(pb::ListAssetsResponse {
                assets: app
                    .library
                    .list(&tenant)?
                    .iter()
                    .map(|i| i.info())
                    .collect(),
            })
        })
        .await
    }

    /// CreateTenant (admins of the operator tenant).
    ///
    /// # Errors
    /// Scope.
    pub fn create_tenant(&self, p: &Principal, req: pb::CreateTenantRequest) -> Result<pb::Tenant> {
        self.gate(p, Scope::Admin)?;
        if p.tenant_id != OPERATOR_TENANT {
            return Err(ServiceError::PermissionDenied(
                "only admins of the operator tenant create tenants".into(),
            ));
        }
        if req.name.is_empty() || req.name.len() > 256 {
            return Err(ServiceError::InvalidArgument(
                "name must be 1..=256 bytes".into(),
            ));
        }
        let id = new_id("tn_")?;
        self.store.create_tenant(&id, &req.name)?;
        Ok(pb::Tenant { id, name: req.name })
    }

    /// CreateToken (admins, for their own tenant; operator admins for any).
    ///
    /// # Errors
    /// Scope, unknown tenant.
    pub fn create_token(&self, p: &Principal, req: pb::CreateTokenRequest) -> Result<pb::Token> {
        self.gate(p, Scope::Admin)?;
        let tenant = if req.tenant_id.is_empty() {
            p.tenant_id.clone()
        } else {
            req.tenant_id.clone()
        };
        if tenant != p.tenant_id && p.tenant_id != OPERATOR_TENANT {
            return Err(ServiceError::PermissionDenied(
                "an admin token makes tokens for its own tenant only".into(),
            ));
        }
        if !self.store.tenant_exists(&tenant)? {
            return Err(ServiceError::NotFound(format!("no tenant `{tenant}`")));
        }
        let mut scope = Scope::View;
        for s in &req.scopes {
            let s = match pb::Scope::try_from(*s) {
                Ok(pb::Scope::View) => Scope::View,
                Ok(pb::Scope::Control) => Scope::Control,
                Ok(pb::Scope::Admin) => Scope::Admin,
                _ => {
                    return Err(ServiceError::InvalidArgument(format!(
                        "scope {s} is not view, control or admin"
                    )));
                }
            };
            scope = scope.max(s);
        }
        let (id, secret) = self.auth.create_token(&self.store, &tenant, scope)?;
        let scopes = (1..=scope as i32).collect();
        Ok(pb::Token {
            id,
            tenant_id: tenant,
            scopes,
            secret,
        })
    }

    /// CreateTicket.
    ///
    /// # Errors
    /// Scope, not found.
    pub fn create_ticket(&self, p: &Principal, req: pb::CreateTicketRequest) -> Result<pb::Ticket> {
        self.gate(p, Scope::View)?;
        self.scene(p, &req.scene_id)?;
        let (ticket, expires) = self.auth.create_ticket(p, &req.scene_id)?;
        let left = expires.saturating_duration_since(Instant::now());
        let expires_unix_ns = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| (d + left).as_nanos() as i64);
        Ok(pb::Ticket {
            ticket,
            expires_unix_ns,
        })
    }

    /// Opens a subscription, holding one of the tenant's subscriber slots.
    ///
    /// # Errors
    /// Scope, not found, quota, invalid request.
    pub async fn subscribe(
        self: &Arc<Self>,
        p: &Principal,
        req: pb::SubscribeRequest,
        transport: &str,
    ) -> Result<(Subscription, SubscriberSlot)> {
        self.check_open()?;
        p.require(Scope::View)?;
        let s = self.scene(p, &req.scene_id)?;
        let slot = self.subscriber_slot(p)?;
        let sub = s.subscribe(req, transport).await?;
        Ok((sub, slot))
    }

    /// Takes one of the tenant's subscription slots (pose and frame streams share the quota).
    ///
    /// # Errors
    /// [`ServiceError::QuotaExceeded`].
    pub fn subscriber_slot(self: &Arc<Self>, p: &Principal) -> Result<SubscriberSlot> {
        let mut m = self
            .subscribers
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        let n = m.entry(p.tenant_id.clone()).or_insert(0);
        if *n >= self.config.limits.subscribers_per_tenant {
            return Err(ServiceError::QuotaExceeded(format!(
                "the tenant has {} open subscriptions, its quota",
                self.config.limits.subscribers_per_tenant
            )));
        }
        *n += 1;
        Ok(SubscriberSlot {
            app: self.clone(),
            tenant: p.tenant_id.clone(),
        })
    }

    /// Renders a frame of a scene on the server's GPU.
    ///
    /// # Errors
    /// Scope, not found, a bad request, [`ServiceError::Unavailable`] with no GPU.
    pub async fn render_frame(
        &self,
        p: &Principal,
        req: pb::RenderRequest,
    ) -> Result<pb::RenderResponse> {
        let t0 = std::time::Instant::now();
        let r = self.render_frame_unmetered(p, req).await;
        let status = r.as_ref().map_or_else(|e| e.status_name(), |_| "OK");
        self.metrics
            .count_render(status, t0.elapsed().as_secs_f64());
        r
    }

    /// [`App::render_frame`] without the metrics.
    async fn render_frame_unmetered(
        &self,
        p: &Principal,
        req: pb::RenderRequest,
    ) -> Result<pb::RenderResponse> {
        self.check_open()?;
        p.require(Scope::View)?;
        let mut job = crate::render::RenderJob::from_request(&req)?;
        let scene = self.scene(p, &req.scene_id)?;
        if self.scenes_are_remote() {
            // Drawn by the owning sim, with the scene's own scaled assets.
            return scene.render_remote(req).await;
        }
        let state = scene.state(req.tick).await?;
        if req.camera.is_none()
            && let Some(c) = &state.scenario_camera
        {
            let with_camera = pb::RenderRequest {
                camera: Some(*c),
                ..req.clone()
            };
            job = crate::render::RenderJob::from_request(&with_camera)?;
        }
        // The scene's assets as it draws them (scaled as its scenario says), else the
        // library's import of the file.
        let drawn = scene
            .info
            .drawn
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .clone();
        let mut assets = HashMap::new();
        for c in &state.characters {
            if !assets.contains_key(&c.asset_hash) && !c.asset_hash.is_empty() {
                let imported = match drawn.get(&c.asset_hash) {
                    Some(i) => i.clone(),
                    None => self.library.get(&p.tenant_id, &c.asset_hash)?,
                };
                assets.insert(c.asset_hash.clone(), imported);
            }
        }
        self.render.render(job, state, assets).await
    }

    /// Stops every scene (subscribers get `close`), then waits for the journal.
    pub async fn shutdown(&self) {
        self.shutting_down
            .store(true, std::sync::atomic::Ordering::Relaxed);
        let scenes: Vec<_> = self
            .scenes
            .write()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .drain()
            .map(|(_, s)| s)
            .collect();
        for s in scenes {
            s.shutdown(pb::Close {
                code: scene::close_code::GOING_AWAY,
                reason: "the server is shutting down; reconnect later".into(),
            })
            .await;
        }
        self.store.flush().await;
    }
}

/// Metres per unit of a bundled BVH file: the CMU conversions (`cmu_*`) use about
/// 0.0564 m per unit, the ACCAD files centimetres (as `tests/assets/manifest.toml` records).
fn bvh_scale(_dir: &std::path::Path, name: &str) -> f32 {
    if name.starts_with("cmu_") {
        0.0564
    } else {
        0.01
    }
}

/// The size and range checks of a CreateScene request.
fn check_create_scene(req: &pb::CreateSceneRequest) -> Result<()> {
    if req.scenario.len() > 1 << 20 {
        return Err(ServiceError::TooLarge(
            "a scenario is at most 1 MiB of TOML".into(),
        ));
    }
    if req.name.len() > 256 {
        return Err(ServiceError::InvalidArgument(
            "name is at most 256 bytes".into(),
        ));
    }
    if req.tick_rate_hz > 1000 {
        return Err(ServiceError::InvalidArgument(format!(
            "tick_rate_hz must be 1..=1000 (0: 60), got {}",
            req.tick_rate_hz
        )));
    }
    if req.idempotency_key.len() > 128 {
        return Err(ServiceError::InvalidArgument(
            "idempotency_key is at most 128 bytes".into(),
        ));
    }
    Ok(())
}
