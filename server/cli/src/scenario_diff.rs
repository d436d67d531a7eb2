//! `rigstream scenario diff A B`: two scenario runs stepped side by side until they part. Each
//! tick compares every character's state hash (`rigstream_sim::Character::state_hash`, the
//! records of the tick digest) and the tick's events; the first difference is named by tick
//! and character, with the parts of its state that differ.

use std::path::PathBuf;

use clap::Args;
use rigstream_scenario::{Runner, Scenario};
use rigstream_sim::{Character, World};

use crate::asset_cmd::emit;

/// Arguments of `scenario diff`.
#[derive(Debug, Args)]
pub struct DiffArgs {
    /// The first scenario file.
    a: PathBuf,
    /// The second scenario file (the same file twice compares two runs).
    b: PathBuf,
    /// Ticks to compare (default: the longer `duration_s`).
    #[arg(long)]
    ticks: Option<u64>,
    /// Worker threads of the first run (0: one per core).
    #[arg(long, default_value_t = 0)]
    threads_a: usize,
    /// Worker threads of the second run (0: one per core).
    #[arg(long, default_value_t = 0)]
    threads_b: usize,
}

/// Where two runs first differ.
#[derive(Debug, PartialEq)]
pub enum Divergence {
    /// A character is in one world only.
    Presence {
        /// Its id.
        id: u32,
        /// Whether the first world has it.
        in_a: bool,
    },
    /// A character's state differs: which parts.
    State {
        /// Its id.
        id: u32,
        /// The parts that differ (`world transform`, `controller`, `physics`, `IK goals`,
        /// `pose`).
        parts: Vec<&'static str>,
    },
    /// The tick's events differ.
    Events {
        /// Events in each world.
        counts: (usize, usize),
    },
}

/// Runs `scenario diff`: prints the first divergence (and exits 1, as `diff` does) or that
/// the runs agree.
///
/// # Errors
/// A scenario that does not load.
pub fn run(a: &DiffArgs) -> Result<(), Box<dyn std::error::Error>> {
    let sa = Scenario::load_with_threads(&a.a, a.threads_a)?;
    let sb = Scenario::load_with_threads(&a.b, a.threads_b)?;
    let hz = sa.world.tick_hz() as f32;
    let n = a
        .ticks
        .unwrap_or_else(|| (sa.duration_s.max(sb.duration_s) * hz).round() as u64);
    let (mut ra, mut rb) = (Runner::new(sa), Runner::new(sb));
    for t in 1..=n {
        ra.step();
        rb.step();
        if let Some(d) = first_divergence(&ra.scenario.world, &rb.scenario.world) {
            emit(&describe(t, &d, &ra, &rb));
            std::process::exit(1);
        }
    }
    emit(&format!("no divergence in {n} ticks ({})", ra.digest_hex()));
    Ok(())
}

/// The first difference between two worlds at the same tick, characters in id order.
pub fn first_divergence(a: &World, b: &World) -> Option<Divergence> {
    let (ha, hb) = (a.character_hashes(), b.character_hashes());
    let mut i = 0;
    while i < ha.len().max(hb.len()) {
        match (ha.get(i), hb.get(i)) {
            (Some(x), Some(y)) if x.0 != y.0 => {
                return Some(Divergence::Presence {
                    id: x.0.min(y.0),
                    in_a: x.0 < y.0,
                });
            }
            (Some(x), Some(y)) if x.1 != y.1 => {
                let (ca, cb) = (&a.characters()[i], &b.characters()[i]);
                return Some(Divergence::State {
                    id: x.0,
                    parts: differing_parts(ca, cb),
                });
            }
            (Some(x), None) => {
                return Some(Divergence::Presence {
                    id: x.0,
                    in_a: true,
                });
            }
            (None, Some(y)) => {
                return Some(Divergence::Presence {
                    id: y.0,
                    in_a: false,
                });
            }
            _ => {}
        }
        i += 1;
    }
    (a.events() != b.events()).then(|| Divergence::Events {
        counts: (a.events().len(), b.events().len()),
    })
}

/// Which parts of two characters' state differ.
fn differing_parts(a: &Character, b: &Character) -> Vec<&'static str> {
    let mut parts = Vec::new();
    if a.world != b.world {
        parts.push("world transform");
    }
    if a.controller != b.controller {
        parts.push("controller");
    }
    if a.physics != b.physics || a.physics_weight != b.physics_weight {
        parts.push("physics");
    }
    if a.ik != b.ik {
        parts.push("IK goals");
    }
    if parts.is_empty() {
        parts.push("pose");
    }
    parts
}

fn describe(tick: u64, d: &Divergence, a: &Runner, b: &Runner) -> String {
    let name = |r: &Runner, id: u32| {
        r.scenario
            .names
            .get(id as usize)
            .map_or(String::new(), |n| format!(" `{n}`"))
    };
    match d {
        Divergence::Presence { id, in_a } => format!(
            "tick {tick}: character {id}{} exists only in {}",
            name(if *in_a { a } else { b }, *id),
            if *in_a { "A" } else { "B" }
        ),
        Divergence::State { id, parts } => format!(
            "tick {tick}: character {id}{} differs: {}",
            name(a, *id),
            parts.join(", ")
        ),
        Divergence::Events { counts } => format!(
            "tick {tick}: the events differ ({} in A, {} in B)",
            counts.0, counts.1
        ),
    }
}
