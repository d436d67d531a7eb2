//! The durable store: one SQLite database (WAL) under the data directory with tenants,
//! hashed tokens, scenes, scenario revisions, asset metadata (asset bytes live next to it,
//! named by content hash), the journal of accepted control commands and tick/digest
//! snapshots. Journal rows are committed by one writer thread that batches whatever is
//! waiting into one transaction (group commit); a command is acknowledged after its commit.

use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};

use rusqlite::{Connection, OptionalExtension, params};
use sha2::{Digest, Sha256};
use tokio::sync::oneshot;

use crate::error::{Result, ServiceError};

const SCHEMA: &str = "
CREATE TABLE IF NOT EXISTS tenants(
  id TEXT PRIMARY KEY, name TEXT NOT NULL, created_unix INTEGER NOT NULL);
CREATE TABLE IF NOT EXISTS tokens(
  id TEXT PRIMARY KEY, tenant_id TEXT NOT NULL REFERENCES tenants(id),
  secret_sha256 TEXT NOT NULL, scope INTEGER NOT NULL, created_unix INTEGER NOT NULL);
CREATE TABLE IF NOT EXISTS scenes(
  id TEXT PRIMARY KEY, tenant_id TEXT NOT NULL REFERENCES tenants(id), name TEXT NOT NULL,
  tick_rate_hz INTEGER NOT NULL, deleted INTEGER NOT NULL DEFAULT 0,
  idempotency_key TEXT, created_unix INTEGER NOT NULL);
CREATE UNIQUE INDEX IF NOT EXISTS scenes_idem ON scenes(tenant_id, idempotency_key)
  WHERE idempotency_key IS NOT NULL;
CREATE TABLE IF NOT EXISTS scenario_revisions(
  scene_id TEXT NOT NULL REFERENCES scenes(id), revision INTEGER NOT NULL, text TEXT NOT NULL,
  created_unix INTEGER NOT NULL, PRIMARY KEY(scene_id, revision));
CREATE TABLE IF NOT EXISTS revision_assets(
  scene_id TEXT NOT NULL, revision INTEGER NOT NULL, file TEXT NOT NULL, hash TEXT NOT NULL,
  PRIMARY KEY(scene_id, revision, file));
CREATE TABLE IF NOT EXISTS assets(
  tenant_id TEXT NOT NULL, hash TEXT NOT NULL, name TEXT NOT NULL, format TEXT NOT NULL,
  size_bytes INTEGER NOT NULL, unit_scale REAL NOT NULL, created_unix INTEGER NOT NULL,
  PRIMARY KEY(tenant_id, hash));
CREATE TABLE IF NOT EXISTS journal(
  scene_id TEXT NOT NULL, seq INTEGER NOT NULL, after_tick INTEGER NOT NULL,
  kind TEXT NOT NULL, body BLOB NOT NULL, idempotency_key TEXT, response BLOB NOT NULL,
  created_unix INTEGER NOT NULL, PRIMARY KEY(scene_id, seq));
CREATE TABLE IF NOT EXISTS state_snapshots(
  scene_id TEXT NOT NULL, seq INTEGER NOT NULL, tick INTEGER NOT NULL, state BLOB NOT NULL,
  PRIMARY KEY(scene_id, seq, tick));
CREATE TABLE IF NOT EXISTS snapshots(
  scene_id TEXT NOT NULL, seq INTEGER NOT NULL, tick INTEGER NOT NULL, digest TEXT NOT NULL,
  PRIMARY KEY(scene_id, seq, tick));
CREATE TABLE IF NOT EXISTS take_markers(
  id INTEGER PRIMARY KEY AUTOINCREMENT, tenant_id TEXT NOT NULL, asset_hash TEXT NOT NULL,
  t_s REAL NOT NULL, note TEXT NOT NULL, author TEXT NOT NULL, created_unix INTEGER NOT NULL);
CREATE INDEX IF NOT EXISTS take_markers_take ON take_markers(tenant_id, asset_hash);
";

/// The tenant every public (bundled) asset belongs to.
pub const PUBLIC_TENANT: &str = "*";

pub(crate) fn now_unix() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs() as i64)
}

/// Lower-case hex.
pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// SHA-256 of `bytes`, hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    hex(&Sha256::digest(bytes))
}

