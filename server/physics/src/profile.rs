//! The humanoid profile: which joints of a rig get a rigid body, what part of the body each
//! one is, how far its joint may turn, how thick and heavy it is.
//!
//! Rigs are recognised by structure and joint names together, so the CMU/cgspeed
//! (Motionbuilder, 3dsMax and Daz flavours), ACCAD, Mixamo-style and glTF sample rigs all
//! map without a table per rig: the pelvis is the first joint with three or more children,
//! the legs are its two lowest subtrees, the spine runs up to the next branching (the chest),
//! the neck is the chest's highest child and the arms its other long children. In each limb
//! the two longest consecutive bones are the upper and lower limb, the next one the hand or
//! foot; bones before them (clavicles, CMU's `LHipJoint`, Daz's `rButtock`) merge into the
//! torso body at the branching and bones after them (fingers, toes) into the hand or foot.
//! Left and right come from the names (`Left…`, `l…`, `…_L_…`), else from the side of the
//! body. Anything else (a tail, an unknown rig) gets generic bodies and limits.
//! [`Overrides`] change any of it per asset.

use crate::error::PhysicsError;
use std::collections::BTreeMap;

/// What part of the body a rigid body is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// The pelvis (the ragdoll's root body).
    Pelvis,
    /// The lower spine / abdomen.
    Spine,
    /// The chest (the spine's branching, clavicles merged in).
    Chest,
    /// Neck and head as one body.
    Head,
    /// Upper arm.
    UpperArm,
    /// Forearm.
    Forearm,
    /// Hand (fingers merged in).
    Hand,
    /// Thigh.
    Thigh,
    /// Shin.
    Shin,
    /// Foot (toes merged in).
    Foot,
    /// Anything else (a tail, an unrecognised rig).
    Other,
}

impl Role {
    /// Every role, in table order.
    pub const ALL: [Role; 11] = [
        Role::Pelvis,
        Role::Spine,
        Role::Chest,
        Role::Head,
        Role::UpperArm,
        Role::Forearm,
        Role::Hand,
        Role::Thigh,
        Role::Shin,
        Role::Foot,
        Role::Other,
    ];

    /// The role's default joint (to its parent body).
    pub fn default_joint(self) -> JointLimits {
        let sph = |twist: f32, swing: f32| JointLimits::Spherical {
            twist_deg: [-twist, twist],
            swing_deg: swing,
        };
        match self {
            Role::Pelvis => JointLimits::Free,
            Role::Spine | Role::Chest => sph(20.0, 30.0),
            Role::Head => sph(50.0, 40.0),
            Role::UpperArm => sph(60.0, 80.0),
            Role::Forearm => JointLimits::Revolute {
                limits_deg: [-5.0, 145.0],
            },
            Role::Hand => sph(40.0, 60.0),
            Role::Thigh => sph(40.0, 70.0),
            Role::Shin => JointLimits::Revolute {
                limits_deg: [-5.0, 145.0],
            },
            Role::Foot => sph(25.0, 45.0),
            Role::Other => sph(30.0, 45.0),
        }
    }

    /// The part's share of the body mass (segment fractions after Winter, *Biomechanics and
    /// Motor Control of Human Movement*, 2009).
    pub fn mass_fraction(self) -> f32 {
        match self {
            Role::Pelvis => 0.142,
            Role::Spine => 0.139,
            Role::Chest => 0.216,
            Role::Head => 0.081,
            Role::UpperArm => 0.028,
            Role::Forearm => 0.016,
            Role::Hand => 0.006,
            Role::Thigh => 0.100,
            Role::Shin => 0.0465,
            Role::Foot => 0.0145,
            Role::Other => 0.02,
        }
    }

    /// Default capsule radius as a fraction of the rig's size, when there is no mesh.
    pub fn radius_fraction(self) -> f32 {
        match self {
            Role::Pelvis => 0.075,
            Role::Spine => 0.07,
            Role::Chest => 0.085,
            Role::Head => 0.055,
            Role::UpperArm => 0.03,
            Role::Forearm | Role::Hand => 0.025,
            Role::Thigh => 0.05,
            Role::Shin => 0.04,
            Role::Foot => 0.03,
            Role::Other => 0.025,
        }
    }
}

