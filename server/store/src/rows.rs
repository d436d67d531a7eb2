//! The rows the store keeps, as the service reads and writes them.

/// The tenant every public (bundled) asset belongs to.
pub const PUBLIC_TENANT: &str = "*";

/// How thoroughly a SQLite database is checked when the store opens.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IntegrityCheck {
    /// `PRAGMA quick_check`: every page's structure, in about a second per GB.
    Quick,
    /// `PRAGMA integrity_check`: also every index against its table.
    Full,
}

/// A stored token.
#[derive(Debug, Clone, PartialEq, Eq)]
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
#[derive(Debug, Clone, PartialEq, Eq)]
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

/// Stored asset metadata (the bytes: [`crate::Store::asset_bytes`]).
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
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct JournalRow {
    /// Scene.
    pub scene_id: String,
    /// Order within the scene (1, 2, …).
    pub seq: u64,
    /// The scene's tick when the command was accepted (it applies from the next one).
    pub after_tick: u64,
    /// Which request (`commands`, `spawn`, `despawn`, `control`, `scenario`, `live`).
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

/// One marker on a take's timeline.
#[derive(Debug, Clone, PartialEq)]
pub struct Marker {
    /// Its id.
    pub id: i64,
    /// Where on the take's timeline, seconds.
    pub t_s: f64,
    /// The note.
    pub note: String,
    /// The id of the token that wrote it.
    pub author: String,
    /// When, Unix seconds.
    pub created_unix: i64,
}

/// A single-use WebSocket ticket as the store keeps it (shared by every edge of a cluster):
/// the secret only as a hash.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TicketRow {
    /// SHA-256 of the ticket, hex.
    pub sha256: String,
    /// The tenant it was issued to.
    pub tenant_id: String,
    /// The token that asked for it.
    pub token_id: String,
    /// That token's scope level.
    pub scope: u8,
    /// The scene it opens.
    pub scene_id: String,
    /// When it expires, Unix milliseconds.
    pub expires_ms: i64,
}

/// The right to run and write one scene, held in the store: `epoch` goes up each time
/// another owner takes the scene, and every write of the holder carries it, so a holder
/// whose lease was taken over cannot write ([`crate::StoreError::Fenced`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Lease {
    /// The scene.
    pub scene_id: String,
    /// Who holds it (a sim's name).
    pub owner: String,
    /// The fencing token: 1 for the first owner, one more for each takeover.
    pub epoch: u64,
    /// How long the lease has left, milliseconds, when it was read (0: expired).
    pub remaining_ms: u64,
}
