//! The two-minute soak: `rigstream-loadgen --soak` against a real debug server (100 characters
//! × 10 subscribers, churn every 5 s), its slopes over the second minute and the database's
//! growth in quiet rounds checked by thresholds, its JSON checked for what the churn did.
//!
//! The bounds (docs/load-testing.md, "Soak") sit well above what three runs on a loaded
//! 2-core VM measured and well below what a leak at this churn would give: one subscriber's
//! fd, thread or queues kept per departure is 36 a minute here.

#![allow(clippy::too_many_lines, reason = "a test reads as one scenario")]

use std::path::PathBuf;
use std::process::Command;

/// The soak's thresholds: RSS, fds and threads over the second minute, the database's growth
/// with ticks and subscribers alone, and no subscriber the server still counts after all left.
const THRESHOLDS: [&str; 7] = [
    "rss_slope_mb_per_min<3",
    "fds_slope_per_min<6",
    "threads_slope_per_min<4",
    "db_quiet_bytes_per_1k_ticks<30000",
    "server_subscribers_after==0",
    "api_errors==0",
    "errors==0",
];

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

#[test]
fn a_two_minute_soak_with_churn_reaches_a_plateau() {
    let dir = std::env::temp_dir().join(format!("rigstream-loadgen-soak-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (json, svg) = (dir.join("soak.json"), dir.join("soak.svg"));
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_rigstream-loadgen"));
    cmd.current_dir(&root)
        .arg("--serve")
        .arg(rigstream_bin())
        .args([
            "--soak",
            "--characters",
            "100",
            "--subscribers",
            "10",
            "--interest",
            "20",
            "--seconds",
            "120",
            "--slope-last",
            "60",
            "--warmup",
            "1",
            "--sample-every",
            "2",
            "--churn-every",
            "5",
            "--upload-every",
            "10",
            "--commands-per-s",
            "5",
            "--character-churn",
            "0.05",
            "--quiet-share",
            "0.5",
        ])
        .arg("--out")
        .arg(&json)
        .arg("--plot")
        .arg(&svg);
    for t in THRESHOLDS {
        cmd.args(["--threshold", t]);
    }
    let out = cmd.output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let both = format!("{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "{both}");
    assert!(
        stdout.contains(&format!("all {} threshold checks passed", THRESHOLDS.len())),
        "{both}"
    );
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    assert_eq!(v["format"], "rigstream.loadgen.soak/1");
    assert_eq!(v["passed"], true);
    let s = &v["soak"];
    let n = |k: &str| s[k].as_f64().unwrap_or_else(|| panic!("{k}: {s}"));
    // The churn happened: 24 rounds of one subscriber in ten replaced, characters and
    // commands in the busy ones, uploads of new and known content.
    assert!(n("churn_rounds") >= 20.0, "{s}");
    // Every subscriber that opened was closed: 20 and more by churn, the last 10 at the end.
    assert!(n("subscribers_left") >= 30.0, "{s}");
    assert_eq!(n("subscribers_joined"), n("subscribers_left"), "{s}");
    assert!(n("busy_rounds") >= 1.0 && n("busy_rounds") < n("churn_rounds"));
    assert!(n("spawned") >= 5.0 && n("despawned") >= 5.0, "{s}");
    assert!(n("commands") >= 20.0, "{s}");
    assert!(
        n("new_uploads") >= 1.0 && n("uploads") > n("new_uploads"),
        "{s}"
    );
    assert_eq!(
        n("journaled"),
        n("commands") + n("spawned") + n("despawned")
    );
    // New content is stored once, as is; the Fox again adds nothing.
    let stored = n("store_bytes_per_new_upload_byte");
    assert!((stored - 1.0).abs() < 1e-9, "{stored}");
    assert!(n("quiet_ticks") > 1000.0, "{s}");
    // A sample every 2 s, and the server's own counts in them.
    let samples = s["samples"].as_array().unwrap();
    assert!(samples.len() >= 55, "{}", samples.len());
    assert!(
        samples
            .iter()
            .all(|x| x["rss_bytes"].as_f64().unwrap() > 1e6
                && x["open_fds"].as_f64().unwrap() > 0.0
                && x["threads"].as_f64().unwrap() > 0.0
                && x["db_used_bytes"].as_u64().unwrap() > 0)
    );
    assert!(n("ticks") > 60.0 * 60.0, "{s}");
    assert!(s["run"]["frames_ratio"].as_f64().unwrap() > 0.5, "{s}");
    let svg = std::fs::read_to_string(&svg).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("RSS") && svg.contains("threads"));
}

#[test]
fn a_soak_without_a_data_dir_or_with_a_sweep_is_refused() {
    let run = |args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_rigstream-loadgen"))
            .args(args)
            .output()
            .unwrap()
    };
    let sweep = run(&[
        "--serve",
        "/nonexistent/rigstream",
        "--soak",
        "--sweep",
        "10,20",
    ]);
    assert!(!sweep.status.success());
    assert!(String::from_utf8_lossy(&sweep.stderr).contains("--soak runs one crowd"));
    let window = run(&[
        "--serve",
        "/nonexistent/rigstream",
        "--soak",
        "--seconds",
        "10",
        "--slope-last",
        "20",
    ]);
    assert!(String::from_utf8_lossy(&window.stderr).contains("--slope-last"));
    // A running server's database is only found with --data-dir.
    let running = run(&[
        "--soak",
        "--seconds",
        "60",
        "--http",
        "127.0.0.1:9",
        "--grpc",
        "127.0.0.1:9",
        "--token",
        "x",
    ]);
    assert!(!running.status.success());
    assert!(
        String::from_utf8_lossy(&running.stderr).contains("--data-dir"),
        "{}",
        String::from_utf8_lossy(&running.stderr)
    );
    // The soak's metrics are thresholds like any other: a misspelt one is refused with 64.
    let bad = run(&[
        "--serve",
        "/nonexistent/rigstream",
        "--threshold",
        "rss_slope<1",
    ]);
    assert_eq!(bad.status.code(), Some(64));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("rss_slope_mb_per_min"));
}
