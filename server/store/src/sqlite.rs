//! The SQLite backend: one WAL database, `rigstream.db`, under the data directory (asset
//! bytes are the files the store writes beside it).

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use rusqlite::{Connection, OptionalExtension, params};

use crate::backend::{Backend, Write, WriterConn};
use crate::error::{Result, StoreError};
use crate::now_unix;
use crate::rows::{
    AssetRow, IntegrityCheck, JournalRow, Lease, Marker, PUBLIC_TENANT, SceneRow, Snapshot,
    StoredScene, TicketRow, TokenRow,
};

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
CREATE TABLE IF NOT EXISTS tickets(
  sha256 TEXT PRIMARY KEY, tenant_id TEXT NOT NULL, token_id TEXT NOT NULL,
  scope INTEGER NOT NULL, scene_id TEXT NOT NULL, expires_ms INTEGER NOT NULL);
CREATE INDEX IF NOT EXISTS tickets_tenant ON tickets(tenant_id, expires_ms);
CREATE TABLE IF NOT EXISTS call_windows(
  token_id TEXT NOT NULL, window_s INTEGER NOT NULL, n INTEGER NOT NULL,
  PRIMARY KEY(token_id, window_s));
CREATE TABLE IF NOT EXISTS scene_leases(
  scene_id TEXT PRIMARY KEY, owner TEXT NOT NULL, epoch INTEGER NOT NULL,
  expires_ms INTEGER NOT NULL);
";

