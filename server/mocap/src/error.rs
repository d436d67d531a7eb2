//! [`MocapError`], the crate's one error type.

use rigstream_anim::AnimError;

/// What can go wrong cleaning a take.
#[derive(Debug, thiserror::Error)]
pub enum MocapError {
    /// A filter parameter outside its range: set it within the range named.
    #[error("{parameter} = {value} is out of range: it must be {range}")]
    BadParameter {
        /// The parameter, as the filter stack names it (`filters[2].cutoff_hz`).
        parameter: String,
        /// The value given.
        value: f64,
        /// The accepted range, in words.
        range: String,
    },
    /// A joint name no joint of the take has: use one of the skeleton's names.
    #[error("{parameter}: no joint `{joint}` in the take's skeleton")]
    UnknownJoint {
        /// The parameter that named it.
        parameter: String,
        /// The name given.
        joint: String,
    },
    /// A take with too few frames for what was asked (a filter needs at least 2, a trim
    /// or loop range at least 2 inside the take): record a longer take or widen the range.
    #[error("{what}: the take has {frames} frames, it needs at least {needed}")]
    TooShort {
        /// What needed the frames.
        what: String,
        /// Frames there are.
        frames: usize,
        /// Frames needed.
        needed: usize,
    },
    /// A filter that needs the whole take (trim, loop) in a live stack: apply it offline.
    #[error(
        "{parameter}: a `{kind}` filter needs the whole take and cannot run live; apply it offline"
    )]
    OfflineOnly {
        /// Where the filter sits (`filters[1]`).
        parameter: String,
        /// The filter's kind.
        kind: &'static str,
    },
    /// A skeleton without some of the humanoid bones a retarget needs.
    #[error("the skeleton lacks the humanoid bones {}: name them in a bone map (an override file of humanoid bone → joint name, e.g. {{\"LeftFoot\": \"l_ankle\"}}); its joints are {}", missing.join(", "), joints.join(", "))]
    Unmappable {
        /// The required bones not found.
        missing: Vec<String>,
        /// The skeleton's joint names, to choose from.
        joints: Vec<String>,
    },
    /// Foot locking without `feet` on a skeleton none of whose joints is named as a foot.
    #[error(
        "{parameter}: no joint of the skeleton is named as a foot (LeftFoot, LeftAnkle, lFoot, leg_joint_L_3, …); list the ankle joints in `feet`"
    )]
    NoFeet {
        /// The filter's parameter (`filters[1].feet`).
        parameter: String,
    },
    /// Hand locking without `hands` on a skeleton none of whose joints is named as a hand.
    #[error(
        "{parameter}: no joint of the skeleton is named as a hand (LeftHand, LeftWrist, lHand, …); list the wrist joints in `hands`"
    )]
    NoHands {
        /// The filter's parameter (`filters[1].hands`).
        parameter: String,
    },
    /// The animation core refused the take (a clip that does not fit the skeleton, a
    /// non-finite value): fix the source clip.
    #[error(transparent)]
    Anim(#[from] AnimError),
}
