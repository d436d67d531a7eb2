//! The NATS connection a role holds: connected to every server it is given (the client
//! moves to another when one dies), retried from the start, so a role starts while NATS is
//! down and says so in `/readyz` until it connects.

use std::time::Duration;

use async_nats::connection::State;
use async_nats::{Client, ConnectOptions, ServerAddr};

use crate::error::ClusterError;

/// Connects to `servers` (`nats://host:port`, several for a cluster) as `name`.
///
/// # Errors
/// [`ClusterError::Config`] for an address that does not parse or an empty list.
pub async fn connect(servers: &[String], name: &str) -> Result<Client, ClusterError> {
    if servers.is_empty() {
        return Err(ClusterError::Config(
            "no NATS server given: pass --nats nats://host:4222 (comma separated for a cluster)"
                .into(),
        ));
    }
    let addrs = servers
        .iter()
        .map(|s| {
            s.parse::<ServerAddr>().map_err(|e| {
                ClusterError::Config(format!("--nats `{s}` is not a NATS address ({e})"))
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    ConnectOptions::new()
        .name(name)
        .retry_on_initial_connect()
        .connection_timeout(Duration::from_secs(2))
        .ping_interval(Duration::from_secs(2))
        .request_timeout(Some(Duration::from_secs(5)))
        // A lagging subscription's messages wait here rather than being dropped at once.
        .subscription_capacity(16_384)
        .connect(addrs)
        .await
        .map_err(|e| ClusterError::Bus(e.to_string()))
}

/// Why the connection cannot serve now, if so.
pub fn not_ready(client: &Client) -> Option<String> {
    match client.connection_state() {
        State::Connected => None,
        other => Some(format!(
            "NATS is not reachable ({other:?}): this process cannot reach the cluster"
        )),
    }
}
