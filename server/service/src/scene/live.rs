//! Live pushes on a scene: [`Sim::check_live`] holds a push message to the character's
//! skeleton and the sample numbers so far before it is accepted, and [`Sim::live`] schedules
//! its start and samples at the next tick (live and in replay alike).

use rigstream_api::{MAX_SAMPLES_PER_MESSAGE, live_sample, live_sample_as_sent, live_start};
use rigstream_proto::v1 as pb;
use rigstream_sim::live::LiveCommand;

use super::sim::Sim;
use crate::error::{Result, ServiceError};

/// The most samples of one character waiting for a tick (a paused scene's pushes wait for
/// its next step): more are refused.
const MAX_PENDING: usize = 256;

impl Sim {
    /// What a push message must pass before it is accepted: the character exists, the
    /// message carries at most [`MAX_SAMPLES_PER_MESSAGE`] samples, a `start` is valid, the
    /// character has a live take (this message's `start` or an earlier one), and each sample
    /// fits the skeleton, is finite and is numbered above the last.
    pub(super) fn check_live(&self, req: &pb::PushPosesRequest) -> Result<()> {
        let asset = self.character_asset(req.character_id)?;
        let world = &self.runner.scenario.world;
        let pending = world.live_pending(req.character_id as u32);
        if pending + req.samples.len() > MAX_PENDING {
            return Err(ServiceError::FailedPrecondition(format!(
                "{pending} samples of character {} wait for the scene's next tick (it is \
                 paused, or behind); step or resume it, or push slower",
                req.character_id
            )));
        }
        if req.samples.len() > MAX_SAMPLES_PER_MESSAGE {
            return Err(ServiceError::TooLarge(format!(
                "{} samples in one push message; the limit is {MAX_SAMPLES_PER_MESSAGE}",
                req.samples.len()
            )));
        }
        let mut last = match &req.start {
            Some(s) => {
                live_start(&asset, s)?;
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
                return Err(ServiceError::InvalidArgument(format!(
                    "samples[{i}].sequence {} is not after {prev}, the character's last sample",
                    s.sequence
                )));
            }
            live_sample(i, s, joints)?;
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
            commands.push(live_start(&asset, s)?);
        }
        for s in &req.samples {
            commands.push(LiveCommand::Sample(live_sample_as_sent(s)));
        }
        if req.end {
            commands.push(LiveCommand::End);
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

/// `frame` with the live marks of the characters it carries (a subscriber hears only of
/// characters it streams, and only in a frame that holds their pose).
pub(super) fn with_live_marks(live: &[pb::LiveMark], mut frame: pb::Frame) -> pb::Frame {
    frame.live = live
        .iter()
        .filter(|m| {
            frame
                .characters
                .iter()
                .any(|c| c.character_id == m.character_id)
        })
        .copied()
        .collect();
    frame
}
