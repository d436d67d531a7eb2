//! Configuration: defaults, then a TOML file, then `RIGSTREAM_*` variables, then flags
//! (later wins). Validated before anything starts; a bad value exits with code 64.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::error::{Result, ServiceError};

/// The log filter variable (a `tracing` `EnvFilter` directive; default `info`).
pub const ENV_LOG: &str = "RIGSTREAM_LOG";
/// The log format variable: `json` for one JSON object per line (default: plain text).
pub const ENV_LOG_FORMAT: &str = "RIGSTREAM_LOG_FORMAT";

/// Finds a bundled file or folder named `rel` (such as `assets` or `assets/Fox.glb`) without
/// depending on the working directory: `rel` itself when it exists (relative to the working
/// directory), else beside an installed binary (`<bin>/../share/rigstream/<rel>`), else in
/// the source tree the binary was built from.
///
/// # Errors
/// A message naming every path tried.
pub fn bundled(rel: &std::path::Path) -> std::result::Result<PathBuf, String> {
    let mut tried = vec![rel.to_path_buf()];
    if let Some(bin_dir) = std::env::current_exe()
        .ok()
        .and_then(|e| e.parent().map(PathBuf::from))
    {
        tried.push(bin_dir.join("../share/rigstream").join(rel));
    }
    tried.push(
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../..")
            .join(rel),
    );
    if let Some(found) = tried.iter().find(|p| p.exists()) {
        return Ok(found.clone());
    }
    let names: Vec<String> = tried.iter().map(|p| p.display().to_string()).collect();
    Err(format!(
        "cannot find the bundled `{}`; tried {}",
        rel.display(),
        names.join(", ")
    ))
}

/// `rigstream serve` flags. Each also reads the `RIGSTREAM_*` variable named.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct ServeArgs {
    /// Configuration file (TOML, keys as in docs/service.md).
    #[arg(long, env = "RIGSTREAM_CONFIG")]
    pub config: Option<PathBuf>,
    /// HTTP listen address (JSON API, WebSocket, health, metrics); port 0 picks one.
    #[arg(long, env = "RIGSTREAM_HTTP")]
    pub http: Option<String>,
    /// gRPC listen address; port 0 picks one.
    #[arg(long, env = "RIGSTREAM_GRPC")]
    pub grpc: Option<String>,
    /// Serve `/metrics` on this separate address too.
    #[arg(long, env = "RIGSTREAM_METRICS")]
    pub metrics: Option<String>,
    /// Where the SQLite database and stored assets live.
    #[arg(long, env = "RIGSTREAM_DATA_DIR")]
    pub data_dir: Option<PathBuf>,
    /// The bundled assets and demo scenario (default: `assets/` of the working directory).
    #[arg(long, env = "RIGSTREAM_ASSETS_DIR")]
    pub assets_dir: Option<PathBuf>,
    /// The built web viewer served at `/viewer/` (default: `clients/web/dist/www` of the
    /// working directory; `npm run build:viewer` in clients/web builds it).
    #[arg(long, env = "RIGSTREAM_VIEWER_DIR")]
    pub viewer_dir: Option<PathBuf>,
    /// Do not create the demo scene on first start.
    #[arg(long, env = "RIGSTREAM_NO_DEMO")]
    pub no_demo: bool,
    /// TLS certificate chain (PEM); with `--tls-key`, HTTP and gRPC serve TLS only.
    #[arg(long, env = "RIGSTREAM_TLS_CERT")]
    pub tls_cert: Option<PathBuf>,
    /// TLS private key (PEM).
    #[arg(long, env = "RIGSTREAM_TLS_KEY")]
    pub tls_key: Option<PathBuf>,
    /// Allowed WebSocket `Origin`s, comma separated (`*` allows any).
    #[arg(long, env = "RIGSTREAM_ALLOWED_ORIGINS", value_delimiter = ',')]
    pub allowed_origins: Option<Vec<String>>,
    /// Check the whole database at start (`PRAGMA integrity_check`, every index against its
    /// table) instead of the quick check of every page.
    #[arg(long, env = "RIGSTREAM_INTEGRITY_CHECK")]
    pub integrity_check: bool,
    /// Keep the store in this PostgreSQL database (a libpq connection string or URL)
    /// instead of SQLite under the data directory, which then holds only the admin token
    /// and a cache of asset bytes. Several servers may share one such database.
    #[arg(long, env = "RIGSTREAM_STORE_URL", hide_env_values = true)]
    pub store_url: Option<String>,
}

