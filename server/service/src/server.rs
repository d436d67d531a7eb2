//! Starting and stopping the service: listeners, the gRPC and HTTP servers, signals, and the
//! graceful shutdown (stop accepting, close streams with a reason, flush the journal).

use std::future::Future;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use crate::grpc_stream::StreamServer;
use rigstream_proto::v1::control_service_server::ControlServiceServer;
use rigstream_proto::v1::render_service_server::RenderServiceServer;
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::watch;

use crate::app::App;
use crate::config::Config;
use crate::connections::{ConnectionLimiter, GuardedStream};
use crate::error::{Result, ServiceError};
use crate::grpc::Grpc;

/// Where a started service listens.
#[derive(Debug, Clone)]
pub struct Addresses {
    /// HTTP (JSON API, WebSocket, health, metrics).
    pub http: SocketAddr,
    /// gRPC.
    pub grpc: SocketAddr,
    /// Separate metrics listener.
    pub metrics: Option<SocketAddr>,
}

async fn bind(what: &str, addr: SocketAddr) -> Result<TcpListener> {
    TcpListener::bind(addr).await.map_err(|e| {
        ServiceError::Config(format!(
            "cannot listen on {addr} for {what}: {e}; pick another address or port 0"
        ))
    })
}

/// Runs the service until SIGINT or SIGTERM, then shuts down gracefully. `ready` receives
/// the bound addresses and, on first start, the admin token.
///
/// # Errors
/// [`ServiceError::Config`] for addresses that cannot be bound; store errors.
pub async fn serve(config: Config, ready: impl FnOnce(&Addresses, Option<&str>)) -> Result<()> {
    serve_as(config, None, ready).await
}

