//! Only what someone needs is evaluated: a [`PoseDemand`] names the characters whose poses a
//! caller reads (the service: those a subscriber watches), and the Evaluate and IK stages
//! compute those and the ones a rule of the world reads ([`Character::pose_read_by_rules`]);
//! the rest keep their last pose until someone asks ([`World::ensure_poses`]).
//!
//! Nothing the world computes depends on the demand. A pose is a function of the state
//! that the tick digest covers (`crate::digest`), so state, events and digests are the same
//! whoever watches; what reads a pose is covered: ragdolls and IK goals (always evaluated),
//! and commands (a morph command starts its ramp from the current weight, a ragdoll
//! command builds bodies from the pose), before which the character's pose of the last tick
//! is evaluated from the controller as that tick left it. A character evaluated on demand
//! gets exactly the pose the Evaluate and IK stages would have given it.

use rayon::prelude::*;

use crate::controller::EvalScratch;
use crate::ik::{IkGoal, IkScratch, solve_with};
use crate::world::{Character, PhysicsMode, World};

/// Which characters' poses the Evaluate stage computes (besides those a rule reads).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub enum PoseDemand {
    /// Every character (the default).
    #[default]
    All,
    /// These character ids (sorted, deduplicated by [`PoseDemand::only`]).
    Only(Vec<u32>),
}

impl PoseDemand {
    /// The demand of exactly these ids.
    pub fn only(mut ids: Vec<u32>) -> Self {
        ids.sort_unstable();
        ids.dedup();
        PoseDemand::Only(ids)
    }
}

impl Character {
    /// Whether a stage of the world reads this character's pose: a ragdoll (driven from the
    /// pose), a physics mode or weight other than animation, an IK goal with weight.
    pub fn pose_read_by_rules(&self) -> bool {
        self.ragdoll.is_some()
            || self.physics != PhysicsMode::Animated
            || self.physics_weight != 0.0
            || self.ik.iter().any(|(g, r)| g.weight * r.value() > 0.0)
    }
}

impl World {
    /// Sets which characters the next ticks evaluate (see the module docs).
    pub fn set_pose_demand(&mut self, demand: PoseDemand) {
        self.demand = demand;
    }

    /// Characters whose pose was computed at the last tick, by its stages or on demand since.
    pub fn evaluated_characters(&self) -> usize {
        self.evaluated
    }

    /// Whether character index `i`'s pose is this tick's.
    pub fn pose_is_current(&self, i: usize) -> bool {
        self.characters
            .get(i)
            .is_some_and(|c| c.pose_tick == self.tick)
    }

    /// Per character index, whether the Evaluate stage of this tick skips it: not demanded
    /// and read by no rule.
    pub(crate) fn skipped_by_demand(&self) -> Vec<bool> {
        match &self.demand {
            PoseDemand::All => Vec::new(),
            PoseDemand::Only(ids) => self
                .characters
                .iter()
                .map(|c| ids.binary_search(&c.id).is_err() && !c.pose_read_by_rules())
                .collect(),
        }
    }

    /// Counts and stamps the characters this tick's Evaluate stage computed.
    pub(crate) fn stamp_evaluated(&mut self, skipped: &[bool]) {
        let tick = self.tick;
        self.evaluated = 0;
        for (i, c) in self.characters.iter_mut().enumerate() {
            if !skipped.get(i).copied().unwrap_or(false) {
                c.pose_tick = tick;
                self.evaluated += 1;
            }
        }
    }

    /// Evaluates the characters `ids` whose pose is not this tick's (Evaluate and IK, from
    /// their controllers as they are), in parallel; unknown ids are ignored.
    pub fn ensure_poses(&mut self, ids: &[u32]) {
        let tick = self.tick;
        let stale: Vec<usize> = ids
            .iter()
            .filter_map(|id| self.characters.binary_search_by_key(id, |c| c.id).ok())
            .filter(|&i| self.characters[i].pose_tick != tick)
            .collect();
        self.evaluate_on_demand(&stale, tick);
    }

    /// Evaluates every character whose pose is not this tick's (before reading all poses:
    /// a checkpoint's pose digest, a render, the scene state).
    pub fn ensure_all_poses(&mut self) {
        let tick = self.tick;
        let stale: Vec<usize> = (0..self.characters.len())
            .filter(|&i| self.characters[i].pose_tick != tick)
            .collect();
        self.evaluate_on_demand(&stale, tick);
    }

    /// Before commands are applied to `ids` at the start of a tick: their pose of the tick
    /// before, from their controllers as that tick left them (a command may read it).
    pub(crate) fn ensure_poses_before_commands(&mut self, ids: &[u32]) {
        let Some(last) = self.tick.checked_sub(1) else {
            return;
        };
        let stale: Vec<usize> = ids
            .iter()
            .filter_map(|id| self.characters.binary_search_by_key(id, |c| c.id).ok())
            .filter(|&i| self.characters[i].pose_tick != last)
            .collect();
        self.evaluate_on_demand(&stale, last);
    }

    /// Character indices `stale` evaluated and IK-solved, stamped with `tick`.
    fn evaluate_on_demand(&mut self, stale: &[usize], tick: u64) {
        if stale.is_empty() {
            return;
        }
        let mut stale = stale.to_vec();
        stale.sort_unstable();
        stale.dedup();
        let mut picked: Vec<&mut Character> = Vec::with_capacity(stale.len());
        let mut rest = self.characters.as_mut_slice();
        let mut base = 0;
        for &i in &stale {
            let (_, tail) = std::mem::take(&mut rest).split_at_mut(i - base);
            let (c, tail) = tail.split_first_mut().expect("an index of the slice");
            picked.push(c);
            rest = tail;
            base = i + 1;
        }
        self.pool.install(|| {
            picked.par_iter_mut().for_each_init(
                || (EvalScratch::default(), IkScratch::default()),
                |(eval, ik), c| {
                    evaluate_alone(c, eval);
                    solve_ik(c, ik);
                    c.pose_tick = tick;
                },
            );
        });
        if tick == self.tick {
            self.evaluated += stale.len();
        }
    }
}

/// One character's pose and morph weights from its controller (`Controller::evaluate`).
fn evaluate_alone(c: &mut Character, s: &mut EvalScratch) {
    let (mut pose, mut morph) = (std::mem::take(&mut c.pose), std::mem::take(&mut c.morph));
    let _ = c.controller.evaluate(&c.asset, s, &mut pose, &mut morph);
    crate::live::show_live_pose(c.live.as_deref(), &mut pose);
    c.pose = pose;
    c.morph = morph;
}

/// One character's IK goals solved on its pose, as the IK stage solves them.
pub(crate) fn solve_ik(c: &mut Character, s: &mut IkScratch) {
    for (chain, (goal, ramp)) in c.asset.ik.iter().zip(&c.ik) {
        let g = IkGoal {
            weight: ramp.value() * goal.weight,
            ..*goal
        };
        solve_with(chain, &g, &c.asset.skeleton, &c.world, &mut c.pose, s);
    }
}
