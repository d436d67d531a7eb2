//! rigstream's ragdolls: a character as rigid bodies linked by limited joints,
//! simulated with rapier3d and written back into the skeleton's pose, so skinning, the codec
//! and clients need nothing special.
//!
//! - [`RagdollDef::build`] makes the bodies from a skeleton and, when there is one, its skin
//!   (capsules fitted to the vertices each bone carries; bone lengths and a body-proportion
//!   table for BVH rigs), merges small bones into their parents, and limits each joint by
//!   the humanoid [`profile`].
//! - [`RagdollWorld`] is one scene's physics world: scene colliders, every character's
//!   ragdoll with each body either following the animation (kinematic) or simulated, joint
//!   motors for powered ragdolls, impulses, impact events, and write-back.
//!
//! The world is deterministic (rapier's `enhanced-determinism`) and its whole state
//! serialises with serde, so a scene snapshot restores it bit for bit. No I/O.
//!
//! # Layout
//! - `profile.rs`: the humanoid profile: roles from structure and joint names, default
//!   limits, segment mass fractions, per-asset [`Overrides`].
//! - `ragdoll_def.rs`: the builder ([`RagdollDef`]): bodies from skin vertices or bone
//!   lengths, small bones merged, hinges and limits fitted to the clips.
//! - `ragdoll_def/roles.rs`: the roles stage: which joints lead a body and what part of the
//!   body each is, from the joint tree's structure and names.
//! - `ragdoll_def/shapes.rs`: the shapes stage: a capsule per body, fitted to its skin
//!   vertices or laid along its bone.
//! - `ragdoll_def/limit_fit.rs`: the limit-fit stage: hinge axes and ball-joint limits
//!   fitted to what the clips do, at least the profile's range.
//! - `ragdoll_world.rs`: one scene's rapier world ([`RagdollWorld`]): scene colliders,
//!   kinematic and simulated bodies, motors, impulses, impact events, joint projection,
//!   write-back, serde snapshot.
//! - `bench.rs`: the ragdoll grid of `rigstream bench ragdoll` and the plain-rapier baseline
//!   it runs beside.
//! - `error.rs`: [`PhysicsError`], the crate's one error type.

pub mod bench;
mod error;
pub mod profile;
pub mod ragdoll_def;
pub mod ragdoll_world;

pub use error::PhysicsError;
pub use profile::{JointLimits, Overrides, Role, Side};
pub use ragdoll_def::{BodyDef, RagdollDef, RigInput};
pub use ragdoll_world::{Impact, PhysicsConfig, Ragdoll, RagdollWorld, SceneCollider};