/// A joint between a body and its parent body, in degrees, in the joint frame (x along the
/// child bone) centred on the build pose, or on the clips' mean pose when the asset has
/// clips. A ball joint limits the swing of the bone to a cone and its twist about itself; a
/// revolute joint turns about its hinge only, positive bending the limb the way it bends
/// (knees back, elbows forward).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum JointLimits {
    /// No joint (the root body).
    Free,
    /// Ball joint: a swing cone and a twist range.
    Spherical {
        /// Twist about the bone, [min, max].
        twist_deg: [f32; 2],
        /// Half-angle of the swing cone the bone stays in.
        swing_deg: f32,
    },
    /// Hinge with an angle range.
    Revolute {
        /// [min, max]; positive bends the limb.
        limits_deg: [f32; 2],
    },
    /// Welded to the parent body.
    Fixed,
}

/// Per-asset changes to what the profile decides (a scenario's `ragdoll` table, or a file).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Overrides {
    /// Total body mass in kg (default 70).
    #[serde(default)]
    pub mass_kg: Option<f32>,
    /// Joints to merge into their parent's body (by joint name).
    #[serde(default)]
    pub merge: Vec<String>,
    /// Joints that get their own body even where the profile would merge them.
    #[serde(default)]
    pub split: Vec<String>,
    /// Joint limits by the body's lead joint name.
    #[serde(default)]
    pub joints: BTreeMap<String, JointLimits>,
    /// Capsule radius in metres by the body's lead joint name.
    #[serde(default)]
    pub radius_m: BTreeMap<String, f32>,
    /// Soft limits: (natural frequency in Hz, damping ratio) of the limit springs; hard
    /// limits when absent.
    #[serde(default)]
    pub soft_limits: Option<[f32; 2]>,
}

/// The most entries of each override list or table (`merge`, `split`, `joints`, `radius_m`).
pub const MAX_OVERRIDE_ENTRIES: usize = 512;
/// The longest joint name an override gives, bytes.
pub const MAX_OVERRIDE_NAME_BYTES: usize = 256;
/// The heaviest ragdoll, kg.
pub const MAX_MASS_KG: f32 = 10_000.0;
/// The thickest capsule, metres.
pub const MAX_RADIUS_M: f32 = 10.0;

impl Overrides {
    /// Checks every field before a ragdoll is built from them: the mass and radii finite,
    /// above 0 and capped, joint limits finite, in order and within a turn (a swing within
    /// 0..=180°), soft limits a positive frequency and a non-negative damping ratio, and the
    /// lists, tables and names within their caps.
    ///
    /// # Errors
    /// [`PhysicsError::BadOverride`] naming the first field that is wrong
    /// (`joints.LeftLeg.limits_deg`).
    pub fn validate(&self) -> Result<(), PhysicsError> {
        let bad =
            |field: String, message: String| Err(PhysicsError::BadOverride { field, message });
        if let Some(m) = self.mass_kg
            && !(m.is_finite() && m > 0.0 && m <= MAX_MASS_KG)
        {
            return bad(
                "mass_kg".into(),
                format!("must be finite, more than 0 and at most {MAX_MASS_KG} kg, got {m}"),
            );
        }
        for (field, names) in [("merge", &self.merge), ("split", &self.split)] {
            check_names(field, names.iter())?;
        }
        check_names("joints", self.joints.keys())?;
        check_names("radius_m", self.radius_m.keys())?;
        for (name, r) in &self.radius_m {
            if !(r.is_finite() && *r > 0.0 && *r <= MAX_RADIUS_M) {
                return bad(
                    format!("radius_m.{name}"),
                    format!("must be finite, more than 0 and at most {MAX_RADIUS_M} m, got {r}"),
                );
            }
        }
        for (name, limits) in &self.joints {
            match limits {
                JointLimits::Spherical {
                    twist_deg,
                    swing_deg,
                } => {
                    check_range(&format!("joints.{name}.twist_deg"), *twist_deg)?;
                    if !(swing_deg.is_finite() && (0.0..=180.0).contains(swing_deg)) {
                        return bad(
                            format!("joints.{name}.swing_deg"),
                            format!("must be finite and within 0..=180 degrees, got {swing_deg}"),
                        );
                    }
                }
                JointLimits::Revolute { limits_deg } => {
                    check_range(&format!("joints.{name}.limits_deg"), *limits_deg)?;
                }
                JointLimits::Free | JointLimits::Fixed => {}
            }
        }
        if let Some([hz, ratio]) = self.soft_limits
            && !(hz.is_finite()
                && hz > 0.0
                && hz <= 1_000.0
                && ratio.is_finite()
                && (0.0..=100.0).contains(&ratio))
        {
            return bad(
                "soft_limits".into(),
                format!(
                    "must be [frequency more than 0 and at most 1000 Hz, damping ratio 0..=100], got [{hz}, {ratio}]"
                ),
            );
        }
        Ok(())
    }
}

