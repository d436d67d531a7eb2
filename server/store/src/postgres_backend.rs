//! The PostgreSQL backend: one database that every sim of a cluster shares. Asset bytes are
//! rows too (cached in files by the store). Leases are rows whose epoch fences writes: a
//! fenced write first takes the lease row `FOR SHARE` at its epoch, so a takeover (an
//! `UPDATE` of that row) waits for the write's commit and the new owner reads the journal
//! with it, or the write sees the new epoch and is refused.
//!
//! `postgres::Client` drives its own runtime and must not be called on an async worker, so
//! the reads and direct writes run on one thread of their own ([`PgBackend::call`]) and the
//! writer thread holds a second connection.

use std::sync::Mutex;
use std::sync::mpsc;
use std::time::Duration;

use postgres::{Client, NoTls};

use crate::backend::{Backend, Write, WriterConn};
use crate::error::{Result, StoreError};
use crate::now_unix;
use crate::rows::{
    AssetRow, JournalRow, Lease, Marker, PUBLIC_TENANT, SceneRow, Snapshot, StoredScene, TicketRow,
    TokenRow,
};

/// Serialises schema creation among sims starting together (`CREATE TABLE IF NOT EXISTS`
/// races in PostgreSQL).
const SCHEMA_LOCK: i64 = 0x7269_6773_7472_6561; // "rigstrea"

/// The advisory lock class that serialises one tenant's ticket issuing (its cap counts
/// every process's open tickets of the tenant).
const TICKET_LOCK_CLASS: i32 = 0x7274_6b74; // "rtkt"

const SCHEMA: &str = "
CREATE TABLE IF NOT EXISTS tenants(
  id TEXT PRIMARY KEY, name TEXT NOT NULL, created_unix BIGINT NOT NULL);
CREATE TABLE IF NOT EXISTS tokens(
  id TEXT PRIMARY KEY, tenant_id TEXT NOT NULL REFERENCES tenants(id),
  secret_sha256 TEXT NOT NULL, scope SMALLINT NOT NULL, created_unix BIGINT NOT NULL);
CREATE TABLE IF NOT EXISTS scenes(
  id TEXT PRIMARY KEY, tenant_id TEXT NOT NULL REFERENCES tenants(id), name TEXT NOT NULL,
  tick_rate_hz BIGINT NOT NULL, deleted BOOLEAN NOT NULL DEFAULT false,
  idempotency_key TEXT, created_unix BIGINT NOT NULL, ord BIGSERIAL);
CREATE UNIQUE INDEX IF NOT EXISTS scenes_idem ON scenes(tenant_id, idempotency_key)
  WHERE idempotency_key IS NOT NULL;
CREATE TABLE IF NOT EXISTS scenario_revisions(
  scene_id TEXT NOT NULL REFERENCES scenes(id), revision BIGINT NOT NULL, text TEXT NOT NULL,
  created_unix BIGINT NOT NULL, PRIMARY KEY(scene_id, revision));
CREATE TABLE IF NOT EXISTS revision_assets(
  scene_id TEXT NOT NULL, revision BIGINT NOT NULL, file TEXT NOT NULL, hash TEXT NOT NULL,
  PRIMARY KEY(scene_id, revision, file));
CREATE TABLE IF NOT EXISTS assets(
  tenant_id TEXT NOT NULL, hash TEXT NOT NULL, name TEXT NOT NULL, format TEXT NOT NULL,
  size_bytes BIGINT NOT NULL, unit_scale REAL NOT NULL, created_unix BIGINT NOT NULL,
  ord BIGSERIAL, PRIMARY KEY(tenant_id, hash));
CREATE TABLE IF NOT EXISTS asset_bytes(hash TEXT PRIMARY KEY, bytes BYTEA NOT NULL);
CREATE TABLE IF NOT EXISTS journal(
  scene_id TEXT NOT NULL, seq BIGINT NOT NULL, after_tick BIGINT NOT NULL,
  kind TEXT NOT NULL, body BYTEA NOT NULL, idempotency_key TEXT, response BYTEA NOT NULL,
  created_unix BIGINT NOT NULL, PRIMARY KEY(scene_id, seq));
