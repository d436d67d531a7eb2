//! `rigstream sim` and `rigstream edge`: `rigstream serve`'s flags, the NATS servers, and
//! the shared store every role of a cluster needs.

use std::sync::Arc;

use rigstream_service::role::Role;
use rigstream_service::{Config, RoleFactory, ServeArgs, ServiceError};

/// The flags of `rigstream sim` and `rigstream edge`.
#[derive(Debug, Clone, clap::Args)]
pub struct RoleArgs {
    /// Everything `rigstream serve` takes (`--store-url` is required here).
    #[command(flatten)]
    pub serve: ServeArgs,
    /// The NATS servers, comma separated (`nats://10.0.0.1:4222,nats://10.0.0.2:4222`).
    #[arg(long, env = "RIGSTREAM_NATS", value_delimiter = ',', required = true)]
    pub nats: Vec<String>,
    /// This process's name on the bus (default: `rigstream-<role>-<pid>`).
    #[arg(long, env = "RIGSTREAM_NAME")]
    pub name: Option<String>,
}

fn factory(args: &RoleArgs, role: &'static str) -> RoleFactory {
    let servers = args.nats.clone();
    let name = args
        .name
        .clone()
        .unwrap_or_else(|| format!("rigstream-{role}-{}", std::process::id()));
    Box::new(move |config: &Config| {
        let shared = config.store_url.is_some();
        Box::pin(async move {
            if !shared {
                return Err(ServiceError::Config(format!(
                    "rigstream {role} needs the shared store: pass --store-url (PostgreSQL)"
                )));
            }
            let bus = crate::bus::connect(&servers, &name)
                .await
                .map_err(|e| ServiceError::Config(e.to_string()))?;
            let role: Arc<dyn Role> = match role {
                "sim" => crate::sim::SimRole::new(bus),
                _ => crate::edge::EdgeRole::new(bus),
            };
            Ok(role)
        })
    })
}

/// `rigstream sim`.
pub fn main_sim(args: &RoleArgs) -> std::process::ExitCode {
    rigstream_service::main_as("sim", &args.serve, Some(factory(args, "sim")))
}

/// `rigstream edge`.
pub fn main_edge(args: &RoleArgs) -> std::process::ExitCode {
    rigstream_service::main_as("edge", &args.serve, Some(factory(args, "edge")))
}
