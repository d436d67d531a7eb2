//! Running a scenario: the timeline's commands on their ticks, handlers reacting to events
//! on the next tick, a digest chained over every tick (the replay check), and an optional
//! recording.

use std::io::Write;

use rigstream_sim::{Event, NO_CLIP};
use serde_json::json;

use crate::ScenarioError;
use crate::scenario::Scenario;

/// A runner's saved state: the world's, the digest chain, and what the timeline has left.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct RunnerState {
    /// The world.
    pub world: rigstream_sim::WorldState,
    /// The digest so far.
    pub digest: [u8; 32],
    /// Events seen so far.
    pub event_count: u64,
    /// Timeline commands not yet scheduled, by tick.
    pub timeline: Vec<(u64, Vec<(u32, rigstream_sim::Command)>)>,
}

/// Drives a [`Scenario`] tick by tick.
pub struct Runner {
    /// The scenario (its world advances).
    pub scenario: Scenario,
    digest: [u8; 32],
    /// Events seen so far.
    pub event_count: u64,
    /// Handler actions refused at run time (should not happen for a validated file).
    pub refused: Vec<String>,
}

impl std::fmt::Debug for Runner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Runner")
            .field("tick", &self.scenario.world.tick())
            .finish()
    }
}

impl Runner {
    /// A runner at tick 0.
    pub fn new(scenario: Scenario) -> Self {
        Self {
            scenario,
            digest: [0; 32],
            event_count: 0,
            refused: Vec::new(),
        }
    }

    /// Everything later ticks depend on (`asset_key` names each character's asset).
    pub fn save(
        &self,
        asset_key: impl Fn(&std::sync::Arc<rigstream_sim::CharacterAsset>) -> String,
    ) -> RunnerState {
        RunnerState {
            world: self.scenario.world.save_state(asset_key),
            digest: self.digest,
            event_count: self.event_count,
            timeline: self
                .scenario
                .timeline
                .iter()
                .map(|(t, v)| (*t, v.clone()))
                .collect(),
        }
    }

    /// Continues from a saved state, on a runner of the same scenario (`asset_of` finds
    /// each character's asset by its key).
    ///
    /// # Errors
    /// [`ScenarioError::Invalid`] when the state does not fit the scenario.
    pub fn restore(
        &mut self,
        state: RunnerState,
        asset_of: impl Fn(&str) -> Option<std::sync::Arc<rigstream_sim::CharacterAsset>>,
    ) -> Result<(), ScenarioError> {
        self.scenario
            .world
            .restore_state(state.world, asset_of)
            .map_err(|e| ScenarioError::Invalid {
                file: self.scenario.path.display().to_string(),
                line: 1,
                column: 1,
                message: format!("saved state: {e}"),
            })?;
        self.digest = state.digest;
        self.event_count = state.event_count;
        self.scenario.timeline = state.timeline.into_iter().collect();
        Ok(())
    }

    /// The digest so far (hex): the chain of tick digests (`rigstream_sim::digest`).
    pub fn digest_hex(&self) -> String {
        hex(&self.digest)
    }

    /// The checkpoint digest of the poses of the current tick (hex,
    /// `rigstream_sim::World::pose_digest`).
    pub fn pose_digest_hex(&self) -> String {
        hex(&self.scenario.world.pose_digest())
    }

    /// Computes one tick.
    pub fn step(&mut self) {
        let s = &mut self.scenario;
        let next = s.world.tick() + 1;
        if let Some(cmds) = s.timeline.remove(&next) {
            for (id, cmd) in cmds {
                if let Err(e) = s.world.schedule(next, id, cmd) {
                    self.refused
                        .push(format!("tick {next}, character {id}: {e}"));
                }
            }
        }
        s.world.step();
        for (id, e) in s.world.rejected() {
            self.refused
                .push(format!("tick {next}, character {id}: {e}"));
        }
        let events: Vec<Event> = s.world.events().to_vec();
        self.event_count += events.len() as u64;
        for e in &events {
            for h in &s.handlers {
                if h.kind != e.kind
                    || h.characters
                        .as_ref()
                        .is_some_and(|c| !c.contains(&e.character))
                {
                    continue;
                }
                let Some(character) = s.world.character(e.character) else {
                    continue;
                };
                let asset = &character.asset;
                if let Some(c) = &h.clip
                    && (e.clip == NO_CLIP || asset.clips[e.clip as usize].name != *c)
                {
                    continue;
                }
                if let Some(m) = &h.marker
                    && asset.marker_names.get(e.marker as usize) != Some(m)
                {
                    continue;
                }
                for a in &h.then {
                    let targets: Vec<u32> = match &a.character {
                        Some(c) => s
                            .members(c.get_ref())
                            .map(<[u32]>::to_vec)
                            .unwrap_or_default(),
                        None => vec![e.character],
                    };
                    for t in targets {
                        match s.resolve_runtime(a, t) {
                            Ok(cmd) => {
                                if let Err(err) = s.world.schedule(next + 1, t, cmd) {
                                    self.refused.push(format!("tick {next}: {err}"));
                                }
                            }
                            Err(err) => self.refused.push(err.to_string()),
                        }
                    }
                }
            }
        }
        self.digest = s.world.digest_tick(&self.digest);
    }

    /// Writes the recording header (JSON Lines, `rigstream.recording/1`).
    ///
    /// # Errors
    /// [`ScenarioError::Io`] when writing fails.
    pub fn record_header(&self, out: &mut impl Write) -> Result<(), ScenarioError> {
        let s = &self.scenario;
        let chars: Vec<_> = s
            .world
            .characters()
            .iter()
            .map(|c| json!({"id": c.id, "name": s.names[c.id as usize], "asset": c.asset.name, "joints": c.asset.skeleton.names()}))
            .collect();
        let line = json!({"format": "rigstream.recording/1", "tick_hz": s.world.tick_hz(), "characters": chars});
        writeln!(out, "{line}").map_err(|e| io(&s.path, e))
    }

    /// Writes the current tick (every pose and event) as one JSON line.
    ///
    /// # Errors
    /// [`ScenarioError::Io`] when writing fails.
    pub fn record_tick(&self, out: &mut impl Write) -> Result<(), ScenarioError> {
        let w = &self.scenario.world;
        let t = |t: &rigstream_anim::Transform| {
            let (p, r, s) = (t.translation, t.rotation, t.scale);
            [p.x, p.y, p.z, r.x, r.y, r.z, r.w, s.x, s.y, s.z]
        };
        let chars: Vec<_> = w
            .characters()
            .iter()
            .map(|c| json!({"id": c.id, "world": t(&c.world), "local": c.pose.iter().map(t).collect::<Vec<_>>(), "morph": c.morph}))
            .collect();
        let events: Vec<_> = w
            .events()
            .iter()
            .map(|e| json!({"tick": e.tick, "sub_tick": e.sub_tick, "character": e.character, "layer": e.layer, "kind": e.kind.name(), "clip": e.clip, "marker": e.marker}))
            .collect();
        let line = json!({"tick": w.tick(), "characters": chars, "events": events});
        writeln!(out, "{line}").map_err(|e| io(&self.scenario.path, e))
    }
}

fn io(path: &std::path::Path, e: std::io::Error) -> ScenarioError {
    ScenarioError::Io {
        file: path.display().to_string(),
        message: e.to_string(),
    }
}

fn hex(bytes: &[u8; 32]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}
