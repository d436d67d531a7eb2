//! [`BoneMap`]: which joint of a skeleton plays each humanoid bone, from names and structure.
//! The hands, feet, hips and head are found by name (the CMU Motionbuilder, 3ds Max and Daz
//! BVH flavours, ACCAD, Mixamo's `mixamorig:` names, and the glTF sample rigs CesiumMan and
//! RiggedFigure); each limb's upper joints are the hand's or foot's parent and grandparent,
//! the chest is where the arms meet, and the spine and neck are the joints next to the hips
//! and the chest on the path between them and the head. An override map (humanoid bone →
//! joint name) takes precedence over all of it.

use std::collections::BTreeMap;

use rigstream_anim::Skeleton;

use crate::MocapError;

/// The humanoid bones, by the names override files use (those of Unity's and VRM's humanoid).
pub const BONES: [&str; 21] = [
    "Hips",
    "Spine",
    "Chest",
    "Neck",
    "Head",
    "LeftUpperLeg",
    "LeftLowerLeg",
    "LeftFoot",
    "LeftToes",
    "RightUpperLeg",
    "RightLowerLeg",
    "RightFoot",
    "RightToes",
    "LeftShoulder",
    "LeftUpperArm",
    "LeftLowerArm",
    "LeftHand",
    "RightShoulder",
    "RightUpperArm",
    "RightLowerArm",
    "RightHand",
];

/// Bones a retarget cannot do without.
pub const REQUIRED: [&str; 15] = [
    "Hips",
    "Chest",
    "Head",
    "LeftUpperLeg",
    "LeftLowerLeg",
    "LeftFoot",
    "RightUpperLeg",
    "RightLowerLeg",
    "RightFoot",
    "LeftUpperArm",
    "LeftLowerArm",
    "LeftHand",
    "RightUpperArm",
    "RightLowerArm",
    "RightHand",
];

/// Names (lower case, letters and digits only, prefixes such as `mixamorig:` dropped) that
/// mark the joints found by name, in order of preference.
const NAMES: [(&str, &[&str]); 6] = [
    (
        "Hips",
        &[
            "hips",
            "hip",
            "pelvis",
            "skeletontorsojoint1",
            "torsojoint1",
        ],
    ),
    ("Head", &["head", "skeletonneckjoint2", "neckjoint2"]),
    (
        "LeftFoot",
        &["leftfoot", "leftankle", "lfoot", "legjointl3", "footl"],
    ),
    (
        "RightFoot",
        &["rightfoot", "rightankle", "rfoot", "legjointr3", "footr"],
    ),
    (
        "LeftHand",
        &[
            "lefthand",
            "leftwrist",
            "lhand",
            "armjointl3",
            "skeletonarmjointl2",
            "handl",
        ],
    ),
    (
        "RightHand",
        &[
            "righthand",
            "rightwrist",
            "rhand",
            "armjointr3",
            "skeletonarmjointr3",
            "handr",
        ],
    ),
];

/// A skeleton's joints for the humanoid bones it has.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BoneMap {
    /// Joint index by humanoid bone name.
    pub joints: BTreeMap<&'static str, usize>,
}

/// `name` lower-cased, letters and digits only, with a namespace prefix (`mixamorig:`,
/// `mixamorig_`, `Armature|`) dropped.
fn normalised(name: &str) -> String {
    let tail = name.rsplit([':', '|']).next().unwrap_or(name);
    let tail = tail.strip_prefix("mixamorig_").unwrap_or(tail);
    tail.chars()
        .filter(char::is_ascii_alphanumeric)
        .map(|c| c.to_ascii_lowercase())
        .collect()
}

impl BoneMap {
    /// The map of `skeleton`, with `overrides` (humanoid bone → joint name) first.
    ///
    /// # Errors
    /// [`MocapError::UnknownJoint`] for an override naming no joint or no humanoid bone;
    /// [`MocapError::Unmappable`] listing the required bones that could not be found.
    pub fn new(
        skeleton: &Skeleton,
        overrides: &BTreeMap<String, String>,
    ) -> Result<Self, MocapError> {
        let mut joints = BTreeMap::new();
        for (bone, joint) in overrides {
            let Some(&b) = BONES.iter().find(|b| **b == bone.as_str()) else {
                return Err(MocapError::UnknownJoint {
                    parameter: format!(
                        "bone map: `{bone}` is not a humanoid bone ({})",
                        BONES.join(", ")
                    ),
                    joint: joint.clone(),
                });
            };
            let j = skeleton
                .find(joint)
                .ok_or_else(|| MocapError::UnknownJoint {
                    parameter: format!("bone map `{bone}`"),
                    joint: joint.clone(),
                })?;
            joints.insert(b, j);
        }
        let names: Vec<String> = skeleton.names().iter().map(|n| normalised(n)).collect();
        for (bone, aliases) in NAMES {
            if joints.contains_key(bone) {
                continue;
            }
            if let Some(j) = aliases
                .iter()
                .find_map(|a| names.iter().position(|n| n == a))
            {
                joints.insert(bone, j);
            }
        }
        let mut map = Self { joints };
        map.limbs(skeleton);
        map.torso(skeleton);
        let mut seen = BTreeMap::new();
        for (&bone, &j) in &map.joints {
            if let Some(other) = seen.insert(j, bone) {
                return Err(MocapError::UnknownJoint {
                    parameter: format!(
                        "bone map: `{other}` and `{bone}` are both mapped to one joint; map each humanoid bone to its own joint"
                    ),
                    joint: skeleton.names()[j].clone(),
                });
            }
        }
        let missing: Vec<String> = REQUIRED
            .iter()
            .filter(|b| !map.joints.contains_key(**b))
            .map(|b| b.to_string())
            .collect();
        if !missing.is_empty() {
            return Err(MocapError::Unmappable {
                missing,
                joints: skeleton.names().to_vec(),
            });
        }
        Ok(map)
    }

