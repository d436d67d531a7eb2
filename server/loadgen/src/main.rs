//! `rigstream-loadgen`: load tests of a rigstream server on loopback.
//!
//! It creates a scene with N characters (a seeded Fox crowd, or a scenario file), opens M
//! subscribers over WebSocket or gRPC with interest sets of K characters, runs for a bounded
//! time and measures per-frame latency (the frame's `server_time_unix_ns` → decoded here),
//! frames and bytes per second, skipped ticks and resyncs, errors, and the server's tick
//! duration and CPU. A stated fraction of subscribers is fully decoded; the rest are checked
//! by tick sequence and payload size, so the load tool is not the bottleneck. Before the
//! subscribers connect it measures the same scene idle (the baseline of the same run).
//!
//! ```text
//! rigstream-loadgen --serve target/release/rigstream --characters 1000 --subscribers 100 \
//!     --seconds 10 --out load.json --plot load.svg
//! rigstream-loadgen --serve target/release/rigstream --sweep 1000,2000,5000,10000 \
//!     --subscribers 100 --seconds 8 --out sweep.json --plot sweep.svg
//! ```
//!
//! `--soak` runs one crowd for `--seconds` with churn (subscribers, characters, commands,
//! uploads) and samples the server's RSS, fds, threads and database; its thresholds name the
//! slopes (`rss_slope_mb_per_min<2`):
//!
//! ```text
//! rigstream-loadgen --serve target/release/rigstream --soak --seconds 1800 \
//!     --threshold 'rss_slope_mb_per_min<2' --out soak.json --plot soak.svg
//! ```
//!
//! `--threshold 'tick_p99_ms<16.7'` (repeatable) makes it a CI gate: after the runs it prints
//! a check table, one row per threshold and run, and fails when any check failed.
//!
//! Exit status: 0 when every run completed and every threshold held, 64 for bad flags or a
//! bad threshold (before anything runs), 70 when no runtime starts, 1 when a run failed, 99
//! when every run completed and a threshold failed.
//!
//! # Layout
//!
//! - `cli.rs`: the flags, their checks, and the values a run derives from them
//! - `sweep.rs`: one invocation: a run per scene size, then the JSON and the plot
//! - `target.rs`: the server under test (started or named, loopback only) and its JSON API
//! - `run.rs`: one run: scene setup, idle baseline, subscribers, measured phase, teardown
//! - `soak.rs`: `--soak`: churn on a seeded schedule, samples, slopes and the database's growth
//! - `db_size.rs`: the SQLite database's bytes on disk and in use, read from its files
//! - `fit.rs`: least squares: a series' slope, a linear fit of three regressors
//! - `subscriber.rs`: one subscriber's connection, frame checks and counters
//! - `camera.rs`: `--cameras`: a camera per subscriber placed in the crowd, its projection
//! - `displayed.rs`: the frames a decoding viewer kept, displayed as a client does, against
//!   the crowd replayed here: the displayed error, the nearest characters' rate
//! - `frame_scan.rs`: the few fields of a frame read without decoding it
//! - `metrics_scrape.rs`: the server's /metrics (tick histogram, counters) and CPU time
//! - `report.rs`: the run summary as a printed table line, and the invocation's JSON file
//! - `threshold.rs`: `--threshold` expressions, the metrics they name, the check table
//! - `plot.rs`: the SVG of one run or of a sweep (plotters)

mod camera;
mod cli;
mod db_size;
mod displayed;
mod fit;
mod frame_scan;
mod metrics_scrape;
mod plot;
mod report;
mod run;
mod soak;
mod subscriber;
mod sweep;
mod target;
mod threshold;

use std::process::ExitCode;

use clap::Parser;

/// The exit status when every run completed and a `--threshold` failed.
const THRESHOLD_FAILED: u8 = 99;

/// Any failure of a run, reported as its message.
type BoxError = Box<dyn std::error::Error + Send + Sync>;

fn main() -> ExitCode {
    let args = match cli::Args::try_parse() {
        Ok(a) => a,
        Err(e) => {
            let _ = e.print();
            return if e.use_stderr() {
                ExitCode::from(64)
            } else {
                ExitCode::SUCCESS
            };
        }
    };
    // Flags that parse but do not make a run (a bounded run, the soak's and the cameras'
    // rules) are refused as bad flags too, before anything starts.
    if let Err(e) = args.check() {
        eprintln!("rigstream-loadgen: {e}");
        return ExitCode::from(64);
    }
    let rt = match tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
    {
        Ok(r) => r,
        Err(e) => {
            eprintln!("rigstream-loadgen: {e}");
            return ExitCode::from(70);
        }
    };
    let invocation = async {
        if args.soak {
            soak::soak(args).await
        } else {
            sweep::sweep(args).await
        }
    };
    match rt.block_on(invocation) {
        Ok(sweep::Verdict::Passed) => ExitCode::SUCCESS,
        Ok(sweep::Verdict::ThresholdFailed) => ExitCode::from(THRESHOLD_FAILED),
        Err(e) => {
            eprintln!("rigstream-loadgen: {}", with_causes(&*e));
            ExitCode::from(1)
        }
    }
}

/// The error and the errors under it, so that a failed request says why (e.g. the
/// connection was refused).
fn with_causes(e: &(dyn std::error::Error + 'static)) -> String {
    let mut text = e.to_string();
    let mut source = e.source();
    while let Some(s) = source {
        text.push_str(": ");
        text.push_str(&s.to_string());
        source = s.source();
    }
    text
}
