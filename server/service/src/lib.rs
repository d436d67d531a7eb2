//! rigstream's server: scenes of simulated characters behind gRPC (tonic) and HTTP with
//! WebSocket streaming (axum); tenants and bearer tokens, a SQLite journal that makes every
//! acknowledged command survive a crash, limits, and Prometheus metrics.
//!
//! Data flows one way: the store and asset library feed scenes (`scene/`, one thread per
//! scene running the simulation and the codec), whose frames fan out to subscribers of both
//! transports (`grpc.rs`, `http.rs`, `ws.rs`). `app.rs` holds what both transports share.
//!
//! # Layout
//! - `config.rs`: the configuration file, `RIGSTREAM_*` variables and flags; exit 64.
//! - `store.rs`: the store (`rigstream-store`: SQLite, or PostgreSQL with `--store-url`) as
//!   the service uses it, and helpers for ids, hashes and private files.
//! - `library.rs`: uploads validated and stored by hash, imported once.
//! - `scene/mod.rs`: one scene as a module by job; its files follow.
//! - `scene/handle.rs`: the `SceneHandle` the service holds, live `SceneInfo`, subscriptions
//!   and their `SubControl`, the close codes.
//! - `scene/ops.rs`: the journaled operations and their journal encoding.
//! - `scene/sim.rs`: the deterministic part of a scene: world, assets, saved state.
//! - `scene/finite.rs`: the state snapshot's check that every float is finite (JSON holds no NaN).
//! - `scene/execute.rs`: `Sim::execute`, one function per operation (live and in replay).
//! - `scene/lease.rs`: a scene's lease in a shared store, renewed by its thread; its epoch
//!   fences every write.
//! - `scene/live.rs`: live pushes held to the character's skeleton and sample numbers,
//!   then scheduled; the live marks each frame carries.
//! - `scene/assets.rs`: a scene's assets by `AssetId`: library import, codec chain source,
//!   saved-state name.
//! - `scene/actor.rs`: the scene thread: build (snapshot, journal replay), the real-time
//!   loop, acceptance and journaling of operations.
//! - `scene/subscriber.rs`: a subscriber's checked options, transport side and per-tick state.
//! - `scene/membership.rs`: which characters a subscriber streams; the chains they hold.
//! - `scene/fan_out.rs`: each tick's publication: events, membership, one encode per due
//!   chain, frames through bounded queues with backpressure and resync.
//! - `scene/viewers.rs`: viewer budgets: the grid of character spheres, each viewer's tier
//!   refresh and the members it chooses, measured costs, bytes recorded per viewer.
//! - `scene/tests.rs`: membership and fan-out on a real store and asset.
//! - `scene/view_tests.rs`: viewer budgets on a real crowd: budgets, grace, turning round,
//!   shared chains.
//! - `app.rs`: what both transports share: auth, tenancy, quotas, acknowledgement after
//!   commit.
//! - `auth.rs`: tokens, single-use tickets, rate limits.
//! - `admission.rs`: the uploads' bytes-in-flight budget; free memory given back after.
//! - `connections.rs`: connection caps per address and in total, the gRPC idle timeout.
//! - `error.rs`: the crate's error and its gRPC, HTTP and WebSocket close-code mappings.
//! - `grpc.rs`: tonic services (LiveService's push streams too), health and reflection.
//! - `ws_live.rs`: live pushes over WebSocket (`/v1/scenes/{id}/live`), one
//!   `PushPosesRequest` a message.
//! - `live.rs`: live takes' admission: a push stream's rate and scene, the tenants'
//!   journal-bytes quota.
//! - `grpc_gate.rs`: before tonic decodes: the token, one message within its limit and
//!   timeout, upload admission, decode errors as INVALID_ARGUMENT.
//! - `process_metrics.rs`: the process's own metrics (`process_*`) from `/proc/self`.
//! - `grpc_stream.rs`: StreamService served by hand, writing the scene's encoded messages as
//!   they are.
//! - `http.rs`: the axum JSON API, health, metrics and frame routes.
//! - `http_takes.rs`: the API's take routes: mocap bakes, markers, review rooms.
//! - `ws.rs`: the WebSocket pose stream: subscribe, reader task, writer loop, close.
//! - `markers.rs`: markers with notes on a take's timeline, stored with the take.
//! - `role.rs`: the hook a cluster role (`rigstream sim`, `rigstream edge`) gives the
//!   service: remote scenes, its own tasks, its readiness.
//! - `review.rs`: shared review rooms of takes: one driver's playhead relayed to the others.
//! - `metrics.rs`: Prometheus metrics.
//! - `mocap.rs`: `POST /v1/mocap/bake`: a take retargeted and filtered into a new BVH asset.
//! - `render.rs`: server-rendered frames on one GPU thread (assets uploaded once by hash,
//!   a bounded queue, 503 without a GPU).
//! - `convert.rs`: wire ↔ simulation types (`rigstream-api`'s, refusals as `ServiceError`).
//! - `server.rs`: listeners, HTTP/1.1 connections with their timeouts, the gRPC server's
//!   keepalive, signals, graceful shutdown.
//! - `tls.rs`: TLS for both listeners.

pub mod admission;
pub mod app;
pub mod auth;
pub mod config;
pub mod connections;
pub mod convert;
pub mod error;
pub mod grpc;
pub mod grpc_gate;
pub mod grpc_stream;
pub mod http;
pub mod http_takes;
pub mod library;
pub mod live;
pub mod markers;
pub mod metrics;
pub mod mocap;
pub mod process_metrics;
pub mod render;
pub mod review;
pub mod role;
pub mod scene;
pub mod server;
pub mod store;
pub mod tls;
pub mod ws;
pub mod ws_live;

pub use app::App;
pub use config::{Config, Limits, ServeArgs};
pub use error::ServiceError;
pub use server::{Addresses, RoleFactory, main, main_as, serve, serve_as};