    /// The feet of `skeleton` found by name alone (no other bone needed): what foot locking
    /// holds when it is not told which joints.
    pub fn feet(skeleton: &Skeleton) -> Vec<usize> {
        Self::ends(skeleton, "Foot")
    }

    /// The hands of `skeleton` found by name alone: what hand locking holds when it is not
    /// told which joints.
    pub fn hands(skeleton: &Skeleton) -> Vec<usize> {
        Self::ends(skeleton, "Hand")
    }

    /// The joints playing the humanoid bones whose name ends with `end`, by name.
    fn ends(skeleton: &Skeleton, end: &str) -> Vec<usize> {
        let names: Vec<String> = skeleton.names().iter().map(|n| normalised(n)).collect();
        NAMES
            .iter()
            .filter(|(bone, _)| bone.ends_with(end))
            .filter_map(|(_, aliases)| {
                aliases
                    .iter()
                    .find_map(|a| names.iter().position(|n| n == a))
            })
            .collect()
    }

    /// The joint of `bone`, if mapped.
    pub fn get(&self, bone: &str) -> Option<usize> {
        self.joints.get(bone).copied()
    }

    /// Each limb's upper joints from its hand or foot: the parent and grandparent, the
    /// clavicle above them unless that is where both arms meet; a foot's first child is its toes.
    fn limbs(&mut self, sk: &Skeleton) {
        let up = |j: Option<usize>| j.and_then(|j| sk.parent(j));
        for side in ["Left", "Right"] {
            let foot = self.get(&format!("{side}Foot"));
            let lower = self.get(&format!("{side}LowerLeg")).or(up(foot));
            let upper = self.get(&format!("{side}UpperLeg")).or(up(lower));
            let toes = self.get(&format!("{side}Toes")).or_else(|| {
                foot.and_then(|f| (0..sk.joint_count()).find(|&c| sk.parent(c) == Some(f)))
            });
            let hand = self.get(&format!("{side}Hand"));
            let lower_arm = self.get(&format!("{side}LowerArm")).or(up(hand));
            let upper_arm = self.get(&format!("{side}UpperArm")).or(up(lower_arm));
            for (bone, j) in [
                ("LowerLeg", lower),
                ("UpperLeg", upper),
                ("Toes", toes),
                ("LowerArm", lower_arm),
                ("UpperArm", upper_arm),
            ] {
                if let (Some(j), Some(b)) =
                    (j, BONES.iter().find(|b| **b == format!("{side}{bone}")))
                {
                    self.joints.entry(b).or_insert(j);
                }
            }
        }
    }

    /// The chest where the upper arms' paths to the root meet; clavicles between it and the
    /// upper arms; the spine next to the hips and the neck next to the chest on the way up.
    fn torso(&mut self, sk: &Skeleton) {
        let ancestors = |j: usize| {
            let mut out = vec![j];
            while let Some(p) = sk.parent(*out.last().unwrap_or(&j)) {
                out.push(p);
            }
            out
        };
        let (Some(la), Some(ra)) = (self.get("LeftUpperArm"), self.get("RightUpperArm")) else {
            return;
        };
        let right = ancestors(ra);
        let Some(chest) = ancestors(la).into_iter().find(|j| right.contains(j)) else {
            return;
        };
        self.joints.entry("Chest").or_insert(chest);
        let chest = self.get("Chest").unwrap_or(chest);
        for (side, arm) in [("LeftShoulder", la), ("RightShoulder", ra)] {
            if let Some(p) = sk.parent(arm).filter(|&p| p != chest) {
                self.joints.entry(side).or_insert(p);
            }
        }
        // The joint below `top` on the path up from `from`, if there is one between them.
        let next_below = |from: usize, top: usize| -> Option<usize> {
            let path = ancestors(from);
            let k = path.iter().position(|&j| j == top)?;
            (k >= 2).then(|| path[k - 1])
        };
        if let Some(spine) = self.get("Hips").and_then(|hips| next_below(chest, hips)) {
            self.joints.entry("Spine").or_insert(spine);
        }
        if let Some(neck) = self.get("Head").and_then(|head| next_below(head, chest)) {
            self.joints.entry("Neck").or_insert(neck);
        }
    }
}
