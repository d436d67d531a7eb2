//! Live takes: characters driven by poses a client pushes (a Live Link-style source)
//! instead of by their controller. A push is scheduled like a command ([`World::schedule_live`])
//! and applied at the start of its tick: every sample goes through the character's causal
//! filter ([`rigstream_mocap::LiveFilter`]) in order, and the character shows the filter's
//! output after the tick's last sample; samples between ticks are filtered (and recorded by
//! whoever journals them) but not shown on their own. A tick without a sample holds the last
//! pose. The filter's state is part of the world's state, so a replay or a restore shows the
//! same bits.

use rigstream_anim::Transform;
use rigstream_anim::glam::{Quat, Vec3};
use rigstream_mocap::LiveFilter;
pub use rigstream_mocap::LiveFilterSpec;

use crate::{SimError, World};

/// A pushed rotation as a unit quaternion: normalised in f64, so a finite but huge one
/// does not overflow its length; `None` for one that is not finite or whose length is
/// outside 1e-6..=1e6 (nothing a capture sends).
pub fn unit_rotation(q: Quat) -> Option<Quat> {
    let d = q.as_dquat();
    let len = d.length();
    if !(1e-6..=1e6).contains(&len) {
        return None;
    }
    let u = (d / len).as_quat();
    u.is_finite().then_some(u)
}

/// One pushed pose.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LiveSample {
    /// The client's sample number (each one above the last).
    pub sequence: u64,
    /// Each joint's local rotation, in skeleton order.
    pub rotations: Vec<Quat>,
    /// The root joint's local translation (none: its last one).
    pub root_translation: Option<Vec3>,
    /// When the source captured it, Unix ns (carried for latency figures; no stage reads
    /// it and the digest leaves it out).
    pub sent_unix_ns: i64,
}

/// What a push does to a character.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum LiveCommand {
    /// Start (or restart) the character's live take: its filter, the rate samples come at,
    /// and the joint whose translation samples carry.
    Start {
        /// The causal filter.
        filter: LiveFilterSpec,
        /// Samples per second the source sends.
        rate_hz: f32,
        /// The joint `root_translation` moves.
        root: u16,
    },
    /// A pushed pose.
    Sample(LiveSample),
    /// The character goes back to its controller.
    End,
}

/// A character's live take: its filter and the pose it shows.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LiveSource {
    /// The causal filter and its state.
    pub filter: LiveFilter,
    /// The joint samples' translations move.
    pub root: u16,
    /// The last applied sample's number (0: none yet).
    pub sequence: u64,
    /// Samples applied.
    pub samples: u64,
    /// The last applied sample's [`LiveSample::sent_unix_ns`].
    pub sent_unix_ns: i64,
    /// The filtered pose the character shows (local transforms).
    pub pose: Vec<Transform>,
}

impl LiveSource {
    /// One sample filtered into the shown pose.
    fn apply(&mut self, s: &LiveSample) -> Result<(), SimError> {
        if s.sequence <= self.sequence {
            return Err(SimError::Definition(format!(
                "live sample {} is not after sample {}",
                s.sequence, self.sequence
            )));
        }
        if s.rotations.len() != self.pose.len() {
            return Err(SimError::Definition(format!(
                "a live sample of {} rotations for a skeleton of {} joints",
                s.rotations.len(),
                self.pose.len()
            )));
        }
        let rotations: Option<Vec<Quat>> = s.rotations.iter().map(|q| unit_rotation(*q)).collect();
        let finite = s.root_translation.is_none_or(|t| t.is_finite());
        let (Some(rotations), true) = (rotations, finite) else {
            return Err(SimError::Definition(format!(
                "live sample {} holds a value that is not finite (or a zero rotation)",
                s.sequence
            )));
        };
        let root = s.root_translation.map(|t| (usize::from(self.root), t));
        self.filter
            .push(&rotations, root, &mut self.pose)
            .map_err(|e| SimError::Definition(format!("live sample {}: {e}", s.sequence)))?;
        self.sequence = s.sequence;
        self.sent_unix_ns = s.sent_unix_ns;
        self.samples += 1;
        Ok(())
    }
}

/// The live take's pose over what the controller evaluated, when there is one.
pub(crate) fn show_live_pose(live: Option<&LiveSource>, pose: &mut [Transform]) {
    if let Some(l) = live
        && l.pose.len() == pose.len()
    {
        pose.copy_from_slice(&l.pose);
    }
}

impl World {
    /// Schedules a live take's command for `character` at the start of tick `at`, after the
    /// tick's controller commands (several at one tick apply in scheduling order).
    ///
    /// # Errors
    /// [`SimError::InThePast`], [`SimError::UnknownCharacter`].
    pub fn schedule_live(
        &mut self,
        at: u64,
        character: u32,
        command: LiveCommand,
    ) -> Result<(), SimError> {
        if at <= self.tick {
            return Err(SimError::InThePast { at, now: self.tick });
        }
        self.index(character)?;
        self.live_scheduled
            .entry(at)
            .or_default()
            .push((character, command));
        Ok(())
    }

    /// The live take of `character` once everything scheduled has applied: `None` without
    /// one, else the last sample's number (0: none yet). What the next push must follow.
    pub fn live_sequence_scheduled(&self, character: u32) -> Option<u64> {
        let i = self.index(character).ok()?;
        let mut last = self.characters[i].live.as_ref().map(|l| l.sequence);
        for cmds in self.live_scheduled.values() {
            for (_, cmd) in cmds.iter().filter(|(id, _)| *id == character) {
                last = match cmd {
                    LiveCommand::Start { .. } => Some(0),
                    LiveCommand::Sample(s) => last.map(|_| s.sequence),
                    LiveCommand::End => None,
                };
            }
        }
        last
    }

    /// Live samples of `character` scheduled and not yet applied.
    pub fn live_pending(&self, character: u32) -> usize {
        self.live_scheduled
            .values()
            .flatten()
            .filter(|(id, c)| *id == character && matches!(c, LiveCommand::Sample(_)))
            .count()
    }

    /// The live commands due at `tick`, applied in order (refusals land in
    /// [`World::rejected`]).
    pub(crate) fn apply_live(&mut self, tick: u64) {
        let Some(due) = self.live_scheduled.remove(&tick) else {
            return;
        };
        for (id, cmd) in due {
            let r = self.index(id).and_then(|i| {
                let c = &mut self.characters[i];
                match cmd {
                    LiveCommand::Start {
                        filter,
                        rate_hz,
                        root,
                    } => {
                        let filter = LiveFilter::new(filter, f64::from(rate_hz))
                            .map_err(|e| SimError::Definition(e.to_string()))?;
                        if usize::from(root) >= c.asset.skeleton.joint_count() {
                            return Err(SimError::Definition(format!(
                                "live root joint {root} is not a joint of the skeleton"
                            )));
                        }
                        c.live = Some(Box::new(LiveSource {
                            filter,
                            root,
                            sequence: 0,
                            samples: 0,
                            sent_unix_ns: 0,
                            pose: c.asset.skeleton.rest_pose().to_vec(),
                        }));
                        Ok(())
                    }
                    LiveCommand::Sample(s) => match c.live.as_mut() {
                        Some(l) => l.apply(&s),
                        None => Err(SimError::Definition(
                            "a live sample for a character without a live take".into(),
                        )),
                    },
                    LiveCommand::End => {
                        c.live = None;
                        Ok(())
                    }
                }
            });
            if let Err(e) = r {
                self.rejected.push((id, e));
            }
        }
    }
}
