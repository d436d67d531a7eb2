//! rigstream beyond one machine. Two roles of the one `rigstream` binary share a PostgreSQL
//! store (`rigstream-store`) and a NATS cluster:
//! - **`rigstream sim`** ([`sim::SimRole`]) owns scenes: it holds each one's lease in the
//!   store, ticks it, journals its commands, and answers its calls on the bus; it takes a
//!   dead sim's scenes once their leases run out.
//! - **`rigstream edge`** ([`edge::EdgeRole`]) is stateless: auth, the control API,
//!   subscriptions and their queues, WebSocket and gRPC, exactly as `rigstream serve`
//!   answers them, with every scene a handle that reaches its owning sim over NATS.
//!
//! Nothing here is consensus or pub/sub of its own: ownership is the store's lease row
//! (fenced by its epoch), fan-out, request/reply and discovery are NATS subjects
//! ([`wire`]).
//!
//! # Layout
//! - `wire.rs`: the envelope between the tiers, its subjects, and what is dropped.
//! - `reply.rs`: a call's answer, the service's errors carried with their kind.
//! - `bus.rs`: the NATS connection and its readiness.
//! - `agones.rs`: a sim as an Agones GameServer (Ready, Health, the `scenes` counter).
//! - `sim.rs`: the sim role: placement, each scene's calls, subscription pumps.
//! - `edge.rs`: the edge role: remote scene handles and subscription relays.
//! - `roles.rs`: `rigstream sim` and `rigstream edge`: their flags and start.
//! - `error.rs`: [`ClusterError`].

pub mod agones;
pub mod bus;
pub mod edge;
mod error;
pub mod reply;
pub mod roles;
pub mod sim;
pub mod wire;

pub use error::ClusterError;