/// `n` random bytes from the operating system.
///
/// # Errors
/// [`ServiceError::Internal`] when the OS has no randomness.
pub fn random_bytes(n: usize) -> Result<Vec<u8>> {
    let mut b = vec![0u8; n];
    getrandom::fill(&mut b).map_err(|e| ServiceError::Internal(format!("randomness: {e}")))?;
    Ok(b)
}

fn open_connection(path: &Path, read_only: bool) -> Result<Connection> {
    let c = if read_only {
        Connection::open_with_flags(path, rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY)
    } else {
        Connection::open(path)
    }
    .map_err(|e| damaged(path, &e.to_string()))?;
    c.busy_timeout(std::time::Duration::from_secs(5))?;
    if !read_only {
        c.pragma_update(None, "journal_mode", "WAL")
            .map_err(|e| damaged(path, &e.to_string()))?;
        c.pragma_update(None, "synchronous", "FULL")?;
    }
    c.pragma_update(None, "foreign_keys", "ON")?;
    Ok(c)
}

/// The refusal to start on a database that cannot be read as one.
fn damaged(path: &Path, what: &str) -> ServiceError {
    ServiceError::StoreUnavailable(format!(
        "{} is damaged ({what}); restore it from a backup: the server does not start on a \
         damaged store",
        path.display()
    ))
}

/// How thoroughly the database is checked when the store opens.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IntegrityCheck {
    /// `PRAGMA quick_check`: every page's structure, in about a second per GB.
    Quick,
    /// `PRAGMA integrity_check`: also every index against its table.
    Full,
}

/// Refuses a data directory that was initialised (it holds the admin token or stored
/// assets) whose database is missing or empty: starting there would be a first start that
/// issues a new admin token over a lost store.
fn refuse_lost_database(data_dir: &Path, db: &Path) -> Result<()> {
    let initialised = data_dir.join("admin-token").exists()
        || std::fs::read_dir(data_dir.join("assets")).is_ok_and(|mut d| d.next().is_some());
    if !initialised {
        return Ok(());
    }
    let state = match std::fs::metadata(db) {
        Err(_) => "missing",
        Ok(m) if m.len() == 0 => "empty",
        Ok(_) => return Ok(()),
    };
    Err(ServiceError::StoreUnavailable(format!(
        "{} is {state}, but {} was initialised (it holds the admin token or stored assets): \
         restore the database from a backup, or move the directory aside to start afresh; \
         the server does not start over a lost store",
        db.display(),
        data_dir.display()
    )))
}

/// Runs the check; anything but one `ok` row is damage.
fn check_integrity(c: &Connection, path: &Path, check: IntegrityCheck) -> Result<()> {
    let pragma = match check {
        IntegrityCheck::Quick => "quick_check",
        IntegrityCheck::Full => "integrity_check",
    };
    let rows: rusqlite::Result<Vec<String>> = c
        .prepare(&format!("PRAGMA {pragma}"))
        .and_then(|mut st| st.query_map([], |r| r.get(0))?.collect());
    match rows {
        Ok(r) if r.len() == 1 && r[0] == "ok" => Ok(()),
        Ok(r) => {
            let first: Vec<&str> = r.iter().take(5).map(String::as_str).collect();
            Err(damaged(
                path,
                &format!("PRAGMA {pragma}: {}", first.join("; ")),
            ))
        }
        Err(e) => Err(damaged(path, &format!("PRAGMA {pragma}: {e}"))),
    }
}

/// A stored token.
#[derive(Debug, Clone)]
pub struct TokenRow {
    /// Public id (the part before the dot).
    pub id: String,
    /// Owning tenant.
    pub tenant_id: String,
    /// SHA-256 of the secret, hex.
    pub secret_sha256: String,
    /// Scope level (1 view, 2 control, 3 admin).
    pub scope: u8,
}

/// A stored scene.
#[derive(Debug, Clone)]
pub struct SceneRow {
    /// Id.
    pub id: String,
    /// Owner.
    pub tenant_id: String,
    /// Name.
    pub name: String,
    /// Tick rate at creation.
    pub tick_rate_hz: u32,
    /// The first scenario revision.
    pub scenario: String,
}

/// A stored scene as the start reads it: its row, and why it cannot be restored when one of
/// its fields cannot be read.
#[derive(Debug, Clone)]
pub struct StoredScene {
    /// The row (an unreadable field empty).
    pub row: SceneRow,
    /// What could not be read, if anything.
    pub damage: Option<String>,
}

