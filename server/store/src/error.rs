//! The store's one error type.

/// What went wrong in the store, and what to do about it.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// The store takes no writes now, or cannot be reached: the message says why and what
    /// the operator must do (restore a damaged database, make it writable, start the
    /// database server).
    #[error("{0}")]
    Unavailable(String),
    /// A write by a lease holder whose lease another process has taken over: this process
    /// must stop writing the scene and step down.
    #[error(
        "scene {scene}: this process's lease (epoch {epoch}) was taken over by another owner; \
         nothing was written, and this process must stop serving the scene"
    )]
    Fenced {
        /// The scene.
        scene: String,
        /// The epoch the refused write carried.
        epoch: u64,
    },
    /// A query failed (the database's message): a bug or a schema another version wrote.
    #[error("store: {0}")]
    Query(String),
    /// A file of the store could not be read or written.
    #[error("{0}")]
    Io(String),
}

impl From<rusqlite::Error> for StoreError {
    fn from(e: rusqlite::Error) -> Self {
        StoreError::Query(e.to_string())
    }
}

impl From<postgres::Error> for StoreError {
    fn from(e: postgres::Error) -> Self {
        if e.is_closed() {
            StoreError::Unavailable(format!(
                "the PostgreSQL connection is closed ({e}); nothing was stored"
            ))
        } else {
            StoreError::Query(e.to_string())
        }
    }
}

/// The store's result.
pub type Result<T, E = StoreError> = std::result::Result<T, E>;
