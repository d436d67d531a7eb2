//! The interface each backend implements: reads and direct writes, leases, and a writer
//! connection that commits the journal's batches.

use crate::error::Result;
use crate::rows::{
    AssetRow, JournalRow, Lease, Marker, SceneRow, Snapshot, StoredScene, TicketRow, TokenRow,
};

/// A write the writer thread commits in a batch.
#[derive(Debug)]
pub(crate) enum Write {
    /// An accepted command.
    Journal(JournalRow),
    /// A tick digest (only the scene's latest is kept).
    Digest(Snapshot),
    /// A saved state after journal row `seq` at `tick` (only the scene's latest is kept).
    State {
        scene: String,
        seq: u64,
        tick: u64,
        state: Vec<u8>,
    },
}

impl Write {
    pub(crate) fn scene(&self) -> &str {
        match self {
            Write::Journal(r) => &r.scene_id,
            Write::Digest(s) => &s.scene_id,
            Write::State { scene, .. } => scene,
        }
    }
}

/// One connection owned by the writer thread.
pub(crate) trait WriterConn: Send {
    /// Commits `batch` in one transaction. Each write carries the lease epoch that fences it
    /// (`None`: unfenced, a store with one process). The answer says, per write, whether it
    /// was written (`false`: its scene's lease now has another epoch).
    fn commit(&mut self, batch: &[(&Write, Option<u64>)]) -> Result<Vec<bool>>;

    /// After a flush committed (the shutdown's): fold logs into the database.
    fn after_flush(&mut self) {}
}

/// Reads and direct writes of one backend (see [`crate::Store`] for what each does).
pub(crate) trait Backend: Send + Sync {
    fn is_empty(&self) -> Result<bool>;
    fn create_tenant(&self, id: &str, name: &str) -> Result<()>;
    fn tenant_exists(&self, id: &str) -> Result<bool>;
    fn insert_token(&self, t: &TokenRow) -> Result<()>;
    fn tokens(&self) -> Result<Vec<TokenRow>>;
    fn token(&self, id: &str) -> Result<Option<TokenRow>>;
    /// Stores a ticket unless its tenant has `cap` unexpired ones open (its expired ones are
    /// dropped first): `false` at the cap.
    fn put_ticket(&self, t: &TicketRow, now_ms: i64, cap: u64) -> Result<bool>;
    /// Removes and returns a ticket (so it is used once).
    fn take_ticket(&self, sha256: &str) -> Result<Option<TicketRow>>;
    /// Counts one call of `token` in the one-second window `window_s`: how many it has now.
    fn count_call(&self, token: &str, window_s: i64) -> Result<u64>;
    fn insert_scene(&self, s: &SceneRow, idempotency_key: Option<&str>) -> Result<Option<String>>;
    fn delete_scene(&self, id: &str) -> Result<()>;
    fn live_scenes(&self) -> Result<Vec<StoredScene>>;
    fn live_scene(&self, id: &str) -> Result<Option<SceneRow>>;
    fn add_scenario_revision(&self, scene: &str, text: &str) -> Result<()>;
    fn record_revision_assets(&self, scene: &str, files: &[(String, String)]) -> Result<()>;
    fn revision_assets(&self, scene: &str) -> Result<Vec<(String, String)>>;
    /// Stores the metadata row, and the bytes where the backend keeps them (not SQLite:
    /// its bytes are the files the store writes).
    fn put_asset(&self, row: &AssetRow, bytes: &[u8]) -> Result<()>;
    /// The bytes of an asset when the backend keeps them.
    fn asset_bytes(&self, hash: &str) -> Result<Option<Vec<u8>>>;
    fn assets_for(&self, tenant: &str) -> Result<Vec<AssetRow>>;
    fn tenant_asset_bytes(&self, tenant: &str) -> Result<u64>;
    fn tenant_live_bytes(&self, tenant: &str) -> Result<u64>;
    fn journal(&self, scene: &str) -> Result<Vec<JournalRow>>;
    fn last_snapshot(&self, scene: &str, seq: u64) -> Result<Option<Snapshot>>;
    fn last_state_snapshot(&self, scene: &str) -> Result<Option<(u64, u64, Vec<u8>)>>;
    fn markers(&self, tenant: &str, hash: &str) -> Result<Vec<Marker>>;
    /// Inserts a marker unless the take holds `cap` already (counted and inserted
    /// atomically): its id, or `None` at the cap.
    fn add_marker(&self, tenant: &str, hash: &str, m: &Marker, cap: usize) -> Result<Option<i64>>;
    fn delete_marker(&self, tenant: &str, hash: &str, id: i64) -> Result<bool>;
    /// Takes a scene's lease for `owner` when nobody holds it or its holder's lease expired.
    fn acquire_lease(&self, scene: &str, owner: &str, ttl_ms: u64) -> Result<Option<Lease>>;
    /// Extends a held lease; `false` when another owner took it.
    fn renew_lease(&self, lease: &Lease, ttl_ms: u64) -> Result<bool>;
    /// Gives a held lease up (it expires now; the epoch stays).
    fn release_lease(&self, lease: &Lease) -> Result<()>;
    /// The scene's lease as stored.
    fn lease(&self, scene: &str) -> Result<Option<Lease>>;
    /// A connection for the writer thread.
    fn writer(&self) -> Result<Box<dyn WriterConn>>;
}