/// A list or table of joint names within [`MAX_OVERRIDE_ENTRIES`] and
/// [`MAX_OVERRIDE_NAME_BYTES`].
fn check_names<'a>(
    field: &str,
    names: impl ExactSizeIterator<Item = &'a String>,
) -> Result<(), PhysicsError> {
    let n = names.len();
    if n > MAX_OVERRIDE_ENTRIES {
        return Err(PhysicsError::BadOverride {
            field: field.into(),
            message: format!("has {n} entries; at most {MAX_OVERRIDE_ENTRIES}"),
        });
    }
    for name in names {
        if name.len() > MAX_OVERRIDE_NAME_BYTES {
            return Err(PhysicsError::BadOverride {
                field: field.into(),
                message: format!(
                    "names a joint of {} bytes; names are at most {MAX_OVERRIDE_NAME_BYTES}",
                    name.len()
                ),
            });
        }
    }
    Ok(())
}

/// A [min, max] limit in degrees: finite, min ≤ max, both within ±180.
fn check_range(field: &str, [lo, hi]: [f32; 2]) -> Result<(), PhysicsError> {
    let ok = lo.is_finite() && hi.is_finite() && lo <= hi && lo >= -180.0 && hi <= 180.0;
    if ok {
        return Ok(());
    }
    Err(PhysicsError::BadOverride {
        field: field.into(),
        message: format!(
            "must be [min, max] degrees, finite, min at most max, within ±180, got [{lo}, {hi}]"
        ),
    })
}

/// Which side of the body a joint's name says it is on, if any.
pub fn side_of(name: &str) -> Option<Side> {
    let lower = name.to_ascii_lowercase();
    let stripped = lower.rsplit([':', '|']).next().unwrap_or(&lower);
    if stripped.contains("left") {
        return Some(Side::Left);
    }
    if stripped.contains("right") {
        return Some(Side::Right);
    }
    // `lShldr`, `LHipJoint`, `rThigh`: a lone l/r before an upper-case letter.
    let raw = name.rsplit([':', '|']).next().unwrap_or(name);
    let b = raw.as_bytes();
    if b.len() > 1 && b[1].is_ascii_uppercase() {
        match b[0] {
            b'l' | b'L' => return Some(Side::Left),
            b'r' | b'R' => return Some(Side::Right),
            _ => {}
        }
    }
    // `arm_joint_L_2`, `leg_L`, `hand.l`, `l_arm`.
    let tokens: Vec<&str> = stripped
        .split(|c: char| !c.is_ascii_alphanumeric())
        .filter(|t| !t.is_empty())
        .collect();
    if tokens.contains(&"l") {
        return Some(Side::Left);
    }
    if tokens.contains(&"r") {
        return Some(Side::Right);
    }
    None
}

/// Left or right.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Side {
    /// The character's left.
    Left,
    /// The character's right.
    Right,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sides_from_common_rig_names() {
        for (n, s) in [
            ("LeftUpLeg", Some(Side::Left)),
            ("mixamorig:RightForeArm", Some(Side::Right)),
            ("lShldr", Some(Side::Left)),
            ("rThigh", Some(Side::Right)),
            ("LHipJoint", Some(Side::Left)),
            ("Skeleton_arm_joint_L__4_", Some(Side::Left)),
            ("leg_joint_R_2", Some(Side::Right)),
            ("b_LeftLeg01_015", Some(Side::Left)),
            ("Hips", None),
            ("lowerback", None),
            ("Neck1", None),
            ("RThumb", Some(Side::Right)),
        ] {
            assert_eq!(side_of(n), s, "{n}");
        }
    }
}
