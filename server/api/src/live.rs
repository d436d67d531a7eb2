//! A live push's start and samples from the wire, checked against the character's
//! skeleton: the filter's parameters and rate, the root joint, each sample's rotation count,
//! finiteness and non-zero rotations.

use rigstream_anim::glam::{Quat, Vec3};
use rigstream_proto::v1 as pb;
use rigstream_sim::CharacterAsset;
use rigstream_sim::live::{LiveCommand, LiveFilterSpec, LiveSample, unit_rotation};

use crate::MAX_POSITION_M;

use crate::ApiError;
use crate::error::bad;

/// The most samples one push message may carry.
pub const MAX_SAMPLES_PER_MESSAGE: usize = 16;

/// A push stream's `start` as the world's command: its filter (defaults filled in), rate
/// and root joint, each checked.
pub fn live_start(asset: &CharacterAsset, s: &pb::LiveStart) -> Result<LiveCommand, ApiError> {
    use pb::live_filter::Kind;
    let filter = match s.filter.as_ref().and_then(|f| f.kind.as_ref()) {
        None => LiveFilterSpec::None,
        Some(Kind::Butterworth(b)) => LiveFilterSpec::Butterworth {
            cutoff_hz: f64::from(b.cutoff_hz),
            order: if b.order == 0 { 2 } else { b.order },
        },
        Some(Kind::OneEuro(o)) => LiveFilterSpec::OneEuro {
            min_cutoff_hz: if o.min_cutoff_hz == 0.0 {
                1.0
            } else {
                f64::from(o.min_cutoff_hz)
            },
            beta: f64::from(o.beta),
        },
    };
    filter
        .check(f64::from(s.rate_hz))
        .map_err(|e| bad(format!("start.{e}")))?;
    let sk = &asset.skeleton;
    let root = if s.root_joint.is_empty() {
        0
    } else {
        sk.find(&s.root_joint).ok_or_else(|| {
            bad(format!(
                "start.root_joint: no joint `{}` in the character's skeleton",
                s.root_joint
            ))
        })?
    };
    Ok(LiveCommand::Start {
        filter,
        rate_hz: s.rate_hz,
        root: u16::try_from(root).map_err(|_| bad("start.root_joint: joint index past 65535"))?,
    })
}

/// One pushed sample as it was sent, unchecked: what a replay schedules for a sample that
/// [`live_sample`] accepted once (the world refuses, into its rejections, what no longer
/// fits; a replay never refuses what was acknowledged).
pub fn live_sample_as_sent(s: &pb::LiveSample) -> LiveSample {
    LiveSample {
        sequence: s.sequence,
        rotations: s
            .rotations
            .chunks_exact(4)
            .map(|q| Quat::from_xyzw(q[0], q[1], q[2], q[3]))
            .collect(),
        root_translation: match s.root_translation.as_slice() {
            [x, y, z] => Some(Vec3::new(*x, *y, *z)),
            _ => None,
        },
        sent_unix_ns: s.sent_unix_ns,
    }
}

/// One pushed sample checked against a skeleton of `joints` joints (`i`: its place in the
/// message, for the error).
pub fn live_sample(i: usize, s: &pb::LiveSample, joints: usize) -> Result<LiveSample, ApiError> {
    if s.rotations.len() != 4 * joints {
        return Err(bad(format!(
            "samples[{i}].rotations holds {} floats; the character's {joints} joints need {} \
             (x y z w each, in skeleton order)",
            s.rotations.len(),
            4 * joints
        )));
    }
    if let Some(k) = s.rotations.iter().position(|v| !v.is_finite()) {
        return Err(bad(format!(
            "samples[{i}].rotations[{k}] is {}: every value must be finite",
            s.rotations[k]
        )));
    }
    let rotations: Vec<Quat> = s
        .rotations
        .chunks_exact(4)
        .map(|q| Quat::from_xyzw(q[0], q[1], q[2], q[3]))
        .collect();
    if let Some(j) = rotations.iter().position(|q| unit_rotation(*q).is_none()) {
        return Err(bad(format!(
            "samples[{i}]: joint {j}'s rotation is zero or huge (its length must be within \
             1e-6..=1e6); send a unit quaternion"
        )));
    }
    let root_translation = match s.root_translation.as_slice() {
        [] => None,
        [x, y, z]
            if [x, y, z]
                .iter()
                .all(|v| v.is_finite() && v.abs() <= MAX_POSITION_M) =>
        {
            Some(Vec3::new(*x, *y, *z))
        }
        [_, _, _] => {
            return Err(bad(format!(
                "samples[{i}].root_translation must be finite and within ±{MAX_POSITION_M} m"
            )));
        }
        other => {
            return Err(bad(format!(
                "samples[{i}].root_translation holds {} floats; send 3 (x y z) or none",
                other.len()
            )));
        }
    };
    Ok(LiveSample {
        sequence: s.sequence,
        rotations,
        root_translation,
        sent_unix_ns: s.sent_unix_ns,
    })
}
