//! [`Store`]: the one interface the service uses, over either backend, with the group-commit
//! writer thread and the local files of asset bytes.

use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};

use tokio::sync::oneshot;

use crate::backend::{Backend, Write, WriterConn};
use crate::error::{Result, StoreError};
use crate::rows::{
    AssetRow, IntegrityCheck, JournalRow, Lease, Marker, SceneRow, Snapshot, StoredScene,
    TicketRow, TokenRow,
};

/// The most writes one group commit holds.
const MAX_BATCH: usize = 1024;

enum WriterMsg {
    Write(Write, Option<u64>, Option<oneshot::Sender<Result<()>>>),
    Flush(oneshot::Sender<()>),
}

/// The store (see the crate's docs).
pub struct Store {
    backend: Arc<dyn Backend>,
    kind: &'static str,
    writer: Mutex<mpsc::Sender<WriterMsg>>,
    assets_dir: PathBuf,
    /// Why the database takes no writes at all (opened read-only), if so.
    read_only: Option<String>,
    /// The last journal commit's failure, until a commit succeeds again.
    failing: Arc<Mutex<Option<String>>>,
    /// Scenes a write of which failed or was fenced, until [`Store::take_write_failure`].
    failed_scenes: Arc<Mutex<HashSet<String>>>,
}

impl std::fmt::Debug for Store {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Store")
            .field("backend", &self.kind)
            .field("assets_dir", &self.assets_dir)
            .finish_non_exhaustive()
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

impl Store {
    /// Opens (creating) the SQLite database under `data_dir`, with the quick check.
    ///
    /// # Errors
    /// As [`Store::open_checked`].
    pub fn open(data_dir: &Path) -> Result<Store> {
        Self::open_checked(data_dir, IntegrityCheck::Quick)
    }

    /// Opens (creating) the SQLite database under `data_dir`: refused when the directory was
    /// initialised but the database is missing or empty, or when `check` finds damage. A
    /// database whose file permits no writes opens read-only: reads are served, writes are
    /// refused ([`Store::unwritable`]).
    ///
    /// # Errors
    /// [`StoreError::Io`] when the directory cannot be made; [`StoreError::Unavailable`] for
    /// a lost or damaged database.
    pub fn open_checked(data_dir: &Path, check: IntegrityCheck) -> Result<Store> {
        let assets_dir = make_assets_dir(data_dir)?;
        let (backend, read_only) = crate::sqlite::SqliteBackend::open(data_dir, check)?;
        Self::start(Arc::new(backend), "sqlite", assets_dir, read_only)
    }

    /// Connects to a PostgreSQL database shared by a cluster (`url`: a libpq connection
    /// string or URL), creating the schema if it is missing. Asset bytes live in the
    /// database and are cached under `cache_dir`.
    ///
    /// # Errors
    /// [`StoreError::Unavailable`] when the database cannot be reached;
    /// [`StoreError::Io`] when `cache_dir` cannot be made.
    pub fn connect(url: &str, cache_dir: &Path) -> Result<Store> {
        let assets_dir = make_assets_dir(cache_dir)?;
        let backend = crate::postgres_backend::PgBackend::connect(url)?;
        Self::start(Arc::new(backend), "postgres", assets_dir, None)
    }

    fn start(
        backend: Arc<dyn Backend>,
        kind: &'static str,
        assets_dir: PathBuf,
        read_only: Option<String>,
    ) -> Result<Store> {
        let conn = backend.writer()?;
        let failing = Arc::new(Mutex::new(None));
        let failed_scenes = Arc::new(Mutex::new(HashSet::new()));
        let (tx, rx) = mpsc::channel();
        let (f, fs) = (failing.clone(), failed_scenes.clone());
        std::thread::Builder::new()
            .name("rigstream-journal".into())
            .spawn(move || writer_loop(conn, &rx, &f, &fs))
            .map_err(|e| StoreError::Io(format!("journal thread: {e}")))?;
        Ok(Store {
            backend,
            kind,
            writer: Mutex::new(tx),
            assets_dir,
            read_only,
            failing,
            failed_scenes,
        })
    }

    /// Whether a write of `scene` failed or was fenced since the last call (and forgets
    /// it): its journal may then lack what the scene applied, so a scene on a shared store
    /// stops and is restored from what the store holds.
    pub fn take_write_failure(&self, scene: &str) -> bool {
        lock(&self.failed_scenes).remove(scene)
    }

    /// `sqlite` or `postgres`.
    pub fn backend_name(&self) -> &'static str {
        self.kind
    }

