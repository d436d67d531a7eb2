//! rigstream's durable store behind one interface ([`Store`]): tenants, hashed tokens,
//! scenes, scenario revisions, asset metadata and bytes, the journal of accepted control
//! commands, tick digests, state snapshots, take markers and scene leases.
//!
//! Two backends sit behind it, and the same tests (`tests/contract.rs`) run on both:
//! - **SQLite** ([`Store::open`]): one WAL database under the data directory, asset bytes
//!   in files beside it. `rigstream serve` runs on it.
//! - **PostgreSQL** ([`Store::connect`]): one database shared by every sim of a cluster, asset
//!   bytes in a table (cached in files locally). Scene leases ([`Lease`]) are rows whose
//!   epoch fences every journal, digest and snapshot write: a writer whose lease was taken
//!   over is refused ([`StoreError::Fenced`]) and must step down.
//!
//! Journal rows are committed by one writer thread that batches whatever is waiting into one
//! transaction (group commit); a command is acknowledged after its commit.
//!
//! # Layout
//! - `store.rs`: [`Store`], the interface, its writer thread and the local asset files.
//! - `backend.rs`: what each backend implements (reads, direct writes, leases, the writer's
//!   batch commit).
//! - `sqlite.rs`: the SQLite backend (schema, integrity checks, WAL).
//! - `postgres_backend.rs`: the PostgreSQL backend (its own connection thread, leases with
//!   fencing under `FOR SHARE`).
//! - `rows.rs`: the rows the store keeps.
//! - `error.rs`: [`StoreError`].
//! - `pg_cluster.rs`: a throwaway PostgreSQL cluster for tests and benchmarks.

mod backend;
mod error;
pub mod pg_cluster;
mod postgres_backend;
mod rows;
mod sqlite;
mod store;

pub use error::{Result, StoreError};
pub use rows::{
    AssetRow, IntegrityCheck, JournalRow, Lease, Marker, PUBLIC_TENANT, SceneRow, Snapshot,
    StoredScene, TicketRow, TokenRow,
};
pub use store::Store;

/// Seconds since the Unix epoch (0 before it).
pub fn now_unix() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs() as i64)
}