CREATE TABLE IF NOT EXISTS state_snapshots(
  scene_id TEXT NOT NULL, seq BIGINT NOT NULL, tick BIGINT NOT NULL, state BYTEA NOT NULL,
  PRIMARY KEY(scene_id, seq, tick));
CREATE TABLE IF NOT EXISTS snapshots(
  scene_id TEXT NOT NULL, seq BIGINT NOT NULL, tick BIGINT NOT NULL, digest TEXT NOT NULL,
  PRIMARY KEY(scene_id, seq, tick));
CREATE TABLE IF NOT EXISTS take_markers(
  id BIGSERIAL PRIMARY KEY, tenant_id TEXT NOT NULL, asset_hash TEXT NOT NULL,
  t_s DOUBLE PRECISION NOT NULL, note TEXT NOT NULL, author TEXT NOT NULL,
  created_unix BIGINT NOT NULL);
CREATE INDEX IF NOT EXISTS take_markers_take ON take_markers(tenant_id, asset_hash);
CREATE TABLE IF NOT EXISTS tickets(
  sha256 TEXT PRIMARY KEY, tenant_id TEXT NOT NULL, token_id TEXT NOT NULL,
  scope SMALLINT NOT NULL, scene_id TEXT NOT NULL, expires_ms BIGINT NOT NULL);
CREATE INDEX IF NOT EXISTS tickets_tenant ON tickets(tenant_id, expires_ms);
CREATE TABLE IF NOT EXISTS call_windows(
  token_id TEXT NOT NULL, window_s BIGINT NOT NULL, n BIGINT NOT NULL,
  PRIMARY KEY(token_id, window_s));
CREATE TABLE IF NOT EXISTS scene_leases(
  scene_id TEXT PRIMARY KEY, owner TEXT NOT NULL, epoch BIGINT NOT NULL,
  expires_ms BIGINT NOT NULL);
";

/// The database's clock in milliseconds: every sim's lease times are read on one clock.
const NOW_MS: &str = "(extract(epoch FROM clock_timestamp()) * 1000)::bigint";

type Job = Box<dyn FnOnce(&mut Client) + Send>;

/// How long one call may wait for its answer: a database that stopped answering (a silent
/// partition) is an error after this, never a hang.
const CALL_TIMEOUT: Duration = Duration::from_secs(10);

fn open(url: &str) -> Result<Client> {
    let unreachable = |e: &dyn std::fmt::Display| {
        StoreError::Unavailable(format!(
            "cannot reach PostgreSQL at the configured store URL ({e}); start it or fix the URL"
        ))
    };
    let mut config: postgres::Config = url.parse().map_err(|e| unreachable(&e))?;
    // A peer that vanished without closing is noticed by the keepalives and the TCP user
    // timeout; a query that hangs past the statement timeout is cancelled by the server.
    if config.get_connect_timeout().is_none() {
        config.connect_timeout(Duration::from_secs(5));
    }
    config
        .keepalives(true)
        .keepalives_idle(Duration::from_secs(5))
        .tcp_user_timeout(Duration::from_secs(10))
        .options("-c statement_timeout=10000");
    config.connect(NoTls).map_err(|e| unreachable(&e))
}

/// A connection on a thread of its own, opened again after the server closed it.
struct Conn {
    jobs: Mutex<mpsc::Sender<Job>>,
}

impl Conn {
    fn start(name: &str, url: &str, client: Option<Client>) -> Result<Conn> {
        let (send, recv) = mpsc::channel::<Job>();
        let url = url.to_owned();
        std::thread::Builder::new()
            .name(name.into())
            .spawn(move || {
                let mut client = client;
                while let Ok(job) = recv.recv() {
                    if client.as_ref().is_none_or(Client::is_closed) {
                        client = open(&url).ok();
                    }
                    match client.as_mut() {
                        Some(c) => job(c),
                        None => drop(job),
                    }
                }
            })
            .map_err(|e| StoreError::Io(format!("store thread: {e}")))?;
        Ok(Conn {
            jobs: Mutex::new(send),
        })
    }

