//! A short, bounded load run on loopback: `rigstream-loadgen --serve <rigstream>` against a
//! real server process, writing its JSON and SVG, and its thresholds passing and failing.

#![allow(clippy::too_many_lines, reason = "a test reads as one scenario")]

use std::path::PathBuf;
use std::process::{Command, Output};
use std::sync::Mutex;

/// One server run at a time: runs side by side on a small machine would starve each other's
/// frames.
static SERVER: Mutex<()> = Mutex::new(());

/// Exit status of a completed invocation whose threshold failed.
const THRESHOLD_FAILED: i32 = 99;

/// The `rigstream` binary of this build (built here if the workspace build did not yet).
fn rigstream_bin() -> PathBuf {
    let exe = PathBuf::from(env!("CARGO_BIN_EXE_rigstream-loadgen"));
    let bin = exe.with_file_name("rigstream");
    if !bin.exists() {
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let ok = Command::new(cargo)
            .args(["build", "-p", "rigstream-cli"])
            .status()
            .expect("run cargo build -p rigstream-cli")
            .success();
        assert!(ok, "cargo build -p rigstream-cli failed");
    }
    assert!(bin.exists(), "{} missing", bin.display());
    bin
}

/// A scratch file of this test process.
fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("rigstream-loadgen-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// `rigstream-loadgen --serve <rigstream> ARGS` from the repository root (for `assets/`),
/// one at a time.
fn serve_and_load(args: &[&str]) -> Output {
    let _one = SERVER
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    Command::new(env!("CARGO_BIN_EXE_rigstream-loadgen"))
        .current_dir(&root)
        .arg("--serve")
        .arg(rigstream_bin())
        .args(args)
        .output()
        .unwrap()
}

/// Stdout and stderr, for a failed assertion's message.
fn both(out: &Output) -> String {
    format!(
        "{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

#[test]
fn a_short_bounded_run_writes_json_and_a_plot() {
    let (json, svg) = (scratch("run.json"), scratch("run.svg"));
    let out = serve_and_load(&[
        "--characters",
        "60",
        "--subscribers",
        "8",
        "--interest",
        "20",
        "--seconds",
        "2",
        "--warmup",
        "0.5",
        "--decode-fraction",
        "0.25",
        "--threshold",
        "errors==0",
        "--threshold",
        "frames_ratio > 0",
        "--out",
        json.to_str().unwrap(),
        "--plot",
        svg.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}", both(&out));
    // The easy thresholds: a check table of two passing rows.
    assert!(
        stdout.contains("errors==0") && stdout.contains("frames_ratio > 0"),
        "{stdout}"
    );
    assert_eq!(stdout.matches("  PASS").count(), 2, "{stdout}");
    assert!(stdout.contains("all 2 threshold checks passed"), "{stdout}");
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    // The invocation: format tag, versions, start time, every flag, the thresholds' outcomes.
    assert_eq!(v["format"], "rigstream.loadgen/2");
    assert_eq!(v["loadgen_version"], env!("CARGO_PKG_VERSION"));
    assert_eq!(v["server_version"], env!("CARGO_PKG_VERSION"), "{v}");
    let started = v["started_at"].as_str().unwrap();
    assert!(
        started.len() == 20 && started.ends_with('Z') && started.as_bytes()[10] == b'T',
        "{started}"
    );
    let config = &v["config"];
    assert_eq!(config["characters"], 60);
    assert_eq!(config["seconds"], 2.0);
    assert_eq!(config["transport"], "ws");
    assert_eq!(config["token"], serde_json::Value::Null);
    assert_eq!(
        config["threshold"],
        serde_json::json!(["errors==0", "frames_ratio > 0"])
    );
    assert_eq!(v["passed"], true);
    let t = &v["thresholds"][0];
    assert_eq!(
        (
            &t["threshold"],
            &t["metric"],
            &t["op"],
            &t["bound"],
            &t["pass"]
        ),
        (
            &"errors==0".into(),
            &"errors".into(),
            &"==".into(),
            &0.0.into(),
            &true.into()
        )
    );
    assert_eq!(t["runs"][0]["measured"], 0.0);
    assert_eq!(t["runs"][0]["characters"], 60);
    let r = &v["runs"][0];
    assert!(r["frames_ratio"].as_f64().unwrap() > 0.5, "{r}");
    assert_eq!(r["characters"], 60);
    assert_eq!(r["subscribers"], 8);
    assert_eq!(r["errors"], 0, "{r}");
    assert_eq!(r["decoded_subscribers"], 2);
    assert!(r["decoded_frames"].as_u64().unwrap() > 0, "{r}");
    // Eight subscribers at 60 Hz for about 2 s: most frames arrive even on a loaded machine.
    let fps = r["frames_per_s"].as_f64().unwrap();
    assert!(fps > 8.0 * 60.0 * 0.5, "{fps} frames/s: {r}");
    assert!(r["latency_p99_ms"].as_f64().unwrap() > 0.0);
    assert!(r["tick_p99_ms"].as_f64().unwrap() > 0.0);
    let svg = std::fs::read_to_string(&svg).unwrap();
    assert!(
        svg.starts_with("<svg") && svg.contains("latency p99"),
        "an SVG plot"
    );
    // Only loopback servers are loaded.
    let refused = Command::new(env!("CARGO_BIN_EXE_rigstream-loadgen"))
        .args([
            "--http",
            "10.1.2.3:80",
            "--grpc",
            "10.1.2.3:81",
            "--token",
            "x",
            "--seconds",
            "1",
        ])
        .output()
        .unwrap();
    assert!(!refused.status.success());
    assert!(String::from_utf8_lossy(&refused.stderr).contains("loopback"));
}

#[test]
fn an_impossible_threshold_fails_the_run_with_status_99_and_a_fail_row() {
    let json = scratch("fail.json");
    let out = serve_and_load(&[
        "--characters",
        "10",
        "--subscribers",
        "2",
        "--seconds",
        "1",
        "--warmup",
        "0.2",
        "--threshold",
        "tick_p99_ms<0",
        "--threshold",
        "errors<=0",
        "--out",
        json.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(THRESHOLD_FAILED), "{}", both(&out));
    let fail_row = stdout
        .lines()
        .find(|l| l.starts_with("tick_p99_ms<0"))
        .unwrap_or_else(|| panic!("no check row: {stdout}"));
    assert!(fail_row.ends_with("FAIL"), "{fail_row}");
    assert!(stdout.contains("PASS"), "errors<=0 holds: {stdout}");
    assert!(
        stdout.contains("1 of 2 threshold checks failed: tick_p99_ms<0 in run 1 (10 characters)"),
        "{stdout}"
    );
    // The JSON is still written, and says so.
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    assert_eq!(v["passed"], false);
    assert_eq!(v["thresholds"][0]["pass"], false);
    assert_eq!(v["thresholds"][1]["pass"], true);
}

#[test]
fn a_bad_threshold_exits_64_before_anything_runs() {
    for (expr, why) in [
        ("tick_p99<16.7", "unknown metric `tick_p99`; accepted: "),
        ("frames_ratio>lots", "`lots` is not a finite number"),
        ("errors!=0", "the operator must be one of"),
    ] {
        // A server binary that does not exist: the threshold is refused before it is started.
        let out = Command::new(env!("CARGO_BIN_EXE_rigstream-loadgen"))
            .args(["--serve", "/nonexistent/rigstream", "--threshold", expr])
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(64), "{expr}: {stderr}");
        assert!(
            stderr.contains(&format!("bad threshold `{expr}`")) && stderr.contains(why),
            "{expr}: {stderr}"
        );
    }
    let help = Command::new(env!("CARGO_BIN_EXE_rigstream-loadgen"))
        .arg("--help")
        .output()
        .unwrap();
    let help = String::from_utf8_lossy(&help.stdout);
    assert!(
        help.contains("frames_ratio") && help.contains("tick_p99_ms") && help.contains("99"),
        "{help}"
    );
}

#[test]
fn a_camera_run_measures_bytes_per_viewer_and_what_it_displays_against_the_replayed_crowd() {
    let json = scratch("views.json");
    // 400 Foxes (a 40 m square), two viewers with cameras in it and a 2 Mbit/s budget that
    // pays for about 120 of the 200 they see: they decode, keep 30 ticks and compare them
    // with the crowd replayed here.
    let out = serve_and_load(&[
        "--characters",
        "400",
        "--subscribers",
        "2",
        "--view-budget",
        "250000",
        "--seconds",
        "3",
        "--warmup",
        "2",
        "--decode-fraction",
        "1",
        "--error-ticks",
        "30",
        "--threshold",
        "errors==0",
        "--threshold",
        "displayed_error_px_max<2.5",
        "--out",
        json.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", both(&out));
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let views = &v["runs"][0]["views"];
    assert_eq!(views["budget_bytes_per_s"], 250_000, "{views}");
    assert!(views["viewer_windows"].as_u64().unwrap() >= 2, "{views}");
    // Every message counts, and the budget holds within the window slack.
    let max = views["window_ratio_max"].as_f64().unwrap();
    assert!(max > 0.3 && max <= 1.25, "{views}");
    let d = &views["displayed"];
    assert_eq!(d["viewer_ticks"], 60, "two viewers × 30 ticks: {d}");
    assert!(d["error_samples"].as_u64().unwrap() > 100, "{d}");
    // The decoded poses are those of the same ticks of the same crowd: a wrong tick, asset
    // or scale would be pixels off at once.
    assert!(d["error_px_p50"].as_f64().unwrap() < 0.5, "{d}");
    assert!(d["error_px_p99"].as_f64().unwrap() <= 1.0, "{d}");
    assert!(
        d["displayed_mean"].as_f64().unwrap() < d["on_screen_mean"].as_f64().unwrap(),
        "the budget leaves some out: {d}"
    );
    assert_eq!(d["nearest_at_60hz_share"], 1.0, "{d}");
}

#[test]
fn camera_flags_are_checked_before_anything_runs() {
    for (args, says) in [
        (&["--view-budget", "10"][..], "--view-budget 10"),
        (
            &["--cameras", "--scenario", "x.toml"][..],
            "leave out --scenario",
        ),
        (&["--cameras", "--error-ticks", "0"][..], "--error-ticks"),
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_rigstream-loadgen"))
            .args([
                "--http",
                "127.0.0.1:1",
                "--grpc",
                "127.0.0.1:2",
                "--token",
                "t",
            ])
            .args(args)
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(64), "{args:?}: {}", both(&out));
        assert!(both(&out).contains(says), "{args:?}: {}", both(&out));
    }
}