    /// Why the store cannot take writes now (read-only, or its last commit failed), if so.
    pub fn unwritable(&self) -> Option<String> {
        self.read_only
            .clone()
            .or_else(|| lock(&self.failing).clone())
    }

    /// Refuses a write to a read-only store before anything is applied.
    ///
    /// # Errors
    /// [`StoreError::Unavailable`].
    pub fn check_writable(&self) -> Result<()> {
        match &self.read_only {
            Some(why) => Err(StoreError::Unavailable(format!(
                "{why}: nothing was changed; the operator must make the data directory \
                 writable and restart"
            ))),
            None => Ok(()),
        }
    }

    /// Whether no tenant exists yet (first start).
    ///
    /// # Errors
    /// Store errors.
    pub fn is_empty(&self) -> Result<bool> {
        self.backend.is_empty()
    }

    /// Creates a tenant.
    ///
    /// # Errors
    /// Store errors.
    pub fn create_tenant(&self, id: &str, name: &str) -> Result<()> {
        self.check_writable()?;
        self.backend.create_tenant(id, name)
    }

    /// Whether a tenant exists.
    ///
    /// # Errors
    /// Store errors.
    pub fn tenant_exists(&self, id: &str) -> Result<bool> {
        self.backend.tenant_exists(id)
    }

    /// Stores a token (its secret only as a hash).
    ///
    /// # Errors
    /// Store errors.
    pub fn insert_token(&self, t: &TokenRow) -> Result<()> {
        self.check_writable()?;
        self.backend.insert_token(t)
    }

    /// Every token.
    ///
    /// # Errors
    /// Store errors.
    pub fn tokens(&self) -> Result<Vec<TokenRow>> {
        self.backend.tokens()
    }

    /// One token by id (a token made by another process of a cluster).
    ///
    /// # Errors
    /// Store errors.
    pub fn token(&self, id: &str) -> Result<Option<TokenRow>> {
        self.backend.token(id)
    }

    /// Stores a single-use ticket unless its tenant has `cap` unexpired ones open: `false`
    /// at the cap (one tenant cannot use up another's).
    ///
    /// # Errors
    /// Store errors.
    pub fn put_ticket(&self, t: &TicketRow, now_ms: i64, cap: u64) -> Result<bool> {
        self.check_writable()?;
        self.backend.put_ticket(t, now_ms, cap)
    }

    /// Removes and returns a ticket, so it opens one stream only, on whichever process.
    ///
    /// # Errors
    /// Store errors.
    pub fn take_ticket(&self, sha256: &str) -> Result<Option<TicketRow>> {
        self.backend.take_ticket(sha256)
    }

    /// Counts one call of `token` in the current one-second window (Unix seconds
    /// `window_s`) over every process of the store, and whether it is within `limit`: a
    /// token's rate limit across a cluster's edges.
    ///
    /// # Errors
    /// Store errors.
    pub fn count_call(&self, token: &str, window_s: i64, limit: u64) -> Result<bool> {
        Ok(self.backend.count_call(token, window_s)? <= limit)
    }

    /// Stores a new scene with its first scenario revision. Returns the existing scene id
    /// when the tenant already used `idempotency_key`.
    ///
    /// # Errors
    /// Store errors.
    pub fn insert_scene(
        &self,
        s: &SceneRow,
        idempotency_key: Option<&str>,
    ) -> Result<Option<String>> {
        self.check_writable()?;
        self.backend.insert_scene(s, idempotency_key)
    }

    /// Marks a scene deleted (its journal stays for audit).
    ///
    /// # Errors
    /// Store errors.
    pub fn delete_scene(&self, id: &str) -> Result<()> {
        self.check_writable()?;
        self.backend.delete_scene(id)
    }

    /// Scenes not deleted, oldest first. A row whose fields cannot be read (a name that is
    /// not text, a first scenario revision that is missing) comes back with the reason, so
    /// the scene is listed damaged instead of stopping the start; a row without a readable
    /// id or tenant cannot be attributed and is logged and left out.
    ///
    /// # Errors
    /// Store errors.
    pub fn live_scenes(&self) -> Result<Vec<StoredScene>> {
        self.backend.live_scenes()
    }

    /// One scene not deleted, if it is stored and readable.
    ///
    /// # Errors
    /// Store errors.
    pub fn live_scene(&self, id: &str) -> Result<Option<SceneRow>> {
        self.backend.live_scene(id)
    }