/// Limits on everything a client controls. Every field can be set in the file's `[limits]`.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct Limits {
    /// Scenes per tenant.
    pub scenes_per_tenant: usize,
    /// Characters per tenant, over all its scenes.
    pub characters_per_tenant: usize,
    /// Open subscriptions per tenant.
    pub subscribers_per_tenant: usize,
    /// Stored asset bytes per tenant.
    pub upload_bytes_per_tenant: u64,
    /// One uploaded asset.
    pub max_upload_bytes: usize,
    /// One JSON or gRPC control request (uploads excepted).
    pub max_request_bytes: usize,
    /// One WebSocket message from a client.
    pub max_ws_message_bytes: usize,
    /// One message to a subscriber (a tick's frame); characters past it wait for the next.
    pub max_frame_bytes: usize,
    /// Messages queued per subscriber before it counts as slow.
    pub subscriber_queue: usize,
    /// Seconds a subscriber may stay behind (skipping ticks) before it is closed.
    pub max_behind_s: f32,
    /// Control calls per second per token (burst: twice that).
    pub control_per_s: u32,
    /// WebSocket messages per second per connection (burst: twice that).
    pub ws_messages_per_s: u32,
    /// WebSocket ticket lifetime, seconds.
    pub ticket_ttl_s: u32,
    /// Commands in one request.
    pub commands_per_request: usize,
    /// Ticks one seek or step may compute.
    pub max_jump_ticks: u64,
    /// Character-ticks (ticks × characters) one seek or step may compute, so that no call
    /// holds its scene for long; a seek back counts every tick it replays.
    pub max_character_ticks_per_call: u64,
    /// Snapshot (tick and digest checkpoint) every this many ticks.
    pub snapshot_every_ticks: u64,
    /// Save the scene's whole state every this many ticks (a restart replays only the
    /// journal after it).
    pub state_snapshot_every_ticks: u64,
    /// Seconds an HTTP client has to send a request's headers, and how long an idle
    /// keep-alive connection waits for the next request (slowloris, idle sockets).
    pub header_read_timeout_s: u32,
    /// Seconds a request body may go without a byte (HTTP), and that a whole gRPC request
    /// message may take to arrive (slow bodies holding upload budget).
    pub body_read_timeout_s: u32,
    /// Seconds between the HTTP/2 pings the gRPC server sends on every connection.
    pub grpc_keepalive_interval_s: u32,
    /// Seconds a gRPC ping may go unanswered before its connection is closed (dead peers,
    /// clients that stop after the preface).
    pub grpc_keepalive_timeout_s: u32,
    /// Seconds a gRPC connection may go without a byte from its client (answered pings
    /// count) before it is closed; more than the keepalive interval and timeout together.
    pub grpc_idle_timeout_s: u32,
    /// Open connections from one IP address, HTTP and gRPC together; more are refused
    /// (503 on HTTP, closed on gRPC). Above `subscribers_per_tenant`, since load tests and
    /// proxies bring many clients from one address.
    pub max_connections_per_address: usize,
    /// Open connections in total, HTTP and gRPC together; lowered at start to the
    /// open-file limit less 64 descriptors kept for the store, assets and `/healthz`.
    pub max_connections: usize,
    /// Upload bytes being received and imported at once, over every tenant and both
    /// transports; an upload past it gets 503 with `Retry-After` (UNAVAILABLE on gRPC).
    /// At least `max_upload_bytes`.
    pub upload_bytes_in_flight: u64,
    /// Seconds a review-room member may send nothing (pongs to the server's pings count)
    /// before it is dropped, so a quiet driver does not hold the wheel.
    pub review_idle_s: u32,
    /// Journal bytes of live takes per tenant, over all its scenes (a 65-joint character
    /// pushed at 120 Hz writes about 130 kB a second); a push past it is refused. Deleting
    /// a scene frees its takes' bytes.
    pub live_journal_bytes_per_tenant: u64,
    /// Samples a second one push stream may send (a token bucket holding a quarter
    /// second's worth); a faster stream is refused.
    pub live_samples_per_s: u32,
    /// One message of a push stream, encoded.
    pub live_message_bytes: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            scenes_per_tenant: 32,
            characters_per_tenant: 20_000,
            subscribers_per_tenant: 2_000,
            upload_bytes_per_tenant: 512 << 20,
            max_upload_bytes: 64 << 20,
            max_request_bytes: 1 << 20,
            max_ws_message_bytes: 64 << 10,
            max_frame_bytes: 8 << 20,
            subscriber_queue: 8,
            max_behind_s: 10.0,
            control_per_s: 200,
            ws_messages_per_s: 20,
            ticket_ttl_s: 60,
            commands_per_request: 10_000,
            max_jump_ticks: 1_000_000,
            max_character_ticks_per_call: 500_000,
            snapshot_every_ticks: 60,
            state_snapshot_every_ticks: 600,
            header_read_timeout_s: 10,
            body_read_timeout_s: 30,
            grpc_keepalive_interval_s: 20,
            grpc_keepalive_timeout_s: 10,
            grpc_idle_timeout_s: 60,
            max_connections_per_address: 4096,
            max_connections: 16_384,
            upload_bytes_in_flight: 256 << 20,
            review_idle_s: 60,
            live_journal_bytes_per_tenant: 256 << 20,
            live_samples_per_s: 130,
            live_message_bytes: 256 << 10,
        }
    }
}

