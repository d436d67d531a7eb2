//! A short, bounded load run on loopback: `rigstream-loadgen --serve <rigstream>` against a
//! real server process, writing its JSON and SVG.

use std::path::PathBuf;
use std::process::Command;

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
fn a_short_bounded_run_writes_json_and_a_plot() {
    let dir = std::env::temp_dir().join(format!("rigstream-loadgen-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (json, svg) = (dir.join("run.json"), dir.join("run.svg"));
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let out = Command::new(env!("CARGO_BIN_EXE_rigstream-loadgen"))
        .current_dir(&root)
        .arg("--serve")
        .arg(rigstream_bin())
        .args([
            "--characters",
            "60",
            "--subscribers",
            "8",
            "--interest",
            "20",
        ])
        .args([
            "--seconds",
            "2",
            "--warmup",
            "0.5",
            "--decode-fraction",
            "0.25",
        ])
        .arg("--out")
        .arg(&json)
        .arg("--plot")
        .arg(&svg)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let r = &v["runs"][0];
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