/// Stored asset metadata (the bytes are in `assets/<hash>`).
#[derive(Debug, Clone, PartialEq)]
pub struct AssetRow {
    /// Owner (or [`PUBLIC_TENANT`]).
    pub tenant_id: String,
    /// SHA-256 of the bytes, hex.
    pub hash: String,
    /// File name given at upload.
    pub name: String,
    /// `glb`, `gltf` or `bvh`.
    pub format: String,
    /// Bytes.
    pub size_bytes: u64,
    /// BVH metres per unit.
    pub unit_scale: f32,
}

/// One accepted control command of a scene.
#[derive(Debug, Clone)]
pub struct JournalRow {
    /// Scene.
    pub scene_id: String,
    /// Order within the scene (1, 2, …).
    pub seq: u64,
    /// The scene's tick when the command was accepted (it applies from the next one).
    pub after_tick: u64,
    /// Which request (`commands`, `spawn`, `despawn`, `control`, `scenario`).
    pub kind: String,
    /// The request, protobuf-encoded.
    pub body: Vec<u8>,
    /// The client's idempotency key.
    pub idempotency_key: Option<String>,
    /// The response, protobuf-encoded (returned again for a retried key).
    pub response: Vec<u8>,
}

/// A scene's tick and digest after journal row `seq`: where a restart resumes the clock, and
/// the check that replay reproduced the run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Snapshot {
    /// Scene.
    pub scene_id: String,
    /// The last journal row applied.
    pub seq: u64,
    /// The tick.
    pub tick: u64,
    /// The scene's digest at that tick.
    pub digest: String,
}

enum WriterMsg {
    Journal(JournalRow, oneshot::Sender<Result<()>>),
    Snapshot(Snapshot),
    State(String, u64, u64, Vec<u8>),
    Flush(oneshot::Sender<()>),
}

/// The store.
pub struct Store {
    db: Mutex<Connection>,
    writer: Mutex<mpsc::Sender<WriterMsg>>,
    assets_dir: PathBuf,
    /// Why the database takes no writes at all (opened read-only), if so.
    read_only: Option<String>,
    /// The last journal commit's failure, until a commit succeeds again.
    failing: Arc<Mutex<Option<String>>>,
}

impl std::fmt::Debug for Store {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Store")
            .field("assets_dir", &self.assets_dir)
            .finish()
    }
}

impl Store {
    /// Opens (creating) the database under `data_dir`, with the quick check.
    ///
    /// # Errors
    /// As [`Store::open_checked`].
    pub fn open(data_dir: &Path) -> Result<Store> {
        Self::open_checked(data_dir, IntegrityCheck::Quick)
    }

    /// Opens (creating) the database under `data_dir`: refused when the directory was
    /// initialised but the database is missing or empty, or when `check` finds damage. A
    /// database whose file permits no writes opens read-only: reads are served, writes are
    /// refused ([`Store::unwritable`]).
    ///
    /// # Errors
    /// [`ServiceError::Internal`] when the directory cannot be made;
    /// [`ServiceError::StoreUnavailable`] for a lost or damaged database.
    pub fn open_checked(data_dir: &Path, check: IntegrityCheck) -> Result<Store> {
        let assets_dir = data_dir.join("assets");
        let path = data_dir.join("rigstream.db");
        refuse_lost_database(data_dir, &path)?;
        std::fs::create_dir_all(&assets_dir).map_err(|e| {
            ServiceError::Internal(format!(
                "cannot create data directory {}: {e}",
                assets_dir.display()
            ))
        })?;
        // The permission bits say what the operator wants, also to a process (root) that
        // the file system would let write.
        let marked_read_only =
            std::fs::metadata(&path).is_ok_and(|m| m.len() > 0 && m.permissions().readonly());
        let db = open_connection(&path, marked_read_only)?;
        if path.metadata().is_ok_and(|m| m.len() > 0) {
            check_integrity(&db, &path, check)?;
        }
        let read_only = (marked_read_only || db.is_readonly("main")?)
            .then(|| format!("{} is read-only", path.display()));
        if let Some(why) = &read_only {
            tracing::error!("{why}: serving reads, refusing every write");
        } else {
            db.execute_batch(SCHEMA)?;
        }
        let wconn = open_connection(&path, read_only.is_some())?;
        let failing = Arc::new(Mutex::new(None));
        let (tx, rx) = mpsc::channel();
        let f = failing.clone();
        std::thread::Builder::new()
            .name("rigstream-journal".into())
            .spawn(move || writer_loop(wconn, rx, &f))
            .map_err(|e| ServiceError::Internal(format!("journal thread: {e}")))?;
        Ok(Store {
            db: Mutex::new(db),
            writer: Mutex::new(tx),
            assets_dir,
            read_only,
            failing,
        })
    }