    /// Runs `f` on the connection's thread and waits (at most [`CALL_TIMEOUT`]).
    fn call<T: Send + 'static>(
        &self,
        f: impl FnOnce(&mut Client) -> Result<T> + Send + 'static,
    ) -> Result<T> {
        let (tx, rx) = mpsc::sync_channel(1);
        let job: Job = Box::new(move |c| {
            let _ = tx.send(f(c));
        });
        self.jobs
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .send(job)
            .map_err(|_| StoreError::Unavailable("the store's connection thread stopped".into()))?;
        match rx.recv_timeout(CALL_TIMEOUT) {
            Ok(r) => r,
            Err(mpsc::RecvTimeoutError::Timeout) => Err(StoreError::Unavailable(format!(
                "PostgreSQL did not answer within {} s; nothing is known to be stored",
                CALL_TIMEOUT.as_secs()
            ))),
            Err(mpsc::RecvTimeoutError::Disconnected) => Err(StoreError::Unavailable(
                "PostgreSQL cannot be reached; nothing was stored".into(),
            )),
        }
    }
}

/// The PostgreSQL backend: one connection for reads and direct writes, one for leases (so a
/// long read never delays a renewal), one for counting clients' calls (so a flood of calls
/// delays neither), and the writer's.
pub(crate) struct PgBackend {
    url: String,
    main: Conn,
    leases: Conn,
    calls: Conn,
}

impl PgBackend {
    /// Connects, creates the schema if missing, and starts the connection's thread.
    pub(crate) fn connect(url: &str) -> Result<PgBackend> {
        let mut client = open(url)?;
        let mut tx = client.transaction()?;
        tx.execute("SELECT pg_advisory_xact_lock($1)", &[&SCHEMA_LOCK])?;
        tx.batch_execute(SCHEMA)?;
        tx.commit()?;
        Ok(PgBackend {
            url: url.to_owned(),
            main: Conn::start("rigstream-store", url, Some(client))?,
            leases: Conn::start("rigstream-leases", url, None)?,
            calls: Conn::start("rigstream-calls", url, None)?,
        })
    }

    fn call<T: Send + 'static>(
        &self,
        f: impl FnOnce(&mut Client) -> Result<T> + Send + 'static,
    ) -> Result<T> {
        self.main.call(f)
    }

    fn lease_call<T: Send + 'static>(
        &self,
        f: impl FnOnce(&mut Client) -> Result<T> + Send + 'static,
    ) -> Result<T> {
        self.leases.call(f)
    }
}

fn lease_from(row: &postgres::Row, scene: &str) -> Lease {
    Lease {
        scene_id: scene.to_owned(),
        owner: row.get(0),
        epoch: row.get::<_, i64>(1) as u64,
        remaining_ms: row.get::<_, i64>(2).max(0) as u64,
    }
}

fn asset_from(r: &postgres::Row) -> AssetRow {
    AssetRow {
        tenant_id: r.get(0),
        hash: r.get(1),
        name: r.get(2),
        format: r.get(3),
        size_bytes: r.get::<_, i64>(4) as u64,
        unit_scale: r.get(5),
    }
}

impl Backend for PgBackend {
    fn is_empty(&self) -> Result<bool> {
        self.call(|c| {
            let n: i64 = c.query_one("SELECT COUNT(*) FROM tenants", &[])?.get(0);
            Ok(n == 0)
        })
    }

    fn create_tenant(&self, id: &str, name: &str) -> Result<()> {
        let (id, name) = (id.to_owned(), name.to_owned());
        self.call(move |c| {
            c.execute(
                "INSERT INTO tenants(id, name, created_unix) VALUES ($1, $2, $3)",
                &[&id, &name, &now_unix()],
            )?;
            Ok(())
        })
    }

    fn tenant_exists(&self, id: &str) -> Result<bool> {
        let id = id.to_owned();
        self.call(move |c| {
            Ok(c.query_opt("SELECT 1 FROM tenants WHERE id = $1", &[&id])?
                .is_some())
        })
    }

    fn insert_token(&self, t: &TokenRow) -> Result<()> {
        let t = t.clone();
        self.call(move |c| {
            c.execute(
                "INSERT INTO tokens(id, tenant_id, secret_sha256, scope, created_unix) VALUES ($1, $2, $3, $4, $5)",
                &[&t.id, &t.tenant_id, &t.secret_sha256, &i16::from(t.scope), &now_unix()],
            )?;
            Ok(())
        })
    }