fn now_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as i64)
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
fn damaged(path: &Path, what: &str) -> StoreError {
    StoreError::Unavailable(format!(
        "{} is damaged ({what}); restore it from a backup: the server does not start on a \
         damaged store",
        path.display()
    ))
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
    Err(StoreError::Unavailable(format!(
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

/// The SQLite backend.
pub(crate) struct SqliteBackend {
    db: Mutex<Connection>,
    path: PathBuf,
    read_only: bool,
}

impl SqliteBackend {
    /// Opens `data_dir/rigstream.db` (see [`crate::Store::open_checked`]); also says why it
    /// takes no writes, if it does not.
    pub(crate) fn open(
        data_dir: &Path,
        check: IntegrityCheck,
    ) -> Result<(SqliteBackend, Option<String>)> {
        let path = data_dir.join("rigstream.db");
        refuse_lost_database(data_dir, &path)?;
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
        let backend = SqliteBackend {
            db: Mutex::new(db),
            path,
            read_only: read_only.is_some(),
        };
        Ok((backend, read_only))
    }

    fn db(&self) -> std::sync::MutexGuard<'_, Connection> {
        self.db
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }
}

fn collect<T>(rows: impl Iterator<Item = rusqlite::Result<T>>) -> Result<Vec<T>> {
    Ok(rows.collect::<rusqlite::Result<Vec<T>>>()?)
}

fn lease_row(r: &rusqlite::Row<'_>, scene: &str) -> rusqlite::Result<Lease> {
    let expires: i64 = r.get(2)?;
    Ok(Lease {
        scene_id: scene.to_owned(),
        owner: r.get(0)?,
        epoch: r.get::<_, i64>(1)? as u64,
        remaining_ms: (expires - now_ms()).max(0) as u64,
    })
}

impl Backend for SqliteBackend {
    fn is_empty(&self) -> Result<bool> {
        let n: i64 = self
            .db()
            .query_row("SELECT COUNT(*) FROM tenants", [], |r| r.get(0))?;
        Ok(n == 0)
    }

    fn create_tenant(&self, id: &str, name: &str) -> Result<()> {
        self.db().execute(
            "INSERT INTO tenants(id, name, created_unix) VALUES (?1, ?2, ?3)",
            params![id, name, now_unix()],
        )?;
        Ok(())
    }

    fn tenant_exists(&self, id: &str) -> Result<bool> {
        Ok(self
            .db()
            .query_row("SELECT 1 FROM tenants WHERE id = ?1", [id], |_| Ok(()))
            .optional()?
            .is_some())
    }

    fn insert_token(&self, t: &TokenRow) -> Result<()> {
        self.db().execute(
            "INSERT INTO tokens(id, tenant_id, secret_sha256, scope, created_unix) VALUES (?1, ?2, ?3, ?4, ?5)",
            params![t.id, t.tenant_id, t.secret_sha256, t.scope, now_unix()],
        )?;
        Ok(())
    }

    fn tokens(&self) -> Result<Vec<TokenRow>> {
        let db = self.db();
        let mut st = db.prepare("SELECT id, tenant_id, secret_sha256, scope FROM tokens")?;
        collect(st.query_map([], |r| {
            Ok(TokenRow {
                id: r.get(0)?,
                tenant_id: r.get(1)?,
                secret_sha256: r.get(2)?,
                scope: r.get(3)?,
            })
        })?)
    }

    fn token(&self, id: &str) -> Result<Option<TokenRow>> {
        Ok(self
            .db()
            .query_row(
                "SELECT id, tenant_id, secret_sha256, scope FROM tokens WHERE id = ?1",
                [id],
                |r| {
                    Ok(TokenRow {
                        id: r.get(0)?,
                        tenant_id: r.get(1)?,
                        secret_sha256: r.get(2)?,
                        scope: r.get(3)?,
                    })
                },
            )
            .optional()?)
    }

    fn put_ticket(&self, t: &TicketRow, now_ms: i64, cap: u64) -> Result<bool> {
        let mut db = self.db();
        let tx = db.transaction()?;
        tx.execute(
            "DELETE FROM tickets WHERE tenant_id = ?1 AND expires_ms <= ?2",
            params![t.tenant_id, now_ms],
        )?;
        let open: i64 = tx.query_row(
            "SELECT COUNT(*) FROM tickets WHERE tenant_id = ?1",
            [&t.tenant_id],
            |r| r.get(0),
        )?;
        if open as u64 >= cap {
            return Ok(false);
        }
        tx.execute(
            "INSERT INTO tickets(sha256, tenant_id, token_id, scope, scene_id, expires_ms) VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
            params![t.sha256, t.tenant_id, t.token_id, t.scope, t.scene_id, t.expires_ms],
        )?;
        tx.commit()?;
        Ok(true)
    }

    fn take_ticket(&self, sha256: &str) -> Result<Option<TicketRow>> {
        Ok(self
            .db()
            .query_row(
                "DELETE FROM tickets WHERE sha256 = ?1
                 RETURNING sha256, tenant_id, token_id, scope, scene_id, expires_ms",
                [sha256],
                |r| {
                    Ok(TicketRow {
                        sha256: r.get(0)?,
                        tenant_id: r.get(1)?,
                        token_id: r.get(2)?,
                        scope: r.get(3)?,
                        scene_id: r.get(4)?,
                        expires_ms: r.get(5)?,
                    })
                },
            )
            .optional()?)
    }

    fn count_call(&self, token: &str, window_s: i64) -> Result<u64> {
        let db = self.db();
        if window_s % 16 == 0 {
            db.execute(
                "DELETE FROM call_windows WHERE window_s < ?1",
                [window_s - 2],
            )?;
        }
        let n: i64 = db.query_row(
            "INSERT INTO call_windows(token_id, window_s, n) VALUES (?1, ?2, 1)
             ON CONFLICT(token_id, window_s) DO UPDATE SET n = call_windows.n + 1 RETURNING n",
            params![token, window_s],
            |r| r.get(0),
        )?;
        Ok(n as u64)
    }

    fn insert_scene(&self, s: &SceneRow, idempotency_key: Option<&str>) -> Result<Option<String>> {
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

    fn delete_scene(&self, id: &str) -> Result<()> {
        self.db()
            .execute("UPDATE scenes SET deleted = 1 WHERE id = ?1", [id])?;
        Ok(())
    }

    fn live_scenes(&self) -> Result<Vec<StoredScene>> {
        let db = self.db();
        let mut st = db.prepare(
            "SELECT s.id, s.tenant_id, s.name, s.tick_rate_hz, r.text FROM scenes s
             LEFT JOIN scenario_revisions r ON r.scene_id = s.id AND r.revision = 1
             WHERE s.deleted = 0 ORDER BY s.created_unix, s.rowid",
        )?;
        let mut rows = st.query([])?;
        let mut out = Vec::new();
        while let Some(r) = rows.next()? {
            if let Some(scene) = stored_scene(r) {
                out.push(scene);
            }
        }
        Ok(out)
    }

    fn live_scene(&self, id: &str) -> Result<Option<SceneRow>> {
        Ok(self
            .db()
            .query_row(
                "SELECT s.id, s.tenant_id, s.name, s.tick_rate_hz, r.text FROM scenes s
                 JOIN scenario_revisions r ON r.scene_id = s.id AND r.revision = 1
                 WHERE s.deleted = 0 AND s.id = ?1",
                [id],
                |r| {
                    Ok(SceneRow {
                        id: r.get(0)?,
                        tenant_id: r.get(1)?,
                        name: r.get(2)?,
                        tick_rate_hz: r.get(3)?,
                        scenario: r.get(4)?,
                    })
                },
            )
            .optional()?)
    }

    fn add_scenario_revision(&self, scene: &str, text: &str) -> Result<()> {
        self.db().execute(
            "INSERT INTO scenario_revisions(scene_id, revision, text, created_unix)
             SELECT ?1, COALESCE(MAX(revision), 0) + 1, ?2, ?3 FROM scenario_revisions WHERE scene_id = ?1",
            params![scene, text, now_unix()],
        )?;
        Ok(())
    }

    fn record_revision_assets(&self, scene: &str, files: &[(String, String)]) -> Result<()> {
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

    fn revision_assets(&self, scene: &str) -> Result<Vec<(String, String)>> {
        let db = self.db();
        let mut q = db.prepare(
            "SELECT file, hash FROM revision_assets WHERE scene_id = ?1 AND revision =
             (SELECT MAX(revision) FROM scenario_revisions WHERE scene_id = ?1) ORDER BY file",
        )?;
        collect(q.query_map(params![scene], |r| Ok((r.get(0)?, r.get(1)?)))?)
    }

    fn put_asset(&self, row: &AssetRow, _bytes: &[u8]) -> Result<()> {
        self.db().execute(
            "INSERT OR IGNORE INTO assets(tenant_id, hash, name, format, size_bytes, unit_scale, created_unix)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)",
            params![row.tenant_id, row.hash, row.name, row.format, row.size_bytes as i64, row.unit_scale, now_unix()],
        )?;
        Ok(())
    }

    fn asset_bytes(&self, _hash: &str) -> Result<Option<Vec<u8>>> {
        Ok(None)
    }

    fn assets_for(&self, tenant: &str) -> Result<Vec<AssetRow>> {
        let db = self.db();
        let mut st = db.prepare(
            "SELECT tenant_id, hash, name, format, size_bytes, unit_scale FROM assets
             WHERE tenant_id = ?1 OR tenant_id = ?2 ORDER BY (tenant_id = ?1) DESC, created_unix DESC, rowid DESC",
        )?;
        collect(st.query_map(params![tenant, PUBLIC_TENANT], |r| {
            Ok(AssetRow {
                tenant_id: r.get(0)?,
                hash: r.get(1)?,
                name: r.get(2)?,
                format: r.get(3)?,
                size_bytes: r.get::<_, i64>(4)? as u64,
                unit_scale: r.get(5)?,
            })
        })?)
    }

    fn tenant_asset_bytes(&self, tenant: &str) -> Result<u64> {
        let n: i64 = self.db().query_row(
            "SELECT COALESCE(SUM(size_bytes), 0) FROM assets WHERE tenant_id = ?1",
            [tenant],
            |r| r.get(0),
        )?;
        Ok(n as u64)
    }

    fn tenant_live_bytes(&self, tenant: &str) -> Result<u64> {
        let n: i64 = self.db().query_row(
            "SELECT COALESCE(SUM(length(j.body)), 0) FROM journal j JOIN scenes s \
             ON s.id = j.scene_id WHERE s.tenant_id = ?1 AND s.deleted = 0 AND j.kind = 'live'",
            [tenant],
            |r| r.get(0),
        )?;
        Ok(n as u64)
    }

    fn journal(&self, scene: &str) -> Result<Vec<JournalRow>> {
        let db = self.db();
        let mut st = db.prepare(
            "SELECT seq, after_tick, kind, body, idempotency_key, response FROM journal
             WHERE scene_id = ?1 ORDER BY seq",
        )?;
        collect(st.query_map([scene], |r| {
            Ok(JournalRow {
                scene_id: scene.to_owned(),
                seq: r.get::<_, i64>(0)? as u64,
                after_tick: r.get::<_, i64>(1)? as u64,
                kind: r.get(2)?,
                body: r.get(3)?,
                idempotency_key: r.get(4)?,
                response: r.get(5)?,
            })
        })?)
    }

    fn last_snapshot(&self, scene: &str, seq: u64) -> Result<Option<Snapshot>> {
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

    fn last_state_snapshot(&self, scene: &str) -> Result<Option<(u64, u64, Vec<u8>)>> {
        Ok(self
            .db()
            .query_row(
                "SELECT seq, tick, state FROM state_snapshots WHERE scene_id = ?1 ORDER BY seq DESC, tick DESC LIMIT 1",
                [scene],
                |r| Ok((r.get::<_, i64>(0)? as u64, r.get::<_, i64>(1)? as u64, r.get(2)?)),
            )
            .optional()?)
    }

    fn markers(&self, tenant: &str, hash: &str) -> Result<Vec<Marker>> {
        let db = self.db();
        let mut st = db.prepare(
            "SELECT id, t_s, note, author, created_unix FROM take_markers
             WHERE tenant_id = ?1 AND asset_hash = ?2 ORDER BY t_s, id",
        )?;
        collect(st.query_map(params![tenant, hash], |r| {
            Ok(Marker {
                id: r.get(0)?,
                t_s: r.get(1)?,
                note: r.get(2)?,
                author: r.get(3)?,
                created_unix: r.get(4)?,
            })
        })?)
    }

    fn add_marker(&self, tenant: &str, hash: &str, m: &Marker, cap: usize) -> Result<Option<i64>> {
        // Counted and inserted under one hold of the connection.
        let db = self.db();
        let n: i64 = db.query_row(
            "SELECT COUNT(*) FROM take_markers WHERE tenant_id = ?1 AND asset_hash = ?2",
            params![tenant, hash],
            |r| r.get(0),
        )?;
        if n as usize >= cap {
            return Ok(None);
        }
        db.execute(
            "INSERT INTO take_markers(tenant_id, asset_hash, t_s, note, author, created_unix) VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
            params![tenant, hash, m.t_s, m.note, m.author, m.created_unix],
        )?;
        Ok(Some(db.last_insert_rowid()))
    }

    fn delete_marker(&self, tenant: &str, hash: &str, id: i64) -> Result<bool> {
        let n = self.db().execute(
            "DELETE FROM take_markers WHERE tenant_id = ?1 AND asset_hash = ?2 AND id = ?3",
            params![tenant, hash, id],
        )?;
        Ok(n > 0)
    }

    fn acquire_lease(&self, scene: &str, owner: &str, ttl_ms: u64) -> Result<Option<Lease>> {
        let now = now_ms();
        let epoch: Option<i64> = self
            .db()
            .query_row(
                "INSERT INTO scene_leases(scene_id, owner, epoch, expires_ms) VALUES (?1, ?2, 1, ?3)
                 ON CONFLICT(scene_id) DO UPDATE SET owner = excluded.owner,
                   epoch = scene_leases.epoch + 1, expires_ms = excluded.expires_ms
                 WHERE scene_leases.expires_ms <= ?4
                 RETURNING epoch",
                params![scene, owner, now + ttl_ms as i64, now],
                |r| r.get(0),
            )
            .optional()?;
        Ok(epoch.map(|e| Lease {
            scene_id: scene.to_owned(),
            owner: owner.to_owned(),
            epoch: e as u64,
            remaining_ms: ttl_ms,
        }))
    }

    fn renew_lease(&self, lease: &Lease, ttl_ms: u64) -> Result<bool> {
        let n = self.db().execute(
            "UPDATE scene_leases SET expires_ms = ?4
             WHERE scene_id = ?1 AND owner = ?2 AND epoch = ?3",
            params![
                lease.scene_id,
                lease.owner,
                lease.epoch as i64,
                now_ms() + ttl_ms as i64
            ],
        )?;
        Ok(n == 1)
    }

    fn release_lease(&self, lease: &Lease) -> Result<()> {
        self.db().execute(
            "UPDATE scene_leases SET expires_ms = 0
             WHERE scene_id = ?1 AND owner = ?2 AND epoch = ?3",
            params![lease.scene_id, lease.owner, lease.epoch as i64],
        )?;
        Ok(())
    }

    fn lease(&self, scene: &str) -> Result<Option<Lease>> {
        Ok(self
            .db()
            .query_row(
                "SELECT owner, epoch, expires_ms FROM scene_leases WHERE scene_id = ?1",
                [scene],
                |r| lease_row(r, scene),
            )
            .optional()?)
    }

    fn writer(&self) -> Result<Box<dyn WriterConn>> {
        Ok(Box::new(SqliteWriter {
            conn: open_connection(&self.path, self.read_only)?,
        }))
    }
}

/// A scene row as the start reads it (see [`crate::Store::live_scenes`]).
fn stored_scene(r: &rusqlite::Row<'_>) -> Option<StoredScene> {
    let (id, tenant_id) = match (r.get::<_, String>(0), r.get::<_, String>(1)) {
        (Ok(id), Ok(tenant)) => (id, tenant),
        (id, tenant) => {
            tracing::error!(
                ?id,
                ?tenant,
                "a scene row without a readable id or tenant is left out"
            );
            return None;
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
    Some(StoredScene {
        row: SceneRow {
            id,
            tenant_id,
            name,
            tick_rate_hz,
            scenario,
        },
        damage,
    })
}

/// The writer thread's own connection.
struct SqliteWriter {
    conn: Connection,
}

/// The lease check of a fenced write: the scene's lease still has `epoch`.
const FENCE_SQL: &str = "SELECT 1 FROM scene_leases WHERE scene_id = ?1 AND epoch = ?2";

impl WriterConn for SqliteWriter {
    fn commit(&mut self, batch: &[(&Write, Option<u64>)]) -> Result<Vec<bool>> {
        let tx = self.conn.transaction()?;
        let mut written = Vec::with_capacity(batch.len());
        for (w, fence) in batch {
            if let Some(epoch) = fence {
                let held = tx
                    .query_row(FENCE_SQL, params![w.scene(), *epoch as i64], |_| Ok(()))
                    .optional()?
                    .is_some();
                if !held {
                    written.push(false);
                    continue;
                }
            }
            write_one(&tx, w)?;
            written.push(true);
        }
        tx.commit()?;
        Ok(written)
    }

    fn after_flush(&mut self) {
        // A flush is the shutdown's: the WAL is folded into the database then, so at rest
        // the data is one file (which the next start checks page by page).
        let folded = self
            .conn
            .query_row("PRAGMA wal_checkpoint(TRUNCATE)", [], |_| Ok(()));
        if let Err(e) = folded {
            tracing::warn!("WAL checkpoint at shutdown: {e}");
        }
    }
}

fn write_one(tx: &rusqlite::Transaction<'_>, w: &Write) -> rusqlite::Result<()> {
    match w {
        Write::Journal(r) => {
            tx.execute(
                "INSERT INTO journal(scene_id, seq, after_tick, kind, body, idempotency_key, response, created_unix)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8)",
                params![r.scene_id, r.seq as i64, r.after_tick as i64, r.kind, r.body, r.idempotency_key, r.response, now_unix()],
            )?;
        }
        Write::Digest(s) => {
            // Only a scene's latest digest is read (`last_snapshot`, at the journal's last
            // row, by a restart): older rows go, so the table does not grow with ticks.
            tx.execute(
                "DELETE FROM snapshots WHERE scene_id = ?1",
                params![s.scene_id],
            )?;
            tx.execute(
                "INSERT INTO snapshots(scene_id, seq, tick, digest) VALUES (?1, ?2, ?3, ?4)",
                params![s.scene_id, s.seq as i64, s.tick as i64, s.digest],
            )?;
        }
        Write::State {
            scene,
            seq,
            tick,
            state,
        } => {
            tx.execute(
                "DELETE FROM state_snapshots WHERE scene_id = ?1",
                params![scene],
            )?;
            tx.execute(
                "INSERT INTO state_snapshots(scene_id, seq, tick, state) VALUES (?1, ?2, ?3, ?4)",
                params![scene, *seq as i64, *tick as i64, state],
            )?;
        }
    }
    Ok(())
}