    /// Why the store cannot take writes now (read-only, or its last commit failed), if so.
    pub fn unwritable(&self) -> Option<String> {
        self.read_only.clone().or_else(|| {
            self.failing
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner)
                .clone()
        })
    }

    /// Refuses a write to a read-only store before anything is applied.
    ///
    /// # Errors
    /// [`ServiceError::StoreUnavailable`].
    pub fn check_writable(&self) -> Result<()> {
        match &self.read_only {
            Some(why) => Err(ServiceError::StoreUnavailable(format!(
                "{why}: nothing was changed; the operator must make the data directory \
                 writable and restart"
            ))),
            None => Ok(()),
        }
    }

    pub(crate) fn db(&self) -> std::sync::MutexGuard<'_, Connection> {
        self.db
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Whether no tenant exists yet (first start).
    ///
    /// # Errors
    /// Store errors.
    pub fn is_empty(&self) -> Result<bool> {
        let n: i64 = self
            .db()
            .query_row("SELECT COUNT(*) FROM tenants", [], |r| r.get(0))?;
        Ok(n == 0)
    }

    /// Creates a tenant.
    ///
    /// # Errors
    /// Store errors.
    pub fn create_tenant(&self, id: &str, name: &str) -> Result<()> {
        self.check_writable()?;
        self.db().execute(
            "INSERT INTO tenants(id, name, created_unix) VALUES (?1, ?2, ?3)",
            params![id, name, now_unix()],
        )?;
        Ok(())
    }

    /// Whether a tenant exists.
    ///
    /// # Errors
    /// Store errors.
    pub fn tenant_exists(&self, id: &str) -> Result<bool> {
        Ok(self
            .db()
            .query_row("SELECT 1 FROM tenants WHERE id = ?1", [id], |_| Ok(()))
            .optional()?
            .is_some())
    }

    /// Stores a token (its secret only as a hash).
    ///
    /// # Errors
    /// Store errors.
    pub fn insert_token(&self, t: &TokenRow) -> Result<()> {
        self.check_writable()?;
        self.db().execute(
            "INSERT INTO tokens(id, tenant_id, secret_sha256, scope, created_unix) VALUES (?1, ?2, ?3, ?4, ?5)",
            params![t.id, t.tenant_id, t.secret_sha256, t.scope, now_unix()],
        )?;
        Ok(())
    }

    /// Every token.
    ///
    /// # Errors
    /// Store errors.
    pub fn tokens(&self) -> Result<Vec<TokenRow>> {
        let db = self.db();
        let mut st = db.prepare("SELECT id, tenant_id, secret_sha256, scope FROM tokens")?;
        let rows = st.query_map([], |r| {
            Ok(TokenRow {
                id: r.get(0)?,
                tenant_id: r.get(1)?,
                secret_sha256: r.get(2)?,
                scope: r.get(3)?,
            })
        })?;
        Ok(rows.collect::<std::result::Result<_, _>>()?)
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
        let mut db = self.db();
        let tx = db.transaction()?;
        if let Some(k) = idempotency_key {
            let existing: Option<String> = tx
                .query_row(
                    "SELECT id FROM scenes WHERE tenant_id = ?1 AND idempotency_key = ?2",
                    params![s.tenant_id, k],
                    |r| r.get(0),
                )
                .optional()?;
            if existing.is_some() {
                return Ok(existing);
            }
        }
        tx.execute(
            "INSERT INTO scenes(id, tenant_id, name, tick_rate_hz, idempotency_key, created_unix) VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
            params![s.id, s.tenant_id, s.name, s.tick_rate_hz, idempotency_key, now_unix()],
        )?;
        tx.execute(
            "INSERT INTO scenario_revisions(scene_id, revision, text, created_unix) VALUES (?1, 1, ?2, ?3)",
            params![s.id, s.scenario, now_unix()],
        )?;
        tx.commit()?;
        Ok(None)
    }

    /// Marks a scene deleted (its journal stays for audit).
    ///
    /// # Errors
    /// Store errors.
    pub fn delete_scene(&self, id: &str) -> Result<()> {
        self.check_writable()?;
        self.db()
            .execute("UPDATE scenes SET deleted = 1 WHERE id = ?1", [id])?;
        Ok(())
    }

    /// Scenes not deleted, oldest first. A row whose fields cannot be read (a name that is
    /// not text, a first scenario revision that is missing) comes back with the reason, so
    /// the scene is listed damaged instead of stopping the start; a row without a readable
    /// id or tenant cannot be attributed and is logged and left out.
    ///
    /// # Errors
    /// Store errors.
    pub fn live_scenes(&self) -> Result<Vec<StoredScene>> {
        let db = self.db();
        let mut st = db.prepare(
            "SELECT s.id, s.tenant_id, s.name, s.tick_rate_hz, r.text FROM scenes s
             LEFT JOIN scenario_revisions r ON r.scene_id = s.id AND r.revision = 1
             WHERE s.deleted = 0 ORDER BY s.created_unix, s.rowid",
        )?;
        let mut rows = st.query([])?;
        let mut out = Vec::new();
        while let Some(r) = rows.next()? {
            let (id, tenant_id) = match (r.get::<_, String>(0), r.get::<_, String>(1)) {
                (Ok(id), Ok(tenant)) => (id, tenant),
                (id, tenant) => {
                    tracing::error!(
                        ?id,
                        ?tenant,
                        "a scene row without a readable id or tenant is left out"
                    );
                    continue;
                }
            };
            let mut damage = None;
            let mut field = |what: &str, e: rusqlite::Error| {
                damage.get_or_insert_with(|| format!("its stored {what} cannot be read ({e})"));
            };
            let name = r.get::<_, String>(2).unwrap_or_else(|e| {
                field("name", e);
                String::new()
            });
            let tick_rate_hz = r.get::<_, u32>(3).unwrap_or_else(|e| {
                field("tick rate", e);
                0
            });
            let scenario = match r.get::<_, Option<String>>(4) {
                Ok(Some(text)) => text,
                Ok(None) => {
                    damage.get_or_insert_with(|| "its first scenario revision is missing".into());
                    String::new()
                }
                Err(e) => {
                    field("first scenario revision", e);
                    String::new()
                }
            };
            out.push(StoredScene {
                row: SceneRow {
                    id,
                    tenant_id,
                    name,
                    tick_rate_hz,
                    scenario,
                },
                damage,
            });
        }
        Ok(out)
    }

    /// Stores a scenario revision of a scene (RunScenario).
    ///
    /// # Errors
    /// Store errors.
    pub fn add_scenario_revision(&self, scene: &str, text: &str) -> Result<()> {
        self.check_writable()?;
        self.db().execute(
            "INSERT INTO scenario_revisions(scene_id, revision, text, created_unix)
             SELECT ?1, COALESCE(MAX(revision), 0) + 1, ?2, ?3 FROM scenario_revisions WHERE scene_id = ?1",
            params![scene, text, now_unix()],
        )?;
        Ok(())
    }

    /// Records, for a scene's latest scenario revision, the content hash each file name of
    /// it resolved to (kept once: a revision's first resolution is its record).
    ///
    /// # Errors
    /// Store errors, [`ServiceError::StoreUnavailable`] when read-only.
    pub fn record_revision_assets(&self, scene: &str, files: &[(String, String)]) -> Result<()> {
        self.check_writable()?;
        let db = self.db();
        for (file, hash) in files {
            db.execute(
                "INSERT OR IGNORE INTO revision_assets(scene_id, revision, file, hash)
                 SELECT ?1, MAX(revision), ?2, ?3 FROM scenario_revisions WHERE scene_id = ?1",
                params![scene, file, hash],
            )?;
        }
        Ok(())
    }

    /// What [`Store::record_revision_assets`] recorded for the scene's latest revision:
    /// `(file, hash)`, by file.
    ///
    /// # Errors
    /// Store errors.
    pub fn revision_assets(&self, scene: &str) -> Result<Vec<(String, String)>> {
        let db = self.db();
        let mut q = db.prepare(
            "SELECT file, hash FROM revision_assets WHERE scene_id = ?1 AND revision =
             (SELECT MAX(revision) FROM scenario_revisions WHERE scene_id = ?1) ORDER BY file",
        )?;
        let rows = q.query_map(params![scene], |r| Ok((r.get(0)?, r.get(1)?)))?;
        Ok(rows.collect::<std::result::Result<_, _>>()?)
    }

    /// The file holding an asset's bytes.
    pub fn asset_path(&self, hash: &str) -> PathBuf {
        self.assets_dir.join(hash)
    }

    /// Stores asset bytes (by content hash; written once) and the tenant's metadata row.
    ///
    /// # Errors
    /// Store errors.
    pub fn put_asset(&self, row: &AssetRow, bytes: &[u8]) -> Result<()> {
        self.check_writable()?;
        let path = self.asset_path(&row.hash);
        if !path.exists() {
            let tmp = path.with_extension("partial");
            std::fs::write(&tmp, bytes)
                .and_then(|()| std::fs::rename(&tmp, &path))
                .map_err(|e| ServiceError::Internal(format!("cannot store asset: {e}")))?;
        }
        self.db().execute(
            "INSERT OR IGNORE INTO assets(tenant_id, hash, name, format, size_bytes, unit_scale, created_unix)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)",
            params![row.tenant_id, row.hash, row.name, row.format, row.size_bytes as i64, row.unit_scale, now_unix()],
        )?;
        Ok(())
    }

    /// Assets a tenant can use: its own and the public ones, newest first.
    ///
    /// # Errors
    /// Store errors.
    pub fn assets_for(&self, tenant: &str) -> Result<Vec<AssetRow>> {
        let db = self.db();
        let mut st = db.prepare(
            "SELECT tenant_id, hash, name, format, size_bytes, unit_scale FROM assets
             WHERE tenant_id = ?1 OR tenant_id = ?2 ORDER BY (tenant_id = ?1) DESC, created_unix DESC, rowid DESC",
        )?;
        let rows = st.query_map(params![tenant, PUBLIC_TENANT], |r| {
            Ok(AssetRow {
                tenant_id: r.get(0)?,
                hash: r.get(1)?,
                name: r.get(2)?,
                format: r.get(3)?,
                size_bytes: r.get::<_, i64>(4)? as u64,
                unit_scale: r.get(5)?,
            })
        })?;
        Ok(rows.collect::<std::result::Result<_, _>>()?)
    }

    /// Bytes of assets a tenant stored.
    ///
    /// # Errors
    /// Store errors.
    pub fn tenant_asset_bytes(&self, tenant: &str) -> Result<u64> {
        let n: i64 = self.db().query_row(
            "SELECT COALESCE(SUM(size_bytes), 0) FROM assets WHERE tenant_id = ?1",
            [tenant],
            |r| r.get(0),
        )?;
        Ok(n as u64)
    }

    /// Journal bytes of `tenant`'s live takes, over its scenes not deleted.
    ///
    /// # Errors
    /// Store errors.
    pub fn tenant_live_bytes(&self, tenant: &str) -> Result<u64> {
        let n: i64 = self.db().query_row(
            "SELECT COALESCE(SUM(length(j.body)), 0) FROM journal j JOIN scenes s \
             ON s.id = j.scene_id WHERE s.tenant_id = ?1 AND s.deleted = 0 AND j.kind = 'live'",
            [tenant],
            |r| r.get(0),
        )?;
        Ok(n as u64)
    }

    /// A scene's journal, in order.
    ///
    /// # Errors
    /// Store errors.
    pub fn journal(&self, scene: &str) -> Result<Vec<JournalRow>> {
        let db = self.db();
        let mut st = db.prepare(
            "SELECT seq, after_tick, kind, body, idempotency_key, response FROM journal
             WHERE scene_id = ?1 ORDER BY seq",
        )?;
        let rows = st.query_map([scene], |r| {
            Ok(JournalRow {
                scene_id: scene.to_owned(),
                seq: r.get::<_, i64>(0)? as u64,
                after_tick: r.get::<_, i64>(1)? as u64,
                kind: r.get(2)?,
                body: r.get(3)?,
                idempotency_key: r.get(4)?,
                response: r.get(5)?,
            })
        })?;
        Ok(rows.collect::<std::result::Result<_, _>>()?)
    }

    /// The latest snapshot of a scene taken after journal row `seq` (0: before any).
    ///
    /// # Errors
    /// Store errors.
    pub fn last_snapshot(&self, scene: &str, seq: u64) -> Result<Option<Snapshot>> {
        Ok(self
            .db()
            .query_row(
                "SELECT tick, digest FROM snapshots WHERE scene_id = ?1 AND seq = ?2 ORDER BY tick DESC LIMIT 1",
                params![scene, seq as i64],
                |r| {
                    Ok(Snapshot {
                        scene_id: scene.to_owned(),
                        seq,
                        tick: r.get::<_, i64>(0)? as u64,
                        digest: r.get(1)?,
                    })
                },
            )
            .optional()?)
    }

    fn send(&self, m: WriterMsg) -> Result<()> {
        self.writer
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .send(m)
            .map_err(|_| ServiceError::Unavailable("the journal writer has stopped".into()))
    }

    /// Queues a journal row; the receiver resolves once it is committed.
    ///
    /// # Errors
    /// [`ServiceError::Unavailable`] when the writer has stopped.
    pub fn append_journal(&self, row: JournalRow) -> Result<oneshot::Receiver<Result<()>>> {
        self.check_writable()?;
        let (tx, rx) = oneshot::channel();
        self.send(WriterMsg::Journal(row, tx))?;
        Ok(rx)
    }

    /// Queues a state snapshot (the scene's saved state after journal row `seq`); older
    /// ones of the scene are dropped in the same transaction.
    pub fn state_snapshot(&self, scene: &str, seq: u64, tick: u64, state: Vec<u8>) {
        let _ = self.send(WriterMsg::State(scene.to_owned(), seq, tick, state));
    }

    /// The newest state snapshot of a scene: `(seq, tick, state)`.
    ///
    /// # Errors
    /// Store errors.
    pub fn last_state_snapshot(&self, scene: &str) -> Result<Option<(u64, u64, Vec<u8>)>> {
        Ok(self
            .db()
            .query_row(
                "SELECT seq, tick, state FROM state_snapshots WHERE scene_id = ?1 ORDER BY seq DESC, tick DESC LIMIT 1",
                [scene],
                |r| Ok((r.get::<_, i64>(0)? as u64, r.get::<_, i64>(1)? as u64, r.get(2)?)),
            )
            .optional()?)
    }

    /// Queues a snapshot row (not waited for).
    pub fn snapshot(&self, s: Snapshot) {
        let _ = self.send(WriterMsg::Snapshot(s));
    }

    /// Waits until everything queued before is committed.
    pub async fn flush(&self) {
        let (tx, rx) = oneshot::channel();
        if self.send(WriterMsg::Flush(tx)).is_ok() {
            let _ = rx.await;
        }
    }
}