    fn tokens(&self) -> Result<Vec<TokenRow>> {
        self.call(|c| {
            Ok(c.query(
                "SELECT id, tenant_id, secret_sha256, scope FROM tokens",
                &[],
            )?
            .iter()
            .map(|r| TokenRow {
                id: r.get(0),
                tenant_id: r.get(1),
                secret_sha256: r.get(2),
                scope: r.get::<_, i16>(3).clamp(0, 255) as u8,
            })
            .collect())
        })
    }

    fn token(&self, id: &str) -> Result<Option<TokenRow>> {
        let id = id.to_owned();
        self.call(move |c| {
            Ok(c.query_opt(
                "SELECT id, tenant_id, secret_sha256, scope FROM tokens WHERE id = $1",
                &[&id],
            )?
            .map(|r| TokenRow {
                id: r.get(0),
                tenant_id: r.get(1),
                secret_sha256: r.get(2),
                scope: r.get::<_, i16>(3).clamp(0, 255) as u8,
            }))
        })
    }

    fn put_ticket(&self, t: &TicketRow, now_ms: i64, cap: u64) -> Result<bool> {
        let t = t.clone();
        self.call(move |c| {
            let mut tx = c.transaction()?;
            // One issuer per tenant at a time past this point: the cap holds across processes.
            tx.execute(
                "SELECT pg_advisory_xact_lock($1, hashtext($2))",
                &[&TICKET_LOCK_CLASS, &t.tenant_id],
            )?;
            tx.execute(
                "DELETE FROM tickets WHERE tenant_id = $1 AND expires_ms <= $2",
                &[&t.tenant_id, &now_ms],
            )?;
            let open: i64 = tx
                .query_one("SELECT COUNT(*) FROM tickets WHERE tenant_id = $1", &[&t.tenant_id])?
                .get(0);
            if open as u64 >= cap {
                return Ok(false);
            }
            tx.execute(
                "INSERT INTO tickets(sha256, tenant_id, token_id, scope, scene_id, expires_ms) VALUES ($1, $2, $3, $4, $5, $6)",
                &[&t.sha256, &t.tenant_id, &t.token_id, &i16::from(t.scope), &t.scene_id, &t.expires_ms],
            )?;
            tx.commit()?;
            Ok(true)
        })
    }

    fn take_ticket(&self, sha256: &str) -> Result<Option<TicketRow>> {
        let sha256 = sha256.to_owned();
        self.call(move |c| {
            Ok(c.query_opt(
                "DELETE FROM tickets WHERE sha256 = $1
                 RETURNING sha256, tenant_id, token_id, scope, scene_id, expires_ms",
                &[&sha256],
            )?
            .map(|r| TicketRow {
                sha256: r.get(0),
                tenant_id: r.get(1),
                token_id: r.get(2),
                scope: r.get::<_, i16>(3).clamp(0, 255) as u8,
                scene_id: r.get(4),
                expires_ms: r.get(5),
            }))
        })
    }

    fn count_call(&self, token: &str, window_s: i64) -> Result<u64> {
        let token = token.to_owned();
        self.calls.call(move |c| {
            if window_s % 16 == 0 {
                c.execute(
                    "DELETE FROM call_windows WHERE window_s < $1",
                    &[&(window_s - 2)],
                )?;
            }
            let n: i64 = c
                .query_one(
                    "INSERT INTO call_windows(token_id, window_s, n) VALUES ($1, $2, 1)
                     ON CONFLICT (token_id, window_s) DO UPDATE SET n = call_windows.n + 1
                     RETURNING n",
                    &[&token, &window_s],
                )?
                .get(0);
            Ok(n as u64)
        })
    }

