//! rigstream's server: scenes of simulated characters behind gRPC (tonic) and HTTP with
//! WebSocket streaming (axum); tenants and bearer tokens, a SQLite journal that makes every
//! acknowledged command survive a crash, limits, and Prometheus metrics.
//!
//! Data flows one way: the store and asset library feed scenes (`scene.rs`, one thread per
//! scene running the simulation and the codec), whose frames fan out to subscribers of both
//! transports (`grpc.rs`, `http.rs`). `app.rs` holds what both transports share.

pub mod app;
pub mod auth;
pub mod config;
pub mod convert;
pub mod error;
pub mod grpc;
pub mod http;
pub mod library;
pub mod metrics;
pub mod render;
pub mod scene;
pub mod server;
pub mod store;
pub mod tls;

pub use app::App;
pub use config::{Config, Limits, ServeArgs};
pub use error::ServiceError;
pub use server::{Addresses, main, serve};