/// [`serve`] in a cluster role (`rigstream sim`, `rigstream edge`): the same listeners and
/// API, with the role's scenes and readiness.
///
/// # Errors
/// As [`serve`].
pub async fn serve_as(
    config: Config,
    role: Option<Arc<dyn crate::role::Role>>,
    ready: impl FnOnce(&Addresses, Option<&str>),
) -> Result<()> {
    // Bind first, so a taken port fails before the store is opened.
    let http_l = bind("http", config.http).await?;
    let grpc_l = bind("grpc", config.grpc).await?;
    let metrics_l = match config.metrics {
        Some(a) => Some(bind("metrics", a).await?),
        None => None,
    };
    let local = |l: &TcpListener| {
        l.local_addr()
            .map_err(|e| ServiceError::Internal(e.to_string()))
    };
    let addrs = Addresses {
        http: local(&http_l)?,
        grpc: local(&grpc_l)?,
        metrics: metrics_l.as_ref().and_then(|l| l.local_addr().ok()),
    };
    let (app, admin) = App::open_as(config, role).await?;
    if let Some(r) = &app.role {
        r.started(&app);
    } else if app.store.backend_name() == "postgres" {
        tokio::spawn(adopt_forever(app.clone()));
    }
    let (stop_tx, stop_rx) = watch::channel(false);
    // One count of connections for both listeners: they share the process's descriptors.
    let limiter = ConnectionLimiter::new(&app.config.limits);
    // Both servers are built before either serves, so a bad TLS setup fails the start.
    let grpc = grpc_server(&app, grpc_l, &limiter, stop_rx.clone()).await?;
    let http_task = http_server(&app, http_l, &limiter, stop_rx.clone());
    let grpc_task = tokio::spawn(grpc);
    let metrics_task = metrics_l.map(|l| {
        let s = axum::serve(l, crate::http::metrics_router(app.clone()))
            .with_graceful_shutdown(wait(stop_rx.clone()));
        tokio::spawn(async move { s.await })
    });
    ready(&addrs, admin.as_deref());

    shutdown_signal().await;
    tracing::info!("shutting down: closing streams, flushing the journal");
    app.shutdown().await;
    let _ = stop_tx.send(true);
    let _ = tokio::time::timeout(Duration::from_secs(10), async {
        let _ = grpc_task.await;
        let _ = http_task.await;
        if let Some(t) = metrics_task {
            let _ = t.await;
        }
        // HTTP connections finish their response (each was told to shut down).
        while limiter.open() > 0 {
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    })
    .await;
    Ok(())
}

/// `serve` on a shared store: takes the stored scenes whose leases run out (another
/// server's, or its own before a restart) as the cluster's sims do.
async fn adopt_forever(app: Arc<App>) {
    let mut every = tokio::time::interval(Duration::from_millis(300));
    loop {
        every.tick().await;
        if let Err(e) = app.adopt_scenes().await {
            tracing::warn!("the shared store cannot be read ({e}); no scenes are taken");
        }
    }
}

/// The gRPC server on `listener` (health, reflection, the three services with their message
/// limits, TLS when configured), ready to run until `stop`.
async fn grpc_server(
    app: &Arc<App>,
    listener: TcpListener,
    limiter: &Arc<ConnectionLimiter>,
    stop: watch::Receiver<bool>,
) -> Result<impl Future<Output = std::result::Result<(), tonic::transport::Error>> + use<>> {
    let (health_reporter, health_service) = tonic_health::server::health_reporter();
    health_reporter
        .set_serving::<ControlServiceServer<Grpc>>()
        .await;
    health_reporter.set_serving::<StreamServer>().await;
    health_reporter
        .set_serving::<RenderServiceServer<Grpc>>()
        .await;
    let reflection = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(rigstream_proto::FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        .build_v1()
        .map_err(|e| ServiceError::Internal(format!("reflection: {e}")))?;
    // v1alpha too: grpcurl and most clients speak v1, older ones (grpcio-reflection, some
    // IDE plugins) only v1alpha.
    let reflection_v1alpha = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(rigstream_proto::FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        .build_v1alpha()
        .map_err(|e| ServiceError::Internal(format!("reflection: {e}")))?;
    let g = Grpc::new(app.clone());
    let l = &app.config.limits;
    let secs = |s: u32| Duration::from_secs(u64::from(s));
    let mut builder = tonic::transport::Server::builder()
        .http2_keepalive_interval(Some(secs(l.grpc_keepalive_interval_s)))
        .http2_keepalive_timeout(Some(secs(l.grpc_keepalive_timeout_s)));
    if let Some(tls) = &app.config.tls {
        builder = builder
            .tls_config(tonic::transport::ServerTlsConfig::new().identity(
                tonic::transport::Identity::from_pem(&tls.cert_pem, &tls.key_pem),
            ))
            .map_err(|e| ServiceError::Config(format!("gRPC TLS: {e}")))?;
    }
    let incoming = grpc_incoming(listener, limiter.clone(), secs(l.grpc_idle_timeout_s));
    Ok(builder
        .layer(crate::grpc_gate::GrpcGateLayer::new(app.clone()))
        .add_service(health_service)
        .add_service(reflection)
        .add_service(reflection_v1alpha)
        .add_service(
            ControlServiceServer::new(g.clone())
                .max_decoding_message_size(l.max_upload_bytes + (64 << 10)),
        )
        .add_service(StreamServer::new(g.clone(), l.max_request_bytes))
        .add_service(
            rigstream_proto::v1::live_service_server::LiveServiceServer::new(g.clone())
                .max_decoding_message_size(l.live_message_bytes),
        )
        .add_service(
            RenderServiceServer::new(g)
                .max_decoding_message_size(l.max_request_bytes)
                .max_encoding_message_size(64 << 20),
        )
        .serve_with_incoming_shutdown(incoming, wait(stop)))
}

/// The gRPC listener's admitted connections, each with its idle timeout; a connection past
/// a cap is closed at once (a gRPC client reads that as UNAVAILABLE and may retry).
fn grpc_incoming(
    listener: TcpListener,
    limiter: Arc<ConnectionLimiter>,
    idle: Duration,
) -> impl futures_util::Stream<Item = std::io::Result<GuardedStream<TcpStream>>> {
    futures_util::stream::unfold((listener, limiter), move |(l, limiter)| async move {
        loop {
            match l.accept().await {
                Ok((tcp, peer)) => match limiter.admit(peer.ip()) {
                    Ok(permit) => {
                        no_delay(&tcp);
                        let io = GuardedStream::new(tcp, permit, Some(idle));
                        return Some((Ok(io), (l, limiter)));
                    }
                    Err(why) => {
                        tracing::debug!(%peer, "gRPC connection refused: {}", why.message())
                    }
                },
                Err(e) => {
                    // Out of descriptors, most likely: wait for some to close.
                    tracing::warn!("gRPC accept: {e}");
                    tokio::time::sleep(Duration::from_millis(50)).await;
                }
            }
        }
    })
}

/// Frames, playhead moves and pushes are small writes that must leave at once: without
/// `TCP_NODELAY` Nagle's algorithm holds one until the peer acknowledges the last, and a
/// peer delaying its acknowledgement (40 ms on Linux) stalls the stream that long.
fn no_delay(tcp: &TcpStream) {
    if let Err(e) = tcp.set_nodelay(true) {
        tracing::debug!("TCP_NODELAY not set: {e}");
    }
}

/// The HTTP server on `listener` (TLS when configured), accepting until `stop`: each
/// connection admitted under the caps (a refused one gets a 503) and served on its own task.
fn http_server(
    app: &Arc<App>,
    listener: TcpListener,
    limiter: &Arc<ConnectionLimiter>,
    stop: watch::Receiver<bool>,
) -> tokio::task::JoinHandle<()> {
    let conn = HttpConnections {
        router: crate::http::router(app.clone()),
        tls: app.config.tls.as_ref().map(crate::tls::TlsFiles::acceptor),
        header_timeout: Duration::from_secs(u64::from(app.config.limits.header_read_timeout_s)),
        stop: stop.clone(),
    };
    let limiter = limiter.clone();
    tokio::spawn(async move {
        let mut stopping = std::pin::pin!(wait(stop));
        loop {
            let accepted = tokio::select! {
                r = listener.accept() => r,
                () = &mut stopping => return,
            };
            let (tcp, peer) = match accepted {
                Ok(c) => c,
                Err(e) => {
                    // Out of descriptors, most likely: wait for some to close.
                    tracing::warn!("HTTP accept: {e}");
                    tokio::time::sleep(Duration::from_millis(50)).await;
                    continue;
                }
            };
            match limiter.admit(peer.ip()) {
                Ok(permit) => {
                    no_delay(&tcp);
                    let conn = conn.clone();
                    tokio::spawn(
                        async move { conn.serve(GuardedStream::new(tcp, permit, None)).await },
                    );
                }
                // Plain HTTP hears why (while few refusals are in flight: each holds a
                // descriptor for up to a second); a TLS client would read the 503 as a bad
                // handshake. Otherwise the connection is closed at once.
                Err(why) if conn.tls.is_none() => {
                    if let Some(slot) = limiter.refusal_slot() {
                        tokio::spawn(async move {
                            crate::connections::refuse_http(tcp, why).await;
                            drop(slot);
                        });
                    }
                }
                Err(_) => {}
            }
        }
    })
}

/// What serving one HTTP connection needs.
#[derive(Clone)]
struct HttpConnections {
    router: axum::Router,
    tls: Option<tokio_rustls::TlsAcceptor>,
    header_timeout: Duration,
    stop: watch::Receiver<bool>,
}

impl HttpConnections {
    /// The TLS handshake (within the header-read timeout), then HTTP/1.1 with upgrades.
    async fn serve(self, io: GuardedStream<TcpStream>) {
        match self.tls.clone() {
            None => self.http1(io).await,
            Some(acceptor) => {
                if let Ok(Ok(tls)) =
                    tokio::time::timeout(self.header_timeout, acceptor.accept(io)).await
                {
                    self.http1(tls).await;
                }
            }
        }
    }

    /// HTTP/1.1 with the header-read timeout (hyper also applies it to an idle keep-alive
    /// connection waiting for its next request), WebSocket upgrades, and a graceful close
    /// on `stop`.
    async fn http1<I>(self, io: I)
    where
        I: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin + Send + 'static,
    {
        let service = hyper_util::service::TowerToHyperService::new(self.router);
        let mut builder = hyper::server::conn::http1::Builder::new();
        builder
            .timer(hyper_util::rt::TokioTimer::new())
            .header_read_timeout(self.header_timeout);
        let conn = builder
            .serve_connection(hyper_util::rt::TokioIo::new(io), service)
            .with_upgrades();
        let mut conn = std::pin::pin!(conn);
        let mut stopping = std::pin::pin!(wait(self.stop));
        tokio::select! {
            _ = conn.as_mut() => {}
            () = &mut stopping => {
                conn.as_mut().graceful_shutdown();
                let _ = conn.as_mut().await;
            }
        }
    }
}

async fn wait(mut rx: watch::Receiver<bool>) {
    while !*rx.borrow() {
        if rx.changed().await.is_err() {
            return;
        }
    }
}

async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        () = ctrl_c => {}
        () = term => {}
    }
}

/// `rigstream serve`: loads the configuration (exit 64 when invalid), runs the service, and
/// prints where it listens (one JSON line on stdout first, then a human summary).
pub fn main(args: &crate::config::ServeArgs) -> std::process::ExitCode {
    main_as("serve", args, None)
}

/// Makes a cluster role once the configuration is loaded, on the service's runtime.
pub type RoleFactory = Box<
    dyn FnOnce(
        &Config,
    ) -> std::pin::Pin<
        Box<dyn Future<Output = Result<Arc<dyn crate::role::Role>>> + Send>,
    >,
>;

/// [`main`] for `rigstream <command>`, in the role `role` makes (none: `serve`). A role
/// that cannot be made exits 64 for a configuration error, 70 otherwise.
pub fn main_as(
    command: &str,
    args: &crate::config::ServeArgs,
    role: Option<RoleFactory>,
) -> std::process::ExitCode {
    init_logging();
    let config = match Config::load(args) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("rigstream {command}: {e}");
            return std::process::ExitCode::from(64);
        }
    };
    let runtime = match tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
    {
        Ok(r) => r,
        Err(e) => {
            eprintln!("rigstream {command}: cannot start the runtime: {e}");
            return std::process::ExitCode::from(70);
        }
    };
    let data_dir = config.data_dir.clone();
    let tls = config.tls.is_some();
    let r = runtime.block_on(async move {
        let role = match role {
            Some(make) => Some(make(&config).await?),
            None => None,
        };
        serve_as(config, role, move |a, admin| {
            print_listening(a, admin, tls, &data_dir);
        })
        .await
    });
    match r {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e @ ServiceError::Config(_)) => {
            eprintln!("rigstream {command}: {e}");
            std::process::ExitCode::from(64)
        }
        Err(e) => {
            eprintln!("rigstream {command}: {e}");
            std::process::ExitCode::from(70)
        }
    }
}