    fn insert_scene(&self, s: &SceneRow, idempotency_key: Option<&str>) -> Result<Option<String>> {
        let (s, key) = (s.clone(), idempotency_key.map(str::to_owned));
        self.call(move |c| {
            let mut tx = c.transaction()?;
            if let Some(k) = &key {
                // Two creations with one key wait for each other here.
                tx.execute(
                    "SELECT pg_advisory_xact_lock(hashtext($1 || ':' || $2))",
                    &[&s.tenant_id, k],
                )?;
                let existing = tx.query_opt(
                    "SELECT id FROM scenes WHERE tenant_id = $1 AND idempotency_key = $2",
                    &[&s.tenant_id, k],
                )?;
                if let Some(r) = existing {
                    return Ok(Some(r.get(0)));
                }
            }
            tx.execute(
                "INSERT INTO scenes(id, tenant_id, name, tick_rate_hz, idempotency_key, created_unix) VALUES ($1, $2, $3, $4, $5, $6)",
                &[&s.id, &s.tenant_id, &s.name, &i64::from(s.tick_rate_hz), &key, &now_unix()],
            )?;
            tx.execute(
                "INSERT INTO scenario_revisions(scene_id, revision, text, created_unix) VALUES ($1, 1, $2, $3)",
                &[&s.id, &s.scenario, &now_unix()],
            )?;
            tx.commit()?;
            Ok(None)
        })
    }

    fn delete_scene(&self, id: &str) -> Result<()> {
        let id = id.to_owned();
        self.call(move |c| {
            c.execute("UPDATE scenes SET deleted = true WHERE id = $1", &[&id])?;
            Ok(())
        })
    }

    fn live_scenes(&self) -> Result<Vec<StoredScene>> {
        self.call(|c| {
            let rows = c.query(
                "SELECT s.id, s.tenant_id, s.name, s.tick_rate_hz, r.text FROM scenes s
                 LEFT JOIN scenario_revisions r ON r.scene_id = s.id AND r.revision = 1
                 WHERE NOT s.deleted ORDER BY s.created_unix, s.ord",
                &[],
            )?;
            Ok(rows
                .iter()
                .map(|r| {
                    let scenario: Option<String> = r.get(4);
                    let tick_rate: i64 = r.get(3);
                    let mut damage = scenario
                        .is_none()
                        .then(|| "its first scenario revision is missing".to_owned());
                    let tick_rate_hz = u32::try_from(tick_rate).unwrap_or_else(|_| {
                        damage.get_or_insert_with(|| {
                            format!("its stored tick rate {tick_rate} is out of range")
                        });
                        0
                    });
                    StoredScene {
                        row: SceneRow {
                            id: r.get(0),
                            tenant_id: r.get(1),
                            name: r.get(2),
                            tick_rate_hz,
                            scenario: scenario.unwrap_or_default(),
                        },
                        damage,
                    }
                })
                .collect())
        })
    }

    fn live_scene(&self, id: &str) -> Result<Option<SceneRow>> {
        let id = id.to_owned();
        self.call(move |c| {
            let row = c.query_opt(
                "SELECT s.id, s.tenant_id, s.name, s.tick_rate_hz, r.text FROM scenes s
                 JOIN scenario_revisions r ON r.scene_id = s.id AND r.revision = 1
                 WHERE NOT s.deleted AND s.id = $1",
                &[&id],
            )?;
            Ok(row.and_then(|r| {
                Some(SceneRow {
                    id: r.get(0),
                    tenant_id: r.get(1),
                    name: r.get(2),
                    tick_rate_hz: u32::try_from(r.get::<_, i64>(3)).ok()?,
                    scenario: r.get(4),
                })
            }))
        })
    }

    fn add_scenario_revision(&self, scene: &str, text: &str) -> Result<()> {
        let (scene, text) = (scene.to_owned(), text.to_owned());
        self.call(move |c| {
            c.execute(
                "INSERT INTO scenario_revisions(scene_id, revision, text, created_unix)
                 SELECT $1, COALESCE(MAX(revision), 0) + 1, $2, $3 FROM scenario_revisions WHERE scene_id = $1",
                &[&scene, &text, &now_unix()],
            )?;
            Ok(())
        })
    }

    fn record_revision_assets(&self, scene: &str, files: &[(String, String)]) -> Result<()> {
        let (scene, files) = (scene.to_owned(), files.to_vec());
        self.call(move |c| {
            let mut tx = c.transaction()?;
            for (file, hash) in &files {
                tx.execute(
                    "INSERT INTO revision_assets(scene_id, revision, file, hash)
                     SELECT $1, MAX(revision), $2, $3 FROM scenario_revisions WHERE scene_id = $1
                     ON CONFLICT DO NOTHING",
                    &[&scene, file, hash],
                )?;
            }
            tx.commit()?;
            Ok(())
        })
    }

