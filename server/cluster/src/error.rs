//! The cluster crate's one error type.

/// What stops a role from starting, and what to do about it.
#[derive(Debug, thiserror::Error)]
pub enum ClusterError {
    /// The role's flags are wrong: the message names the flag.
    #[error("{0}")]
    Config(String),
    /// The NATS client could not be made.
    #[error("NATS: {0}")]
    Bus(String),
}
