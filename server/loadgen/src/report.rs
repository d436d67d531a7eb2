//! What a run reports: its summary, printed as one line of the table, and the JSON file of
//! an invocation (format tag, versions, start time, configuration, threshold outcomes, runs).

use std::path::Path;
use std::time::{SystemTime, UNIX_EPOCH};

use serde::Serialize;

use crate::BoxError;
use crate::cli::Args;
use crate::soak::SoakSummary;
use crate::threshold::Outcome;

/// The JSON file's format tag: a new number when a field changes meaning or goes away (new
/// fields do not change it). `/1` was the untagged `{"runs": [...]}`.
pub const FORMAT: &str = "rigstream.loadgen/2";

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
    /// `frames_per_s / expected_frames_per_s`: the share of expected frames that arrived
    /// (1 when none were expected).
    pub frames_ratio: f64,
    /// Ticks the server told subscribers it skipped.
    pub skipped_ticks: u64,
    /// Frames that skipped ticks.
    pub resyncs: u64,
    /// Frames the server dropped on full subscriber queues (its counter's growth).
    pub server_frames_dropped: f64,
    /// Resyncs the server counted.
    pub server_resyncs: f64,
    /// Distinct frames the server built per second (subscribers with equal interest share
    /// one: `server_frames_sent_per_s / server_frames_built_per_s` is the sharing).
    pub server_frames_built_per_s: f64,
    /// Frames the server queued to subscribers per second.
    pub server_frames_sent_per_s: f64,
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
    /// A camera run (`--cameras`, `--view-budget`): bytes per viewer and what was displayed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub views: Option<ViewSummary>,
}

/// What the subscribers of a camera run received and displayed.
#[derive(Debug, Serialize, Clone)]
pub struct ViewSummary {
    /// The budget each view stated (none: the fixed-options baseline).
    pub budget_bytes_per_s: Option<u32>,
    /// Viewer windows: subscribers × whole seconds of the measured phase.
    pub viewer_windows: usize,
    /// Bytes one viewer received in one window (everything it was sent): p1.
    pub window_bytes_p1: f64,
    /// The mean over the windows.
    pub window_bytes_mean: f64,
    /// p99 over the windows.
    pub window_bytes_p99: f64,
    /// The largest window.
    pub window_bytes_max: f64,
    /// `window_bytes_p99 / budget`.
    pub window_ratio_p99: Option<f64>,
    /// `window_bytes_max / budget`.
    pub window_ratio_max: Option<f64>,
    /// `window_bytes_p1 / budget`: how much of the budget the leanest windows used.
    pub window_ratio_p1: Option<f64>,
    /// The decoding viewers' displayed ticks against the crowd replayed.
    pub displayed: crate::displayed::DisplayedReport,
}

/// The JSON file of one invocation. Fields are written in this order; tools read them by
/// name.
#[derive(Debug, Serialize)]
pub struct Document<'a> {
    /// [`FORMAT`].
    pub format: &'static str,
    /// This tool's version.
    pub loadgen_version: &'static str,
    /// The server's version, when it tells one (`--serve BIN`: `BIN --version`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub server_version: Option<&'a str>,
    /// When the invocation started, UTC, RFC 3339.
    pub started_at: &'a str,
    /// Every flag's value (the token redacted).
    pub config: &'a Args,
    /// Whether every threshold held in every run (true without thresholds).
    pub passed: bool,
    /// Each `--threshold` and its check in each run.
    pub thresholds: &'a [Outcome],
    /// The runs' summaries, in run order.
    pub runs: &'a [RunSummary],
}

/// The soak's JSON file's format tag (`--soak`), a new number when a field changes meaning.
pub const SOAK_FORMAT: &str = "rigstream.loadgen.soak/1";

/// The JSON file of a soak (`--soak`). Fields are written in this order; tools read them by
/// name.
#[derive(Debug, Serialize)]
pub struct SoakDocument<'a> {
    /// [`SOAK_FORMAT`].
    pub format: &'static str,
    /// This tool's version.
    pub loadgen_version: &'static str,
    /// The server's version, when it tells one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub server_version: Option<&'a str>,
    /// When the soak started, UTC, RFC 3339.
    pub started_at: &'a str,
    /// Every flag's value (the token redacted).
    pub config: &'a Args,
    /// Whether every threshold held.
    pub passed: bool,
    /// Each `--threshold` and its check.
    pub thresholds: &'a [Outcome],
    /// The soak's figures and samples.
    pub soak: &'a SoakSummary,
}

/// Writes a soak's document, pretty-printed.
pub fn write_soak_json(path: &Path, doc: &SoakDocument<'_>) -> Result<(), BoxError> {
    std::fs::write(path, serde_json::to_string_pretty(doc)?)?;
    Ok(())
}