    /// Stores a scenario revision of a scene (RunScenario).
    ///
    /// # Errors
    /// Store errors.
    pub fn add_scenario_revision(&self, scene: &str, text: &str) -> Result<()> {
        self.check_writable()?;
        self.backend.add_scenario_revision(scene, text)
    }

    /// Records, for a scene's latest scenario revision, the content hash each file name of
    /// it resolved to (kept once: a revision's first resolution is its record).
    ///
    /// # Errors
    /// Store errors, [`StoreError::Unavailable`] when read-only.
    pub fn record_revision_assets(&self, scene: &str, files: &[(String, String)]) -> Result<()> {
        self.check_writable()?;
        self.backend.record_revision_assets(scene, files)
    }

    /// What [`Store::record_revision_assets`] recorded for the scene's latest revision:
    /// `(file, hash)`, by file.
    ///
    /// # Errors
    /// Store errors.
    pub fn revision_assets(&self, scene: &str) -> Result<Vec<(String, String)>> {
        self.backend.revision_assets(scene)
    }

    fn asset_path(&self, hash: &str) -> PathBuf {
        self.assets_dir.join(hash)
    }

    /// Stores asset bytes (by content hash; written once) and the tenant's metadata row.
    ///
    /// # Errors
    /// Store errors.
    pub fn put_asset(&self, row: &AssetRow, bytes: &[u8]) -> Result<()> {
        self.check_writable()?;
        self.write_asset_file(&row.hash, bytes)?;
        self.backend.put_asset(row, bytes)
    }

    fn write_asset_file(&self, hash: &str, bytes: &[u8]) -> Result<()> {
        let path = self.asset_path(hash);
        if path.exists() {
            return Ok(());
        }
        let tmp = path.with_extension("partial");
        std::fs::write(&tmp, bytes)
            .and_then(|()| std::fs::rename(&tmp, &path))
            .map_err(|e| StoreError::Io(format!("cannot store asset {hash}: {e}")))
    }

    /// An asset's bytes: from the local file, else from the database (PostgreSQL), cached.
    ///
    /// # Errors
    /// [`StoreError::Io`] when neither holds them.
    pub fn asset_bytes(&self, hash: &str) -> Result<Vec<u8>> {
        let path = self.asset_path(hash);
        match std::fs::read(&path) {
            Ok(b) => Ok(b),
            Err(file_error) => match self.backend.asset_bytes(hash)? {
                Some(b) => {
                    if let Err(e) = self.write_asset_file(hash, &b) {
                        tracing::warn!("asset cache: {e}");
                    }
                    Ok(b)
                }
                None => Err(StoreError::Io(format!(
                    "stored asset {} cannot be read: {file_error}",
                    path.display()
                ))),
            },
        }
    }

    /// Assets a tenant can use: its own and the public ones, its own first, newest first.
    ///
    /// # Errors
    /// Store errors.
    pub fn assets_for(&self, tenant: &str) -> Result<Vec<AssetRow>> {
        self.backend.assets_for(tenant)
    }

    /// Bytes of assets a tenant stored.
    ///
    /// # Errors
    /// Store errors.
    pub fn tenant_asset_bytes(&self, tenant: &str) -> Result<u64> {
        self.backend.tenant_asset_bytes(tenant)
    }

    /// Journal bytes of `tenant`'s live takes, over its scenes not deleted.
    ///
    /// # Errors
    /// Store errors.
    pub fn tenant_live_bytes(&self, tenant: &str) -> Result<u64> {
        self.backend.tenant_live_bytes(tenant)
    }

    /// A scene's journal, in order.
    ///
    /// # Errors
    /// Store errors.
    pub fn journal(&self, scene: &str) -> Result<Vec<JournalRow>> {
        self.backend.journal(scene)
    }

    /// The latest snapshot of a scene taken after journal row `seq` (0: before any).
    ///
    /// # Errors
    /// Store errors.
    pub fn last_snapshot(&self, scene: &str, seq: u64) -> Result<Option<Snapshot>> {
        self.backend.last_snapshot(scene, seq)
    }

    /// The newest state snapshot of a scene: `(seq, tick, state)`.
    ///
    /// # Errors
    /// Store errors.
    pub fn last_state_snapshot(&self, scene: &str) -> Result<Option<(u64, u64, Vec<u8>)>> {
        self.backend.last_state_snapshot(scene)
    }

    /// The markers of a take, by time.
    ///
    /// # Errors
    /// Store errors.
    pub fn markers(&self, tenant: &str, hash: &str) -> Result<Vec<Marker>> {
        self.backend.markers(tenant, hash)
    }