fn writer_loop(
    mut conn: Connection,
    rx: mpsc::Receiver<WriterMsg>,
    failing: &Mutex<Option<String>>,
) {
    while let Ok(first) = rx.recv() {
        let mut batch = vec![first];
        while let Ok(m) = rx.try_recv() {
            batch.push(m);
            if batch.len() >= 1024 {
                break;
            }
        }
        let result = (|| -> rusqlite::Result<()> {
            let tx = conn.transaction()?;
            for m in &batch {
                match m {
                    WriterMsg::Journal(r, _) => {
                        tx.execute(
                            "INSERT INTO journal(scene_id, seq, after_tick, kind, body, idempotency_key, response, created_unix)
                             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8)",
                            params![r.scene_id, r.seq as i64, r.after_tick as i64, r.kind, r.body, r.idempotency_key, r.response, now_unix()],
                        )?;
                    }
                    WriterMsg::Snapshot(s) => {
                        // Only a scene's latest digest is read (`last_snapshot`, at the
                        // journal's last row, by a restart): older rows go, so the table
                        // does not grow with ticks.
                        tx.execute(
                            "DELETE FROM snapshots WHERE scene_id = ?1",
                            params![s.scene_id],
                        )?;
                        tx.execute(
                            "INSERT INTO snapshots(scene_id, seq, tick, digest) VALUES (?1, ?2, ?3, ?4)",
                            params![s.scene_id, s.seq as i64, s.tick as i64, s.digest],
                        )?;
                    }
                    WriterMsg::State(scene, seq, tick, state) => {
                        tx.execute(
                            "DELETE FROM state_snapshots WHERE scene_id = ?1",
                            params![scene],
                        )?;
                        tx.execute(
                            "INSERT INTO state_snapshots(scene_id, seq, tick, state) VALUES (?1, ?2, ?3, ?4)",
                            params![scene, *seq as i64, *tick as i64, state],
                        )?;
                    }
                    WriterMsg::Flush(_) => {}
                }
            }
            tx.commit()
        })();
        // A flush is the shutdown's: the WAL is folded into the database then, so at rest
        // the data is one file (which the next start checks page by page).
        if result.is_ok() && batch.iter().any(|m| matches!(m, WriterMsg::Flush(_))) {
            let folded = conn.query_row("PRAGMA wal_checkpoint(TRUNCATE)", [], |_| Ok(()));
            if let Err(e) = folded {
                tracing::warn!("WAL checkpoint at shutdown: {e}");
            }
        }
        for m in batch {
            match m {
                WriterMsg::Journal(_, reply) => {
                    let _ = reply.send(result.as_ref().map(|_| ()).map_err(|e| {
                        ServiceError::StoreUnavailable(format!(
                            "the store failed to commit ({e}); nothing was stored"
                        ))
                    }));
                }
                WriterMsg::Flush(reply) => {
                    let _ = reply.send(());
                }
                WriterMsg::Snapshot(..) | WriterMsg::State(..) => {}
            }
        }
        let mut f = failing
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        match result {
            Ok(()) => *f = None,
            Err(e) => {
                tracing::error!("journal commit failed: {e}");
                *f = Some(format!("the last journal commit failed: {e}"));
            }
        }
    }
}

