//! Live pushes on a scene: [`Sim::check_live`] holds a push message to the character's
//! skeleton and the sample numbers so far before it is accepted, and [`Sim::live`] schedules
//! its start and samples at the next tick (live and in replay alike).

use rigstream_anim::glam::{Quat, Vec3};
use rigstream_mocap::LiveFilterSpec;
use rigstream_proto::v1 as pb;
use rigstream_sim::CharacterAsset;
use rigstream_sim::live::{LiveCommand, LiveSample};

use super::sim::Sim;
use crate::error::{Result, ServiceError};

/// The most samples one push message may carry.
pub const MAX_SAMPLES_PER_MESSAGE: usize = 16;

fn bad(m: String) -> ServiceError {
    ServiceError::InvalidArgument(m)
}

/// A push stream's `start` as the world's command: its filter (defaults filled in), rate
/// and root joint, each checked.
fn start_command(asset: &CharacterAsset, s: &pb::LiveStart) -> Result<LiveCommand> {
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
        root: u16::try_from(root)
            .map_err(|_| bad("start.root_joint: joint index past 65535".into()))?,
    })
}

/// One pushed sample checked against a skeleton of `joints` joints (`i`: its place in the
/// message, for the error).
fn sample(i: usize, s: &pb::LiveSample, joints: usize) -> Result<LiveSample> {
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
    if let Some(j) = rotations.iter().position(|q| q.length() <= 1e-6) {
        return Err(bad(format!(
            "samples[{i}]: joint {j}'s rotation is zero; send a unit quaternion"
        )));
    }
    let root_translation = match s.root_translation.as_slice() {
        [] => None,
        [x, y, z] if [x, y, z].iter().all(|v| v.is_finite()) => Some(Vec3::new(*x, *y, *z)),
        [_, _, _] => {
            return Err(bad(format!("samples[{i}].root_translation is not finite")));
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

impl Sim {
    /// What a push message must pass before it is accepted: the character exists, the
    /// message carries at most [`MAX_SAMPLES_PER_MESSAGE`] samples, a `start` is valid, the
    /// character has a live take (this message's `start` or an earlier one), and each sample
    /// fits the skeleton, is finite and is numbered above the last.
    pub(super) fn check_live(&self, req: &pb::PushPosesRequest) -> Result<()> {
        let asset = self.character_asset(req.character_id)?;
        if req.samples.len() > MAX_SAMPLES_PER_MESSAGE {
            return Err(ServiceError::TooLarge(format!(
                "{} samples in one push message; the limit is {MAX_SAMPLES_PER_MESSAGE}",
                req.samples.len()
            )));
        }
        let mut last = match &req.start {
            Some(s) => {
                start_command(&asset, s)?;
                Some(0)
            }
            None => self
                .runner
                .scenario
                .world
                .live_sequence_scheduled(req.character_id as u32),
        };
        let joints = asset.skeleton.joint_count();
        for (i, s) in req.samples.iter().enumerate() {
            let Some(prev) = last else {
                return Err(ServiceError::FailedPrecondition(format!(
                    "character {} has no live take: a push stream's first message starts \
                     one (`start`)",
                    req.character_id
                )));
            };
            if s.sequence <= prev {
                return Err(bad(format!(
                    "samples[{i}].sequence {} is not after {prev}, the character's last sample",
                    s.sequence
                )));
            }
            sample(i, s, joints)?;
            last = Some(s.sequence);
        }
        Ok(())
    }

    /// Schedules a push message's start and samples at the next tick; returns that tick.
    pub(super) fn live(&mut self, req: &pb::PushPosesRequest) -> Result<u64> {
        let asset = self.character_asset(req.character_id)?;
        let at = self.tick() + 1;
        let id = req.character_id as u32;
        let mut commands = Vec::with_capacity(req.samples.len() + 1);
        if let Some(s) = &req.start {
            commands.push(start_command(&asset, s)?);
        }
        let joints = asset.skeleton.joint_count();
        for (i, s) in req.samples.iter().enumerate() {
            commands.push(LiveCommand::Sample(sample(i, s, joints)?));
        }
        let world = &mut self.runner.scenario.world;
        for c in commands {
            world
                .schedule_live(at, id, c)
                .map_err(|e| ServiceError::Internal(e.to_string()))?;
        }
        Ok(at)
    }
}

/// Every character driven by a live take, with the sample its pose shows.
pub(super) fn live_marks(world: &rigstream_sim::World) -> Vec<pb::LiveMark> {
    world
        .characters()
        .iter()
        .filter_map(|c| {
            let l = c.live.as_ref()?;
            Some(pb::LiveMark {
                character_id: u64::from(c.id),
                sequence: l.sequence,
                sent_unix_ns: l.sent_unix_ns,
            })
        })
        .collect()
}