    fn revision_assets(&self, scene: &str) -> Result<Vec<(String, String)>> {
        let scene = scene.to_owned();
        self.call(move |c| {
            Ok(c.query(
                "SELECT file, hash FROM revision_assets WHERE scene_id = $1 AND revision =
                 (SELECT MAX(revision) FROM scenario_revisions WHERE scene_id = $1) ORDER BY file",
                &[&scene],
            )?
            .iter()
            .map(|r| (r.get(0), r.get(1)))
            .collect())
        })
    }

    fn put_asset(&self, row: &AssetRow, bytes: &[u8]) -> Result<()> {
        let (row, bytes) = (row.clone(), bytes.to_vec());
        self.call(move |c| {
            let mut tx = c.transaction()?;
            tx.execute(
                "INSERT INTO asset_bytes(hash, bytes) VALUES ($1, $2) ON CONFLICT DO NOTHING",
                &[&row.hash, &bytes],
            )?;
            tx.execute(
                "INSERT INTO assets(tenant_id, hash, name, format, size_bytes, unit_scale, created_unix)
                 VALUES ($1, $2, $3, $4, $5, $6, $7) ON CONFLICT DO NOTHING",
                &[&row.tenant_id, &row.hash, &row.name, &row.format, &(row.size_bytes as i64), &row.unit_scale, &now_unix()],
            )?;
            tx.commit()?;
            Ok(())
        })
    }

    fn asset_bytes(&self, hash: &str) -> Result<Option<Vec<u8>>> {
        let hash = hash.to_owned();
        self.call(move |c| {
            Ok(
                c.query_opt("SELECT bytes FROM asset_bytes WHERE hash = $1", &[&hash])?
                    .map(|r| r.get(0)),
            )
        })
    }

    fn assets_for(&self, tenant: &str) -> Result<Vec<AssetRow>> {
        let tenant = tenant.to_owned();
        self.call(move |c| {
            Ok(c.query(
                "SELECT tenant_id, hash, name, format, size_bytes, unit_scale FROM assets
                 WHERE tenant_id = $1 OR tenant_id = $2
                 ORDER BY (tenant_id = $1) DESC, created_unix DESC, ord DESC",
                &[&tenant, &PUBLIC_TENANT],
            )?
            .iter()
            .map(asset_from)
            .collect())
        })
    }

    fn tenant_asset_bytes(&self, tenant: &str) -> Result<u64> {
        let tenant = tenant.to_owned();
        self.call(move |c| {
            let n: i64 = c
                .query_one(
                    "SELECT COALESCE(SUM(size_bytes), 0)::bigint FROM assets WHERE tenant_id = $1",
                    &[&tenant],
                )?
                .get(0);
            Ok(n as u64)
        })
    }

    fn tenant_live_bytes(&self, tenant: &str) -> Result<u64> {
        let tenant = tenant.to_owned();
        self.call(move |c| {
            let n: i64 = c
                .query_one(
                    "SELECT COALESCE(SUM(octet_length(j.body)), 0)::bigint FROM journal j JOIN scenes s
                     ON s.id = j.scene_id WHERE s.tenant_id = $1 AND NOT s.deleted AND j.kind = 'live'",
                    &[&tenant],
                )?
                .get(0);
            Ok(n as u64)
        })
    }

    fn journal(&self, scene: &str) -> Result<Vec<JournalRow>> {
        let scene = scene.to_owned();
        self.call(move |c| {
            Ok(c.query(
                "SELECT seq, after_tick, kind, body, idempotency_key, response FROM journal
                 WHERE scene_id = $1 ORDER BY seq",
                &[&scene],
            )?
            .iter()
            .map(|r| JournalRow {
                scene_id: scene.clone(),
                seq: r.get::<_, i64>(0) as u64,
                after_tick: r.get::<_, i64>(1) as u64,
                kind: r.get(2),
                body: r.get(3),
                idempotency_key: r.get(4),
                response: r.get(5),
            })
            .collect())
        })
    }