/// Writes `text` to `path` readable by the owner only.
///
/// # Errors
/// [`ServiceError::Internal`].
pub fn write_private(path: &Path, text: &str) -> Result<()> {
    write_private_with(path, text, false)
}

/// [`write_private`] for a file that must not exist yet (the admin token, never
/// overwritten).
///
/// # Errors
/// [`ServiceError::Internal`], also when the file exists.
pub fn write_new_private(path: &Path, text: &str) -> Result<()> {
    write_private_with(path, text, true)
}

fn write_private_with(path: &Path, text: &str, new: bool) -> Result<()> {
    use std::io::Write;
    let mut o = std::fs::OpenOptions::new();
    if new {
        o.write(true).create_new(true);
    } else {
        o.write(true).create(true).truncate(true);
    }
    #[cfg(unix)]
    std::os::unix::fs::OpenOptionsExt::mode(&mut o, 0o600);
    o.open(path)
        .and_then(|mut f| f.write_all(text.as_bytes()))
        .map_err(|e| ServiceError::Internal(format!("cannot write {}: {e}", path.display())))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tick_digests_keep_only_each_scenes_latest_row() {
        let dir = std::env::temp_dir().join(format!("rigstream-store-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let store = Store::open(&dir).unwrap();
        let digest = |scene: &str, seq, tick| Snapshot {
            scene_id: scene.into(),
            seq,
            tick,
            digest: format!("d{seq}:{tick}"),
        };
        // A scene's digests every 60 ticks over two journal rows, and another scene's.
        for tick in (60..=6000).step_by(60) {
            store.snapshot(digest("a", if tick < 3000 { 1 } else { 2 }, tick));
        }
        store.snapshot(digest("b", 0, 60));
        let rt = tokio::runtime::Builder::new_current_thread()
            .build()
            .unwrap();
        rt.block_on(store.flush());
        let rows = |scene: &str| -> i64 {
            store
                .db()
                .query_row(
                    "SELECT COUNT(*) FROM snapshots WHERE scene_id = ?1",
                    params![scene],
                    |r| r.get(0),
                )
                .unwrap()
        };
        assert_eq!(
            (rows("a"), rows("b")),
            (1, 1),
            "the table does not grow with ticks"
        );
        let latest = store.last_snapshot("a", 2).unwrap().unwrap();
        assert_eq!((latest.tick, latest.digest.as_str()), (6000, "d2:6000"));
        assert!(store.last_snapshot("a", 1).unwrap().is_none());
        drop(store);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