#[derive(Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct FileConfig {
    http: Option<String>,
    grpc: Option<String>,
    metrics: Option<String>,
    data_dir: Option<PathBuf>,
    assets_dir: Option<PathBuf>,
    viewer_dir: Option<PathBuf>,
    demo: Option<bool>,
    allowed_origins: Option<Vec<String>>,
    tls_cert: Option<PathBuf>,
    tls_key: Option<PathBuf>,
    store_url: Option<String>,
    limits: Limits,
}

/// The validated configuration.
#[derive(Debug, Clone)]
pub struct Config {
    /// HTTP listen address.
    pub http: SocketAddr,
    /// gRPC listen address.
    pub grpc: SocketAddr,
    /// Separate metrics address.
    pub metrics: Option<SocketAddr>,
    /// Data directory.
    pub data_dir: PathBuf,
    /// Bundled assets directory (with `demo.toml`).
    pub assets_dir: PathBuf,
    /// The built web viewer.
    pub viewer_dir: PathBuf,
    /// Create the demo scene on first start.
    pub demo: bool,
    /// Allowed WebSocket origins (`*` = any); requests without `Origin` are not browsers
    /// and need a bearer token instead of a ticket.
    pub allowed_origins: Vec<String>,
    /// TLS, when configured.
    pub tls: Option<crate::tls::TlsFiles>,
    /// How the database is checked at start.
    pub integrity_check: crate::store::IntegrityCheck,
    /// The PostgreSQL store, when not SQLite under [`Config::data_dir`].
    pub store_url: Option<String>,
    /// Limits.
    pub limits: Limits,
}

fn addr(what: &str, value: &str) -> Result<SocketAddr> {
    value.parse().map_err(|e| {
        ServiceError::Config(format!(
            "{what} `{value}` is not a socket address ({e}); write e.g. 127.0.0.1:8080"
        ))
    })
}

