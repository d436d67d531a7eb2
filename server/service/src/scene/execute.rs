//! [`Sim::execute`]: what each operation does to the world, checked against the scene's
//! limits first. A restart replays the journal through the same function, so a replay
//! computes the same ticks bit for bit.

use rigstream_anim::Transform;
use rigstream_proto::v1 as pb;
use rigstream_sim::Command;

use super::ops::{Op, Outcome};
use super::sim::Sim;
use crate::convert;
use crate::error::{Result, ServiceError};

impl Sim {
    /// Applies an operation to the world (live and in replay alike).
    pub fn execute(&mut self, op: &Op) -> Result<Outcome> {
        let now = self.tick();
        let mut out = Outcome {
            tick: now + 1,
            character: None,
            advance: 0,
        };
        // Whether a seek back replays the operation: pauses, seeks and scenario loads are not
        // part of the history.
        let replayed = match op {
            Op::Commands(req) => {
                out.tick = self.commands(req)?;
                true
            }
            Op::Spawn(req) => {
                out.character = Some(self.spawn(req)?);
                true
            }
            Op::Despawn(req) => {
                self.despawn(req)?;
                true
            }
            Op::Control(req) => self.control(req, &mut out)?,
            Op::Scenario(req) => {
                self.run_scenario(req)?;
                out.tick = 1;
                false
            }
            Op::Live(req) => {
                out.tick = self.live(req)?;
                true
            }
        };
        if replayed {
            self.history.push((now, op.clone(), self.op_seq));
        }
        Ok(out)
    }

    /// Schedules controller commands; returns the tick they apply at.
    fn commands(&mut self, req: &pb::CommandRequest) -> Result<u64> {
        let now = self.tick();
        if req.commands.len() > self.limits.commands_per_request {
            return Err(ServiceError::TooLarge(format!(
                "{} commands in one request; the limit is {}",
                req.commands.len(),
                self.limits.commands_per_request
            )));
        }
        let at = if req.at_tick == 0 {
            now + 1
        } else {
            req.at_tick
        };
        if at <= now {
            return Err(ServiceError::InvalidArgument(format!(
                "at_tick {at} is in the past: the scene is at tick {now}"
            )));
        }
        if at - now > self.limits.max_jump_ticks {
            return Err(ServiceError::InvalidArgument(format!(
                "at_tick {at} is more than {} ticks ahead",
                self.limits.max_jump_ticks
            )));
        }
        // Every command is resolved before any is scheduled: a bad one refuses them all.
        let mut resolved: Vec<(u32, Command)> = Vec::with_capacity(req.commands.len());
        for (i, c) in req.commands.iter().enumerate() {
            let asset = self
                .character_asset(c.character_id)
                .map_err(|e| ServiceError::InvalidArgument(format!("commands[{i}]: {e}")))?;
            let cmd = convert::command(&asset, c)
                .map_err(|e| ServiceError::InvalidArgument(format!("commands[{i}]: {e}")))?;
            resolved.push((c.character_id as u32, cmd));
        }
        for (id, cmd) in resolved {
            self.runner
                .scenario
                .world
                .schedule(at, id, cmd)
                .map_err(|e| ServiceError::InvalidArgument(e.to_string()))?;
        }
        Ok(at)
    }

    /// Spawns a character of an uploaded asset; returns its id.
    fn spawn(&mut self, req: &pb::SpawnCharacterRequest) -> Result<u32> {
        let count = self.runner.scenario.world.characters().len();
        if count >= rigstream_scenario::MAX_CHARACTERS as usize {
            return Err(ServiceError::QuotaExceeded(format!(
                "a scene holds at most {} characters",
                rigstream_scenario::MAX_CHARACTERS
            )));
        }
        let asset = self.asset_for_hash(&req.asset_hash)?;
        let world = match &req.world {
            Some(w) => convert::from_transform(w)?,
            None => Transform::IDENTITY,
        };
        let clip = if req.clip.is_empty() {
            None
        } else {
            Some(convert::clip(&asset, &req.clip)?)
        };
        let id = self.runner.scenario.world.spawn(asset, world);
        if let Some(clip) = clip {
            let next = self.tick() + 1;
            self.runner
                .scenario
                .world
                .schedule(next, id, Command::play_looping(clip))
                .map_err(|e| ServiceError::Internal(e.to_string()))?;
        }
        Ok(id)
    }

    /// Despawns a character.
    fn despawn(&mut self, req: &pb::DespawnCharacterRequest) -> Result<()> {
        self.character_asset(req.character_id)?;
        self.runner
            .scenario
            .world
            .despawn(req.character_id as u32)
            .map_err(|e| ServiceError::NotFound(e.to_string()))
    }

    /// Pause, step, seek and tick rate; returns whether a seek back replays the operation.
    fn control(&mut self, req: &pb::SceneControlRequest, out: &mut Outcome) -> Result<bool> {
        use pb::scene_control_request::Action;
        let action = req.action.as_ref().ok_or_else(|| {
            ServiceError::InvalidArgument("set one of pause, step, seek_tick, tick_rate_hz".into())
        })?;
        let now = self.tick();
        match *action {
            Action::Pause(p) => {
                self.paused = p;
                out.tick = now;
                Ok(false)
            }
            Action::Step(n) => {
                if !self.paused {
                    return Err(ServiceError::FailedPrecondition(
                        "step needs a paused scene: pause it first".into(),
                    ));
                }
                if n == 0 || u64::from(n) > self.limits.max_jump_ticks {
                    return Err(ServiceError::InvalidArgument(format!(
                        "step must be 1..={} ticks, got {n}",
                        self.limits.max_jump_ticks
                    )));
                }
                out.advance = u64::from(n);
                out.tick = now + u64::from(n);
                Ok(true)
            }
            Action::SeekTick(t) => {
                out.advance = self.seek(t)?;
                out.tick = t;
                Ok(false)
            }
            Action::TickRateHz(hz) => {
                self.runner
                    .scenario
                    .world
                    .set_tick_hz(hz)
                    .map_err(|e| ServiceError::InvalidArgument(e.to_string()))?;
                Ok(true)
            }
        }
    }