    fn last_snapshot(&self, scene: &str, seq: u64) -> Result<Option<Snapshot>> {
        let scene = scene.to_owned();
        self.call(move |c| {
            Ok(c.query_opt(
                "SELECT tick, digest FROM snapshots WHERE scene_id = $1 AND seq = $2 ORDER BY tick DESC LIMIT 1",
                &[&scene, &(seq as i64)],
            )?
            .map(|r| Snapshot {
                scene_id: scene.clone(),
                seq,
                tick: r.get::<_, i64>(0) as u64,
                digest: r.get(1),
            }))
        })
    }

    fn last_state_snapshot(&self, scene: &str) -> Result<Option<(u64, u64, Vec<u8>)>> {
        let scene = scene.to_owned();
        self.call(move |c| {
            Ok(c.query_opt(
                "SELECT seq, tick, state FROM state_snapshots WHERE scene_id = $1 ORDER BY seq DESC, tick DESC LIMIT 1",
                &[&scene],
            )?
            .map(|r| (r.get::<_, i64>(0) as u64, r.get::<_, i64>(1) as u64, r.get(2))))
        })
    }

    fn markers(&self, tenant: &str, hash: &str) -> Result<Vec<Marker>> {
        let (tenant, hash) = (tenant.to_owned(), hash.to_owned());
        self.call(move |c| {
            Ok(c.query(
                "SELECT id, t_s, note, author, created_unix FROM take_markers
                 WHERE tenant_id = $1 AND asset_hash = $2 ORDER BY t_s, id",
                &[&tenant, &hash],
            )?
            .iter()
            .map(|r| Marker {
                id: r.get(0),
                t_s: r.get(1),
                note: r.get(2),
                author: r.get(3),
                created_unix: r.get(4),
            })
            .collect())
        })
    }

    fn add_marker(&self, tenant: &str, hash: &str, m: &Marker, cap: usize) -> Result<Option<i64>> {
        let (tenant, hash, m) = (tenant.to_owned(), hash.to_owned(), m.clone());
        self.call(move |c| {
            let mut tx = c.transaction()?;
            // Counted and inserted under a lock of the take: adds on two sims cannot pass
            // the cap together.
            tx.execute(
                "SELECT pg_advisory_xact_lock(hashtext($1 || ':' || $2))",
                &[&tenant, &hash],
            )?;
            let n: i64 = tx
                .query_one(
                    "SELECT COUNT(*) FROM take_markers WHERE tenant_id = $1 AND asset_hash = $2",
                    &[&tenant, &hash],
                )?
                .get(0);
            if n as usize >= cap {
                return Ok(None);
            }
            let id: i64 = tx
                .query_one(
                    "INSERT INTO take_markers(tenant_id, asset_hash, t_s, note, author, created_unix)
                     VALUES ($1, $2, $3, $4, $5, $6) RETURNING id",
                    &[&tenant, &hash, &m.t_s, &m.note, &m.author, &m.created_unix],
                )?
                .get(0);
            tx.commit()?;
            Ok(Some(id))
        })
    }

    fn delete_marker(&self, tenant: &str, hash: &str, id: i64) -> Result<bool> {
        let (tenant, hash) = (tenant.to_owned(), hash.to_owned());
        self.call(move |c| {
            let n = c.execute(
                "DELETE FROM take_markers WHERE tenant_id = $1 AND asset_hash = $2 AND id = $3",
                &[&tenant, &hash, &id],
            )?;
            Ok(n > 0)
        })
    }

    fn acquire_lease(&self, scene: &str, owner: &str, ttl_ms: u64) -> Result<Option<Lease>> {
        let (scene, owner) = (scene.to_owned(), owner.to_owned());
        self.lease_call(move |c| {
            let sql = format!(
                "INSERT INTO scene_leases(scene_id, owner, epoch, expires_ms)
                 VALUES ($1, $2, 1, {NOW_MS} + $3)
                 ON CONFLICT (scene_id) DO UPDATE SET owner = EXCLUDED.owner,
                   epoch = scene_leases.epoch + 1, expires_ms = EXCLUDED.expires_ms
                 WHERE scene_leases.expires_ms <= {NOW_MS}
                 RETURNING epoch"
            );
            Ok(c.query_opt(&sql, &[&scene, &owner, &(ttl_ms as i64)])?
                .map(|r| Lease {
                    scene_id: scene.clone(),
                    owner: owner.clone(),
                    epoch: r.get::<_, i64>(0) as u64,
                    remaining_ms: ttl_ms,
                }))
        })
    }