impl Config {
    /// Merges defaults, the file, variables and flags, and validates the result.
    ///
    /// # Errors
    /// [`ServiceError::Config`] naming the bad key.
    pub fn load(args: &ServeArgs) -> Result<Config> {
        let file = match &args.config {
            Some(p) => read_file(p)?,
            None => FileConfig::default(),
        };
        let http = args
            .http
            .clone()
            .or(file.http)
            .unwrap_or_else(|| "127.0.0.1:8080".into());
        let grpc = args
            .grpc
            .clone()
            .or(file.grpc)
            .unwrap_or_else(|| "127.0.0.1:50051".into());
        let metrics = args.metrics.clone().or(file.metrics);
        let config = Config {
            http: addr("http", &http)?,
            grpc: addr("grpc", &grpc)?,
            metrics: metrics.as_deref().map(|m| addr("metrics", m)).transpose()?,
            data_dir: args
                .data_dir
                .clone()
                .or(file.data_dir)
                .unwrap_or_else(|| PathBuf::from("data")),
            assets_dir: args
                .assets_dir
                .clone()
                .or(file.assets_dir)
                .unwrap_or_else(|| {
                    bundled(Path::new("assets")).unwrap_or_else(|_| "assets".into())
                }),
            viewer_dir: args
                .viewer_dir
                .clone()
                .or(file.viewer_dir)
                .unwrap_or_else(|| {
                    let www = Path::new("clients/web/dist/www");
                    bundled(www).unwrap_or_else(|_| www.into())
                }),
            demo: !args.no_demo && file.demo.unwrap_or(true),
            allowed_origins: args
                .allowed_origins
                .clone()
                .or(file.allowed_origins)
                .unwrap_or_else(|| vec!["http://localhost".into(), "http://127.0.0.1".into()]),
            tls: match (
                args.tls_cert.clone().or(file.tls_cert),
                args.tls_key.clone().or(file.tls_key),
            ) {
                (None, None) => None,
                (Some(c), Some(k)) => Some(crate::tls::TlsFiles::load(&c, &k)?),
                _ => {
                    return Err(ServiceError::Config(
                        "tls_cert and tls_key go together: give both or neither".into(),
                    ));
                }
            },
            integrity_check: if args.integrity_check {
                crate::store::IntegrityCheck::Full
            } else {
                crate::store::IntegrityCheck::Quick
            },
            store_url: args.store_url.clone().or(file.store_url),
            limits: file.limits,
        };
        config.validate()?;
        Ok(config)
    }

    fn validate(&self) -> Result<()> {
        let l = &self.limits;
        for (k, v) in must_be_positive(l) {
            if v == 0 {
                return Err(ServiceError::Config(format!("{k} must be at least 1")));
            }
        }
        if !(l.max_behind_s.is_finite() && l.max_behind_s > 0.0) {
            return Err(ServiceError::Config(
                "limits.max_behind_s must be a number > 0".into(),
            ));
        }
        if l.grpc_idle_timeout_s <= l.grpc_keepalive_interval_s + l.grpc_keepalive_timeout_s {
            return Err(ServiceError::Config(
                "limits.grpc_idle_timeout_s must be more than grpc_keepalive_interval_s + \
                 grpc_keepalive_timeout_s (a healthy idle client answers a ping in between)"
                    .into(),
            ));
        }
        if l.upload_bytes_in_flight < l.max_upload_bytes as u64 {
            return Err(ServiceError::Config(
                "limits.upload_bytes_in_flight must be at least limits.max_upload_bytes \
                 (else no full-size upload is ever admitted)"
                    .into(),
            ));
        }
        if l.subscriber_queue > 1024 {
            return Err(ServiceError::Config(
                "limits.subscriber_queue must be at most 1024 (memory per subscriber)".into(),
            ));
        }
        if self.http == self.grpc && self.http.port() != 0 {
            return Err(ServiceError::Config(format!(
                "http and grpc both listen on {}; give them different ports",
                self.http
            )));
        }
        for o in &self.allowed_origins {
            if o != "*" && !(o.starts_with("http://") || o.starts_with("https://")) {
                return Err(ServiceError::Config(format!(
                    "allowed origin `{o}` must be `*` or start with http:// or https://"
                )));
            }
        }
        Ok(())
    }

    /// Whether a browser `Origin` header is allowed (scheme and host match an entry; an
    /// entry without a port allows any port).
    pub fn origin_allowed(&self, origin: &str) -> bool {
        self.allowed_origins.iter().any(|a| {
            a == "*"
                || a == origin
                || (origin.starts_with(a.as_str())
                    && origin[a.len()..].starts_with(':')
                    && origin[a.len() + 1..].bytes().all(|b| b.is_ascii_digit()))
        })
    }
}