    /// Jumps to tick `t`: back by rebuilding the world and replaying the history before
    /// `t`; returns the ticks left to run to `t` (the caller runs them, in slices when live).
    fn seek(&mut self, t: u64) -> Result<u64> {
        let now = self.tick();
        if t.abs_diff(now) > self.limits.max_jump_ticks {
            return Err(ServiceError::InvalidArgument(format!(
                "seek_tick {t} is more than {} ticks from tick {now}",
                self.limits.max_jump_ticks
            )));
        }
        if t < now {
            let keep: Vec<(u64, Op, u64)> = self
                .history
                .iter()
                .filter(|(after, _, _)| *after < t)
                .cloned()
                .collect();
            let text = self.scenario_text.clone();
            self.rebuild(&text)?;
            let paused = self.paused;
            for (after, op, seq) in &keep {
                self.advance_to(*after);
                self.op_seq = *seq;
                let o = self.execute(op)?;
                for _ in 0..o.advance {
                    self.step();
                }
            }
            self.paused = paused;
            self.history = keep;
        }
        self.epoch += 1;
        Ok(t.saturating_sub(self.tick()))
    }

    /// What a new call must pass before [`Sim::execute`] runs it: the value ranges of its
    /// commands and spawn, the character allowance of the tenant's quota, and the work of a
    /// step or seek (ticks × characters; a seek back replays from tick 0) against
    /// `Limits::max_character_ticks_per_call`. Checked when a call is accepted, not in
    /// [`Sim::execute`], so that replaying a journal or a seek's history never refuses what
    /// was once acknowledged.
    pub fn check_acceptance(&self, op: &Op, max_characters: usize) -> Result<()> {
        match op {
            Op::Commands(req) => {
                for (i, c) in req.commands.iter().enumerate() {
                    convert::check_command_ranges(c).map_err(|e| {
                        ServiceError::InvalidArgument(format!("commands[{i}]: {e}"))
                    })?;
                }
                Ok(())
            }
            Op::Spawn(req) => {
                if let Some(w) = &req.world {
                    convert::check_transform_ranges(w)?;
                }
                let count = self.runner.scenario.world.characters().len();
                if count + 1 > max_characters {
                    return Err(ServiceError::QuotaExceeded(format!(
                        "the tenant's characters are at its quota ({count} in this scene)"
                    )));
                }
                Ok(())
            }
            Op::Scenario(req) => self.check_scenario_quota(req, max_characters),
            Op::Live(req) => self.check_live(req),
            Op::Control(_) => self.check_work(op),
            Op::Despawn(_) => Ok(()),
        }
    }

    /// A scenario that would replace this scene's characters with more than
    /// `max_characters` is refused (loaded once to count them).
    fn check_scenario_quota(&self, req: &pb::RunScenarioRequest, max: usize) -> Result<()> {
        if req.scenario.len() > 1 << 20 {
            return Ok(()); // execute refuses it as too large
        }
        let (runner, _) =
            super::assets::load_scenario(&self.library, &self.tenant_id, &req.scenario)?;
        let n = runner.scenario.world.characters().len();
        if n > max {
            return Err(ServiceError::QuotaExceeded(format!(
                "the scenario's {n} characters pass the tenant's quota: this scene may hold {max}"
            )));
        }
        Ok(())
    }

    /// The work check of a step or seek (see [`Sim::check_acceptance`]).
    fn check_work(&self, op: &Op) -> Result<()> {
        use pb::scene_control_request::Action;
        let now = self.tick();
        let (what, ticks, back) = match op {
            Op::Control(pb::SceneControlRequest {
                action: Some(Action::Step(n)),
                ..
            }) => ("step", u64::from(*n), false),
            Op::Control(pb::SceneControlRequest {
                action: Some(Action::SeekTick(t)),
                ..
            }) if *t < now => ("seek_tick", *t, true),
            Op::Control(pb::SceneControlRequest {
                action: Some(Action::SeekTick(t)),
                ..
            }) => ("seek_tick", *t - now, false),
            _ => return Ok(()),
        };
        let characters = self.runner.scenario.world.characters().len().max(1) as u64;
        let work = ticks.saturating_mul(characters);
        let limit = self.limits.max_character_ticks_per_call;
        if work > limit {
            let fit = (limit / characters).max(1);
            let how = if back {
                format!("a seek back replays from tick 0, so seek to a tick of at most {fit}")
            } else {
                format!("go in parts of at most {fit} ticks")
            };
            return Err(ServiceError::InvalidArgument(format!(
                "{what} would compute {work} character-ticks ({ticks} ticks × {characters} \
                 characters); one call computes at most {limit}: {how}"
            )));
        }
        Ok(())
    }

    /// Replaces the scene's content with a scenario (the clock restarts).
    fn run_scenario(&mut self, req: &pb::RunScenarioRequest) -> Result<()> {
        if req.scenario.len() > 1 << 20 {
            return Err(ServiceError::TooLarge(
                "a scenario is at most 1 MiB of TOML".into(),
            ));
        }
        self.rebuild(&req.scenario)?;
        self.history.clear();
        Ok(())
    }
}
