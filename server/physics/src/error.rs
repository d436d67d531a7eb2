//! The physics crate's error type.

/// What went wrong building or driving a ragdoll; each variant says how to fix it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PhysicsError {
    /// The rig cannot carry a ragdoll.
    #[error("cannot build a ragdoll for this rig: {0}")]
    Rig(String),
    /// A joint name that the skeleton does not have.
    #[error("ragdoll: no joint named `{0}` in the skeleton; use one of the asset's joint names")]
    UnknownJoint(String),
    /// A joint index past the skeleton.
    #[error("ragdoll: joint {index} does not exist (the skeleton has {count} joints)")]
    JointOutOfRange {
        /// The index given.
        index: usize,
        /// Joints in the skeleton.
        count: usize,
    },
    /// The joint is not part of any body (above the ragdoll's root).
    #[error(
        "ragdoll: joint `{0}` is above the ragdoll's root body; pick a joint at or below the pelvis"
    )]
    NoBody(String),
    /// A bone that is animated (kinematic) was pushed.
    #[error(
        "ragdoll: bone `{0}` is animated, so an impulse cannot move it; switch the character (or that subtree) to ragdoll, partial or powered first"
    )]
    NotSimulated(String),
    /// A bad number (NaN, infinite, negative where it must not be, out of range).
    #[error("ragdoll: {what} must be {expect}, got {value}")]
    BadValue {
        /// What the number is.
        what: &'static str,
        /// What it must be.
        expect: &'static str,
        /// What was given.
        value: f32,
    },
    /// A ragdoll override out of its range (`Overrides::validate`): fix the field named.
    #[error("ragdoll overrides: `{field}` {message}")]
    BadOverride {
        /// The field, as the overrides spell it (`joints.LeftLeg.limits_deg`).
        field: String,
        /// What it must be, and what it is.
        message: String,
    },
    /// A saved physics state that does not fit.
    #[error("ragdoll: saved physics state does not fit: {0}; save it again from this version")]
    State(String),
}

/// Checks that `value` is finite.
pub(crate) fn finite(what: &'static str, value: f32) -> Result<f32, PhysicsError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(PhysicsError::BadValue {
            what,
            expect: "finite",
            value,
        })
    }
}

/// Checks that `value` is finite and ≥ 0.
pub(crate) fn non_negative(what: &'static str, value: f32) -> Result<f32, PhysicsError> {
    if value.is_finite() && value >= 0.0 {
        Ok(value)
    } else {
        Err(PhysicsError::BadValue {
            what,
            expect: "finite and ≥ 0",
            value,
        })
    }
}
