//! rigstream's ragdolls (thesis 2.5): a character as rigid bodies linked by limited joints,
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

pub mod bench;
mod error;
pub mod profile;
pub mod ragdoll_def;
pub mod ragdoll_world;

pub use error::PhysicsError;
pub use profile::{JointLimits, Overrides, Role, Side};
pub use ragdoll_def::{BodyDef, RagdollDef, RigInput};
pub use ragdoll_world::{Impact, PhysicsConfig, Ragdoll, RagdollWorld, SceneCollider};