/// The limits that must be at least 1, by key.
fn must_be_positive(l: &Limits) -> Vec<(&'static str, u64)> {
    vec![
        ("limits.scenes_per_tenant", l.scenes_per_tenant as u64),
        (
            "limits.characters_per_tenant",
            l.characters_per_tenant as u64,
        ),
        (
            "limits.subscribers_per_tenant",
            l.subscribers_per_tenant as u64,
        ),
        ("limits.max_upload_bytes", l.max_upload_bytes as u64),
        ("limits.review_idle_s", u64::from(l.review_idle_s)),
        (
            "limits.live_journal_bytes_per_tenant",
            l.live_journal_bytes_per_tenant,
        ),
        ("limits.live_samples_per_s", u64::from(l.live_samples_per_s)),
        ("limits.live_message_bytes", l.live_message_bytes as u64),
        ("limits.max_request_bytes", l.max_request_bytes as u64),
        ("limits.max_ws_message_bytes", l.max_ws_message_bytes as u64),
        ("limits.max_frame_bytes", l.max_frame_bytes as u64),
        ("limits.subscriber_queue", l.subscriber_queue as u64),
        (
            "limits.max_character_ticks_per_call",
            l.max_character_ticks_per_call,
        ),
        ("limits.control_per_s", u64::from(l.control_per_s)),
        ("limits.ws_messages_per_s", u64::from(l.ws_messages_per_s)),
        ("limits.ticket_ttl_s", u64::from(l.ticket_ttl_s)),
        ("limits.commands_per_request", l.commands_per_request as u64),
        ("limits.snapshot_every_ticks", l.snapshot_every_ticks),
        (
            "limits.state_snapshot_every_ticks",
            l.state_snapshot_every_ticks,
        ),
        (
            "limits.header_read_timeout_s",
            u64::from(l.header_read_timeout_s),
        ),
        (
            "limits.body_read_timeout_s",
            u64::from(l.body_read_timeout_s),
        ),
        (
            "limits.grpc_keepalive_interval_s",
            u64::from(l.grpc_keepalive_interval_s),
        ),
        (
            "limits.grpc_keepalive_timeout_s",
            u64::from(l.grpc_keepalive_timeout_s),
        ),
        (
            "limits.max_connections_per_address",
            l.max_connections_per_address as u64,
        ),
        ("limits.max_connections", l.max_connections as u64),
    ]
}

fn read_file(path: &Path) -> Result<FileConfig> {
    let text = std::fs::read_to_string(path).map_err(|e| {
        ServiceError::Config(format!("cannot read config file {}: {e}", path.display()))
    })?;
    toml::from_str(&text)
        .map_err(|e| ServiceError::Config(format!("config file {}: {e}", path.display())))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flags_win_over_the_file_and_bad_values_name_their_key() {
        let dir = std::env::temp_dir().join(format!("rigstream-config-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("c.toml");
        std::fs::write(
            &f,
            "http = \"127.0.0.1:9000\"\n[limits]\nsubscriber_queue = 4\n",
        )
        .unwrap();
        let args = ServeArgs {
            config: Some(f.clone()),
            grpc: Some("127.0.0.1:0".into()),
            ..Default::default()
        };
        let c = Config::load(&args).unwrap();
        assert_eq!(c.http.port(), 9000);
        assert_eq!(c.grpc.port(), 0);
        assert_eq!(c.limits.subscriber_queue, 4);
        let c2 = Config::load(&ServeArgs {
            http: Some("127.0.0.1:9001".into()),
            ..args.clone()
        })
        .unwrap();
        assert_eq!(c2.http.port(), 9001);

        std::fs::write(&f, "[limits]\nsubscriber_queue = 0\n").unwrap();
        let e = Config::load(&args).unwrap_err().to_string();
        assert!(e.contains("limits.subscriber_queue"), "{e}");
        std::fs::write(&f, "htp = 1\n").unwrap();
        let e = Config::load(&args).unwrap_err().to_string();
        assert!(e.contains("unknown field `htp`"), "{e}");
        let e = Config::load(&ServeArgs {
            http: Some("nonsense".into()),
            ..Default::default()
        })
        .unwrap_err()
        .to_string();
        assert!(e.contains("http `nonsense`"), "{e}");
    }

    #[test]
    fn origins_match_scheme_host_and_any_port() {
        let c = Config::load(&ServeArgs::default()).unwrap();
        assert!(c.origin_allowed("http://localhost:5173"));
        assert!(c.origin_allowed("http://127.0.0.1"));
        assert!(!c.origin_allowed("http://localhost.evil.example"));
        assert!(!c.origin_allowed("http://evil.example"));
    }
}