    fn renew_lease(&self, lease: &Lease, ttl_ms: u64) -> Result<bool> {
        let l = lease.clone();
        self.lease_call(move |c| {
            let sql = format!(
                "UPDATE scene_leases SET expires_ms = {NOW_MS} + $4
                 WHERE scene_id = $1 AND owner = $2 AND epoch = $3"
            );
            let n = c.execute(
                &sql,
                &[&l.scene_id, &l.owner, &(l.epoch as i64), &(ttl_ms as i64)],
            )?;
            Ok(n == 1)
        })
    }

    fn release_lease(&self, lease: &Lease) -> Result<()> {
        let l = lease.clone();
        self.lease_call(move |c| {
            c.execute(
                "UPDATE scene_leases SET expires_ms = 0 WHERE scene_id = $1 AND owner = $2 AND epoch = $3",
                &[&l.scene_id, &l.owner, &(l.epoch as i64)],
            )?;
            Ok(())
        })
    }

    fn lease(&self, scene: &str) -> Result<Option<Lease>> {
        let scene = scene.to_owned();
        self.lease_call(move |c| {
            let sql = format!(
                "SELECT owner, epoch, expires_ms - {NOW_MS} FROM scene_leases WHERE scene_id = $1"
            );
            Ok(c.query_opt(&sql, &[&scene])?
                .map(|r| lease_from(&r, &scene)))
        })
    }

    fn writer(&self) -> Result<Box<dyn WriterConn>> {
        Ok(Box::new(PgWriter {
            url: self.url.clone(),
            client: None,
        }))
    }
}

/// The writer thread's connection, opened on first use and again after it closed.
struct PgWriter {
    url: String,
    client: Option<Client>,
}

impl WriterConn for PgWriter {
    fn commit(&mut self, batch: &[(&Write, Option<u64>)]) -> Result<Vec<bool>> {
        if self.client.as_ref().is_none_or(Client::is_closed) {
            self.client = Some(open(&self.url)?);
        }
        let Some(client) = self.client.as_mut() else {
            return Err(StoreError::Unavailable("no PostgreSQL connection".into()));
        };
        let mut tx = client.transaction()?;
        let mut written = Vec::with_capacity(batch.len());
        for (w, fence) in batch {
            if let Some(epoch) = fence {
                let held = tx
                    .query_opt(
                        "SELECT 1 FROM scene_leases WHERE scene_id = $1 AND epoch = $2 FOR SHARE",
                        &[&w.scene(), &(*epoch as i64)],
                    )?
                    .is_some();
                if !held {
                    written.push(false);
                    continue;
                }
            }
            write_one(&mut tx, w)?;
            written.push(true);
        }
        tx.commit()?;
        Ok(written)
    }
}

fn write_one(tx: &mut postgres::Transaction<'_>, w: &Write) -> Result<()> {
    match w {
        Write::Journal(r) => {
            tx.execute(
                "INSERT INTO journal(scene_id, seq, after_tick, kind, body, idempotency_key, response, created_unix)
                 VALUES ($1, $2, $3, $4, $5, $6, $7, $8)",
                &[&r.scene_id, &(r.seq as i64), &(r.after_tick as i64), &r.kind, &r.body, &r.idempotency_key, &r.response, &now_unix()],
            )?;
        }
        Write::Digest(s) => {
            tx.execute("DELETE FROM snapshots WHERE scene_id = $1", &[&s.scene_id])?;
            tx.execute(
                "INSERT INTO snapshots(scene_id, seq, tick, digest) VALUES ($1, $2, $3, $4)",
                &[&s.scene_id, &(s.seq as i64), &(s.tick as i64), &s.digest],
            )?;
        }
        Write::State {
            scene,
            seq,
            tick,
            state,
        } => {
            tx.execute("DELETE FROM state_snapshots WHERE scene_id = $1", &[scene])?;
            tx.execute(
                "INSERT INTO state_snapshots(scene_id, seq, tick, state) VALUES ($1, $2, $3, $4)",
                &[scene, &(*seq as i64), &(*tick as i64), state],
            )?;
        }
    }
    Ok(())
}