    /// Stores a marker unless the take has `cap` already (`None` then): counted and
    /// inserted atomically, so concurrent adds cannot pass the cap together.
    ///
    /// # Errors
    /// The store cannot take writes; store errors.
    pub fn add_marker(
        &self,
        tenant: &str,
        hash: &str,
        t_s: f64,
        note: &str,
        author: &str,
        cap: usize,
    ) -> Result<Option<Marker>> {
        self.check_writable()?;
        let mut m = Marker {
            id: 0,
            t_s,
            note: note.to_owned(),
            author: author.to_owned(),
            created_unix: crate::now_unix(),
        };
        Ok(self.backend.add_marker(tenant, hash, &m, cap)?.map(|id| {
            m.id = id;
            m
        }))
    }

    /// Deletes a marker; whether there was one.
    ///
    /// # Errors
    /// The store cannot take writes; store errors.
    pub fn delete_marker(&self, tenant: &str, hash: &str, id: i64) -> Result<bool> {
        self.check_writable()?;
        self.backend.delete_marker(tenant, hash, id)
    }

    /// Takes a scene's lease for `owner` for `ttl_ms` when nobody holds it or its holder's
    /// lease expired (the epoch goes up by one); `None` while another holder's lease runs.
    ///
    /// # Errors
    /// Store errors.
    pub fn acquire_lease(&self, scene: &str, owner: &str, ttl_ms: u64) -> Result<Option<Lease>> {
        self.check_writable()?;
        self.backend.acquire_lease(scene, owner, ttl_ms)
    }

    /// Extends a held lease by `ttl_ms` from now. `false` when another owner took it over:
    /// the holder must step down (its writes are refused from then on).
    ///
    /// # Errors
    /// Store errors.
    pub fn renew_lease(&self, lease: &Lease, ttl_ms: u64) -> Result<bool> {
        self.backend.renew_lease(lease, ttl_ms)
    }

    /// Gives a held lease up, so another owner can take the scene at once.
    ///
    /// # Errors
    /// Store errors.
    pub fn release_lease(&self, lease: &Lease) -> Result<()> {
        self.backend.release_lease(lease)
    }

    /// A scene's lease as stored (whoever holds it).
    ///
    /// # Errors
    /// Store errors.
    pub fn lease(&self, scene: &str) -> Result<Option<Lease>> {
        self.backend.lease(scene)
    }

    fn send(&self, m: WriterMsg) -> Result<()> {
        lock(&self.writer)
            .send(m)
            .map_err(|_| StoreError::Unavailable("the journal writer has stopped".into()))
    }

    /// Queues a journal row; the receiver resolves once it is committed.
    ///
    /// # Errors
    /// [`StoreError::Unavailable`] when read-only or the writer has stopped.
    pub fn append_journal(&self, row: JournalRow) -> Result<oneshot::Receiver<Result<()>>> {
        self.append(Write::Journal(row), None)
    }

    /// [`Store::append_journal`] under a lease: the row is committed only while the scene's
    /// lease still has `lease.epoch`; otherwise the receiver gets [`StoreError::Fenced`].
    ///
    /// # Errors
    /// As [`Store::append_journal`].
    pub fn append_journal_fenced(
        &self,
        row: JournalRow,
        lease: &Lease,
    ) -> Result<oneshot::Receiver<Result<()>>> {
        self.append(Write::Journal(row), Some(lease.epoch))
    }

    fn append(&self, w: Write, fence: Option<u64>) -> Result<oneshot::Receiver<Result<()>>> {
        self.check_writable()?;
        let (tx, rx) = oneshot::channel();
        self.send(WriterMsg::Write(w, fence, Some(tx)))?;
        Ok(rx)
    }

    /// Queues a state snapshot (the scene's saved state after journal row `seq`); older
    /// ones of the scene are dropped in the same transaction. `fence`: the writer's lease
    /// epoch, if it holds one (a fenced write is dropped).
    pub fn state_snapshot(&self, scene: &str, seq: u64, tick: u64, state: Vec<u8>) {
        self.state_snapshot_fenced(scene, seq, tick, state, None);
    }

    /// [`Store::state_snapshot`] under a lease epoch (dropped when the lease moved on).
    pub fn state_snapshot_fenced(
        &self,
        scene: &str,
        seq: u64,
        tick: u64,
        state: Vec<u8>,
        fence: Option<u64>,
    ) {
        let w = Write::State {
            scene: scene.to_owned(),
            seq,
            tick,
            state,
        };
        let _ = self.send(WriterMsg::Write(w, fence, None));
    }