/// Logs on stderr: filtered by `RIGSTREAM_LOG` (an `EnvFilter` directive such as `info` or
/// `rigstream_service=debug,info`; default `info`), one JSON object per line when
/// `RIGSTREAM_LOG_FORMAT=json`, and ANSI colours only when stderr is a terminal.
fn init_logging() {
    use std::io::IsTerminal;
    let filter = tracing_subscriber::EnvFilter::try_from_env(crate::config::ENV_LOG)
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let json = std::env::var(crate::config::ENV_LOG_FORMAT).is_ok_and(|v| v == "json");
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr);
    let _ = if json {
        builder.json().try_init()
    } else {
        builder
            .with_ansi(std::io::stderr().is_terminal())
            .try_init()
    };
}

/// Where the service listens: one JSON line on stdout, then a human summary.
fn print_listening(a: &Addresses, admin: Option<&str>, tls: bool, data_dir: &std::path::Path) {
    use std::io::Write;
    let line = serde_json::json!({
        "event": "listening",
        "http": a.http.to_string(),
        "grpc": a.grpc.to_string(),
        "metrics": a.metrics.map(|m| m.to_string()),
        "admin_token": admin,
    });
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{line}");
    let scheme = if tls { "https" } else { "http" };
    let _ = writeln!(
        out,
        "rigstream: HTTP + WebSocket  {scheme}://{}/  (JSON API under /v1/)",
        a.http
    );
    let _ = writeln!(
        out,
        "rigstream: gRPC              {}  (reflection and health on)",
        a.grpc
    );
    let _ = writeln!(
        out,
        "rigstream: metrics           {scheme}://{}/metrics",
        a.metrics.unwrap_or(a.http)
    );
    let token_file = data_dir.join("admin-token");
    // A wildcard listen address is reachable on loopback; the viewer link names that.
    let host = if a.http.ip().is_unspecified() {
        std::net::SocketAddr::new(std::net::Ipv4Addr::LOCALHOST.into(), a.http.port())
    } else {
        a.http
    };
    match admin {
        Some(t) => {
            let _ = writeln!(
                out,
                "rigstream: first start: admin token (shown once, also in {}): {t}",
                token_file.display()
            );
            let _ = writeln!(
                out,
                "rigstream: viewer            {scheme}://{host}/viewer/#token={t}"
            );
        }
        None => {
            let _ = writeln!(
                out,
                "rigstream: admin token of the first start: {}",
                token_file.display()
            );
            let _ = writeln!(
                out,
                "rigstream: viewer            {scheme}://{host}/viewer/#token=$(cat {})",
                token_file.display()
            );
        }
    }
    let _ = out.flush();
}

/// Keeps `Arc<App>` nameable for tests that embed the service.
pub type SharedApp = Arc<App>;
