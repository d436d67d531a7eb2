//! What a run reports: its summary, written as JSON (`{"runs": [...]}`) and printed as one
//! line of the table.

use std::path::Path;

use serde::Serialize;

use crate::BoxError;

/// The summary of one run. Fields are written in this order; tools read them by name.
#[derive(Debug, Serialize, Clone)]
pub struct RunSummary {
    /// Characters the scene had.
    pub characters: usize,
    /// Subscribers opened.
    pub subscribers: usize,
    /// Characters per subscriber (0: all).
    pub interest: usize,
    /// `ws` or `grpc`.
    pub transport: String,
    /// The stream profile asked for.
    pub profile: String,
    /// The stream rate divisor asked for.
    pub rate_divisor: u32,
    /// Wall seconds of the measured phase.
    pub seconds: f64,
    /// Subscribers that decoded every frame.
    pub decoded_subscribers: usize,
    /// Tick duration p50 of the idle baseline (same scene, no subscribers).
    pub idle_tick_p50_ms: f64,
    /// Tick duration p99 of the idle baseline.
    pub idle_tick_p99_ms: f64,
    /// The server's CPU in the idle baseline (unknown without its pid).
    pub idle_server_cpu_cores: Option<f64>,
    /// Tick duration p50 while measured.
    pub tick_p50_ms: f64,
    /// Tick duration p99 while measured.
    pub tick_p99_ms: f64,
    /// Frame latency p50 over all subscribers.
    pub latency_p50_ms: f64,
    /// Frame latency p99 over all subscribers.
    pub latency_p99_ms: f64,
    /// The largest frame latency.
    pub latency_max_ms: f64,
    /// Frames received per second, all subscribers together.
    pub frames_per_s: f64,
    /// Bytes received per second, all subscribers together.
    pub bytes_per_s: f64,
    /// Frames per second if every subscriber got every frame at 60 Hz and the rate divisor.
    pub expected_frames_per_s: f64,
    /// Ticks the server told subscribers it skipped.
    pub skipped_ticks: u64,
    /// Frames that skipped ticks.
    pub resyncs: u64,
    /// Frames the server dropped on full subscriber queues (its counter's growth).
    pub server_frames_dropped: f64,
    /// Resyncs the server counted.
    pub server_resyncs: f64,
    /// Subscribers that failed.
    pub errors: u64,
    /// The first failure's message.
    pub first_error: Option<String>,
    /// Frames fully decoded.
    pub decoded_frames: u64,
    /// The server's CPU while measured (unknown without its pid).
    pub server_cpu_cores: Option<f64>,
    /// This tool's CPU while measured.
    pub loadgen_cpu_cores: Option<f64>,
    /// Latency p99 of each second of the measured phase.
    pub latency_p99_per_second_ms: Vec<f64>,
}

/// Writes `{"runs": [...]}`, pretty-printed.
pub fn write_json(path: &Path, runs: &[RunSummary]) -> Result<(), BoxError> {
    std::fs::write(
        path,
        serde_json::to_string_pretty(&serde_json::json!({ "runs": runs }))?,
    )?;
    Ok(())
}

/// Prints the run's line of the table, and its first error under it.
pub fn print_run(r: &RunSummary) {
    println!("{}", table_line(r));
    if let Some(e) = &r.first_error {
        println!("  first error: {e}");
    }
}

/// One line: scene and subscribers, tick and latency quantiles, throughput, trouble, CPU.
fn table_line(r: &RunSummary) -> String {
    format!(
        "{:>6} characters, {:>5} {} subscribers × {}: tick p50/p99 {:.2}/{:.2} ms (idle {:.2}/{:.2}), latency p50/p99 {:.2}/{:.2} ms, {:.0} frames/s of {:.0}, {:.1} MB/s, skipped {}, resyncs {}, errors {}, server CPU {} (idle {}), loadgen CPU {}",
        r.characters,
        r.subscribers,
        r.transport,
        r.interest,
        r.tick_p50_ms,
        r.tick_p99_ms,
        r.idle_tick_p50_ms,
        r.idle_tick_p99_ms,
        r.latency_p50_ms,
        r.latency_p99_ms,
        r.frames_per_s,
        r.expected_frames_per_s,
        r.bytes_per_s / 1e6,
        r.skipped_ticks,
        r.resyncs,
        r.errors,
        r.server_cpu_cores
            .map_or("?".into(), |c| format!("{c:.2} cores")),
        r.idle_server_cpu_cores
            .map_or("?".into(), |c| format!("{c:.2}")),
        r.loadgen_cpu_cores
            .map_or("?".into(), |c| format!("{c:.2}")),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn summary() -> RunSummary {
        RunSummary {
            characters: 1000,
            subscribers: 100,
            interest: 20,
            transport: "ws".into(),
            profile: "preview".into(),
            rate_divisor: 1,
            seconds: 2.0,
            decoded_subscribers: 5,
            idle_tick_p50_ms: 0.31,
            idle_tick_p99_ms: 1.7,
            idle_server_cpu_cores: Some(0.4),
            tick_p50_ms: 0.9,
            tick_p99_ms: 3.333,
            latency_p50_ms: 1.1,
            latency_p99_ms: 7.9,
            latency_max_ms: 12.5,
            frames_per_s: 5999.5,
            bytes_per_s: 1.25e6,
            expected_frames_per_s: 6000.0,
            skipped_ticks: 3,
            resyncs: 1,
            server_frames_dropped: 0.0,
            server_resyncs: 1.0,
            errors: 0,
            first_error: None,
            decoded_frames: 120,
            server_cpu_cores: None,
            loadgen_cpu_cores: Some(0.25),
            latency_p99_per_second_ms: vec![1.0, 4.5],
        }
    }

    #[test]
    fn the_table_line_reads_the_summary_at_fixed_precision() {
        assert_eq!(
            table_line(&summary()),
            "  1000 characters,   100 ws subscribers × 20: tick p50/p99 0.90/3.33 ms (idle \
             0.31/1.70), latency p50/p99 1.10/7.90 ms, 6000 frames/s of 6000, 1.2 MB/s, skipped \
             3, resyncs 1, errors 0, server CPU ? (idle 0.40), loadgen CPU 0.25"
        );
    }

    #[test]
    fn the_json_fields_keep_their_names_and_order() {
        let text = serde_json::to_string(&summary()).unwrap();
        let at = |key: &str| text.find(&format!("\"{key}\":")).unwrap_or(usize::MAX);
        let keys = [
            "characters",
            "subscribers",
            "interest",
            "transport",
            "profile",
            "rate_divisor",
            "seconds",
            "decoded_subscribers",
            "idle_tick_p50_ms",
            "idle_tick_p99_ms",
            "idle_server_cpu_cores",
            "tick_p50_ms",
            "tick_p99_ms",
            "latency_p50_ms",
            "latency_p99_ms",
            "latency_max_ms",
            "frames_per_s",
            "bytes_per_s",
            "expected_frames_per_s",
            "skipped_ticks",
            "resyncs",
            "server_frames_dropped",
            "server_resyncs",
            "errors",
            "first_error",
            "decoded_frames",
            "server_cpu_cores",
            "loadgen_cpu_cores",
            "latency_p99_per_second_ms",
        ];
        assert!(keys.windows(2).all(|w| at(w[0]) < at(w[1])), "{text}");
        assert!(at(keys[28]) < text.len(), "{text}");
    }
}