    /// Queues a tick digest (not waited for).
    pub fn snapshot(&self, s: Snapshot) {
        self.snapshot_fenced(s, None);
    }

    /// [`Store::snapshot`] under a lease epoch (dropped when the lease moved on).
    pub fn snapshot_fenced(&self, s: Snapshot, fence: Option<u64>) {
        let _ = self.send(WriterMsg::Write(Write::Digest(s), fence, None));
    }

    /// Waits until everything queued before is committed.
    pub async fn flush(&self) {
        let (tx, rx) = oneshot::channel();
        if self.send(WriterMsg::Flush(tx)).is_ok() {
            let _ = rx.await;
        }
    }
}

fn make_assets_dir(dir: &Path) -> Result<PathBuf> {
    let assets_dir = dir.join("assets");
    std::fs::create_dir_all(&assets_dir).map_err(|e| {
        StoreError::Io(format!(
            "cannot create data directory {}: {e}",
            assets_dir.display()
        ))
    })?;
    Ok(assets_dir)
}

/// Commits whatever is waiting as one transaction, answers each journal row, and keeps the
/// last failure for [`Store::unwritable`] until a commit succeeds again.
fn writer_loop(
    mut conn: Box<dyn WriterConn>,
    rx: &mpsc::Receiver<WriterMsg>,
    failing: &Mutex<Option<String>>,
    failed_scenes: &Mutex<HashSet<String>>,
) {
    while let Ok(first) = rx.recv() {
        let mut batch = vec![first];
        while batch.len() < MAX_BATCH {
            match rx.try_recv() {
                Ok(m) => batch.push(m),
                Err(_) => break,
            }
        }
        let writes: Vec<(&Write, Option<u64>)> = batch
            .iter()
            .filter_map(|m| match m {
                WriterMsg::Write(w, fence, _) => Some((w, *fence)),
                WriterMsg::Flush(_) => None,
            })
            .collect();
        let result = conn.commit(&writes);
        let fenced: Vec<(String, u64)> = match &result {
            Ok(written) => writes
                .iter()
                .zip(written)
                .filter(|(_, ok)| !**ok)
                .map(|((w, fence), _)| (w.scene().to_owned(), fence.unwrap_or(0)))
                .collect(),
            Err(_) => Vec::new(),
        };
        {
            let mut failed = lock(failed_scenes);
            if result.is_err() {
                failed.extend(writes.iter().map(|(w, _)| w.scene().to_owned()));
            }
            failed.extend(fenced.iter().map(|(scene, _)| scene.clone()));
        }
        drop(writes);
        let flushed = batch.iter().any(|m| matches!(m, WriterMsg::Flush(_)));
        if result.is_ok() && flushed {
            conn.after_flush();
        }
        // The failure is recorded before anyone hears of it, so a caller told of it sees it
        // in `unwritable` too.
        *lock(failing) = match &result {
            Ok(_) => None,
            Err(e) => {
                tracing::error!("journal commit failed: {e}");
                Some(format!("the last journal commit failed: {e}"))
            }
        };
        answer(batch, &result, fenced);
    }
}

/// Tells each queued write how its commit went, in batch order.
fn answer(batch: Vec<WriterMsg>, result: &Result<Vec<bool>>, fenced: Vec<(String, u64)>) {
    let mut written = result.as_ref().ok().map(|w| w.iter());
    let mut fenced = fenced.into_iter();
    for m in batch {
        match m {
            WriterMsg::Write(w, _, reply) => {
                let ok = written.as_mut().and_then(Iterator::next).copied();
                let outcome = match (ok, result) {
                    (Some(true), _) => Ok(()),
                    (Some(false), _) => {
                        let (scene, epoch) =
                            fenced.next().unwrap_or_else(|| (w.scene().to_owned(), 0));
                        tracing::warn!(scene, epoch, "a write under a lost lease was refused");
                        Err(StoreError::Fenced { scene, epoch })
                    }
                    (None, Err(e)) => Err(StoreError::Unavailable(format!(
                        "the store failed to commit ({e}); nothing was stored"
                    ))),
                    (None, Ok(_)) => Err(StoreError::Query(
                        "the writer answered fewer writes than it was given".into(),
                    )),
                };
                if let Some(reply) = reply {
                    let _ = reply.send(outcome);
                }
            }
            WriterMsg::Flush(reply) => {
                let _ = reply.send(());
            }
        }
    }
}