/// Writes the document, pretty-printed.
pub fn write_json(path: &Path, doc: &Document<'_>) -> Result<(), BoxError> {
    std::fs::write(path, serde_json::to_string_pretty(doc)?)?;
    Ok(())
}

/// `t` as RFC 3339 UTC to the second, e.g. `2026-12-14T09:05:00Z` (the civil date from the
/// day count since 1970 by the proleptic Gregorian 400-year era arithmetic).
pub fn rfc3339_utc(t: SystemTime) -> String {
    let secs = t.duration_since(UNIX_EPOCH).map_or(0, |d| d.as_secs());
    let (days, rem) = (secs / 86_400, secs % 86_400);
    // Days since 0000-03-01, so that a leap day ends its year.
    let z = days + 719_468;
    let (era, doe) = (z / 146_097, z % 146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = era * 400 + yoe + u64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}Z",
        rem / 3600,
        rem / 60 % 60,
        rem % 60
    )
}

/// Prints the run's line of the table, the views' line of a camera run, and its first error.
pub fn print_run(r: &RunSummary) {
    println!("{}", table_line(r));
    if let Some(v) = &r.views {
        println!("  {}", view_line(v));
    }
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

/// A camera run: bytes per viewer-second against the budget, and what was displayed.
fn view_line(v: &ViewSummary) -> String {
    let d = &v.displayed;
    let ratio = |x: Option<f64>| x.map_or("-".into(), |x| format!("{x:.3}"));
    format!(
        "views: budget {}, bytes per viewer-second p1/mean/p99/max {:.0}/{:.0}/{:.0}/{:.0} (× budget p1 {}, p99 {}, max {}); displayed error p50/p99/max {:.3}/{:.3}/{:.3} px over {} character-ticks; on screen {:.0}, displayed {:.0}, within 1 px {:.0} per viewer-tick; nearest {} at 60 Hz {:.4} (all of them {:.4})",
        v.budget_bytes_per_s
            .map_or("none".into(), |b| format!("{b} B/s")),
        v.window_bytes_p1,
        v.window_bytes_mean,
        v.window_bytes_p99,
        v.window_bytes_max,
        ratio(v.window_ratio_p1),
        ratio(v.window_ratio_p99),
        ratio(v.window_ratio_max),
        d.error_px_p50,
        d.error_px_p99,
        d.error_px_max,
        d.error_samples,
        d.on_screen_mean,
        d.displayed_mean,
        d.within_1px_mean,
        crate::displayed::NEAREST,
        d.nearest_at_60hz_share,
        d.nearest_all_share,
    )
}

#[cfg(test)]
pub(crate) mod tests {
    use std::time::Duration;

    use super::*;

    /// A run's summary with every field set, for the tests of this crate.
    pub(crate) fn summary() -> RunSummary {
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
            frames_ratio: 5999.5 / 6000.0,
            skipped_ticks: 3,
            resyncs: 1,
            server_frames_dropped: 0.0,
            server_resyncs: 1.0,
            server_frames_built_per_s: 60.0,
            server_frames_sent_per_s: 6000.0,
            errors: 0,
            first_error: None,
            decoded_frames: 120,
            server_cpu_cores: None,
            loadgen_cpu_cores: Some(0.25),
            latency_p99_per_second_ms: vec![1.0, 4.5],
            views: None,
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
            "frames_ratio",
            "skipped_ticks",
            "resyncs",
            "server_frames_dropped",
            "server_resyncs",
            "server_frames_built_per_s",
            "server_frames_sent_per_s",
            "errors",
            "first_error",
            "decoded_frames",
            "server_cpu_cores",
            "loadgen_cpu_cores",
            "latency_p99_per_second_ms",
        ];
        assert!(keys.windows(2).all(|w| at(w[0]) < at(w[1])), "{text}");
        assert!(at(keys[29]) < text.len(), "{text}");
    }

    #[test]
    fn timestamps_are_rfc3339_utc_across_leap_days_and_eras() {
        let at = |secs: u64| rfc3339_utc(UNIX_EPOCH + Duration::from_secs(secs));
        assert_eq!(at(0), "1970-01-01T00:00:00Z");
        assert_eq!(at(951_782_400), "2000-02-29T00:00:00Z");
        assert_eq!(at(951_868_799), "2000-02-29T23:59:59Z");
        assert_eq!(at(1_709_251_199), "2024-02-29T23:59:59Z");
        assert_eq!(at(1_709_251_200), "2024-03-01T00:00:00Z");
        assert_eq!(at(1_797_465_600), "2026-12-17T00:00:00Z");
        assert_eq!(at(4_107_542_400), "2100-03-01T00:00:00Z");
        assert_eq!(at(253_402_300_799), "9999-12-31T23:59:59Z");
    }
}
