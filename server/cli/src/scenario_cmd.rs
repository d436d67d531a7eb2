//! `rigstream scenario run|hash|diff|validate`: headless scenario replay.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::{Args, Subcommand};
use rigstream_scenario::{Runner, Scenario};

use crate::asset_cmd::emit;

/// `rigstream scenario` subcommands.
#[derive(Debug, Subcommand)]
pub enum ScenarioCommand {
    /// Run a scenario headless as fast as possible and print a summary.
    Run(RunArgs),
    /// Print the run's tick digest (a chain over every character's state and every event of
    /// every tick) after the last tick, then the pose digest of that tick; with `--every N`,
    /// also the tick digest so far every N ticks.
    Hash(HashArgs),
    /// Step two runs side by side and name the first tick and character where they part
    /// (exit status 1), or say they agree.
    Diff(crate::scenario_diff::DiffArgs),
    /// Check a scenario file: syntax, names, order.
    Validate(ValidateArgs),
}

/// How long to run.
#[derive(Debug, Args)]
pub struct Length {
    /// Ticks to compute (default: the scenario's `duration_s`).
    #[arg(long, conflicts_with = "seconds")]
    ticks: Option<u64>,
    /// Seconds of simulation to compute.
    #[arg(long)]
    seconds: Option<f32>,
    /// Worker threads (0: one per core).
    #[arg(long, default_value_t = 0)]
    threads: usize,
}

/// Arguments of `scenario run`.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// The scenario file.
    file: PathBuf,
    #[command(flatten)]
    length: Length,
    /// Write every tick's poses and events (JSON Lines, `rigstream.recording/1`).
    #[arg(long)]
    record: Option<PathBuf>,
}

/// Arguments of `scenario hash`.
#[derive(Debug, Args)]
pub struct HashArgs {
    /// The scenario file.
    file: PathBuf,
    #[command(flatten)]
    length: Length,
    /// Also print `TICK DIGEST` every N ticks (to find where two runs part).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    every: Option<u64>,
}

/// Arguments of `scenario validate`.
#[derive(Debug, Args)]
pub struct ValidateArgs {
    /// The scenario file.
    file: PathBuf,
}

fn ticks(length: &Length, s: &Scenario) -> u64 {
    match (length.ticks, length.seconds) {
        (Some(t), _) => t,
        (None, Some(sec)) => (sec.max(0.0) * s.world.tick_hz() as f32).round() as u64,
        (None, None) => (s.duration_s * s.world.tick_hz() as f32).round() as u64,
    }
}

/// Runs a scenario subcommand.
pub fn run(cmd: ScenarioCommand) -> Result<(), Box<dyn std::error::Error>> {
    match cmd {
        ScenarioCommand::Validate(a) => {
            let s = Scenario::load_with_threads(&a.file, 1)?;
            emit(&format!(
                "{}: ok — {} characters, {} timeline ticks, {} handlers, {} camera keys",
                a.file.display(),
                s.names.len(),
                s.timeline.len(),
                s.handlers.len(),
                s.camera.len()
            ));
        }
        ScenarioCommand::Hash(a) => {
            let s = Scenario::load_with_threads(&a.file, a.length.threads)?;
            let n = ticks(&a.length, &s);
            let mut r = Runner::new(s);
            for t in 1..=n {
                r.step();
                if a.every.is_some_and(|every| t % every == 0) {
                    emit(&format!("{t} {}", r.digest_hex()));
                }
            }
            emit(&format!("{}  {} ticks", r.digest_hex(), n));
            emit(&format!("{}  poses at tick {}", r.pose_digest_hex(), n));
        }
        ScenarioCommand::Diff(a) => crate::scenario_diff::run(&a)?,
        ScenarioCommand::Run(a) => run_scenario(&a)?,
    }
    Ok(())
}

/// `scenario run`: the ticks computed (recorded when asked, a progress bar on a terminal),
/// then the summary and any refused commands.
fn run_scenario(a: &RunArgs) -> Result<(), Box<dyn std::error::Error>> {
    let s = Scenario::load_with_threads(&a.file, a.length.threads)?;
    let n = ticks(&a.length, &s);
    let chars = s.names.len();
    let mut r = Runner::new(s);
    let mut rec = match &a.record {
        Some(p) => Some(open_recording(&r, p)?),
        None => None,
    };
    let bar = crate::progress::bar(n, "ticks");
    let mut times = Vec::with_capacity(n as usize);
    let start = Instant::now();
    for i in 0..n {
        let t = Instant::now();
        r.step();
        times.push(t.elapsed().as_secs_f64());
        if let Some(w) = rec.as_mut() {
            r.record_tick(w)?;
        }
        if i % 16 == 15 {
            bar.inc(16);
        }
    }
    bar.finish_and_clear();
    if let Some(mut w) = rec {
        w.flush()?;
    }
    let wall = start.elapsed().as_secs_f64();
    times.sort_by(f64::total_cmp);
    let pct = |p: f64| {
        times
            .get(((times.len().max(1) - 1) as f64 * p).round() as usize)
            .copied()
            .unwrap_or(0.0)
            * 1e3
    };
    emit(&format!(
        "{}: {} ticks of {} characters in {:.2} s ({:.0} ticks/s, {:.0} character-ticks/s); tick p50 {:.3} ms, p99 {:.3} ms; {} events; digest {}",
        a.file.display(),
        n,
        chars,
        wall,
        n as f64 / wall.max(1e-9),
        (n as f64 * chars as f64) / wall.max(1e-9),
        pct(0.5),
        pct(0.99),
        r.event_count,
        r.digest_hex()
    ));
    for refused in &r.refused {
        eprintln!("warning: refused: {refused}");
    }
    Ok(())
}

/// Creates the recording file and writes its header.
fn open_recording(r: &Runner, path: &Path) -> Result<BufWriter<File>, Box<dyn std::error::Error>> {
    let f = File::create(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut w = BufWriter::new(f);
    r.record_header(&mut w)?;
    Ok(w)
}
