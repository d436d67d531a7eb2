//! `rigstream mocap clean` on the shared CMU walk: figures as JSON, a BVH that imports back
//! with the cleaned frame count, and bad filter parameters refused by name.

use std::path::Path;
use std::process::Command;

use rigstream_assets::{Limits, import_file};

fn walk() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/cmu_02_01_walk.bvh")
}

fn rigstream(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_rigstream"))
        .args(args)
        .output()
        .expect("the rigstream binary runs")
}

#[test]
fn clean_reports_figures_and_writes_a_bvh_that_imports_back() {
    let dir = std::env::temp_dir().join(format!("rigstream-mocap-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("clean.bvh");
    let stack = dir.join("stack.json");
    std::fs::write(
        &stack,
        r#"{"filters": [{"kind": "spikes"}, {"kind": "butterworth", "cutoff_hz": 8, "order": 4}]}"#,
    )
    .unwrap();
    let input = walk();
    let o = rigstream(&[
        "mocap",
        "clean",
        input.to_str().unwrap(),
        "--unit-scale",
        "0.056444",
        "--stack",
        stack.to_str().unwrap(),
        "--filter",
        r#"{"kind": "trim", "start_s": 0.5, "end_s": 2.0}"#,
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(report["schema"], "rigstream.mocap-clean/1");
    assert_eq!(report["rate_hz"], 120.0);
    let filters = report["filters"].as_array().unwrap();
    assert_eq!(filters.len(), 3);
    assert_eq!(filters[1]["filter"], "butterworth");
    let energy = &filters[1]["figures"][0];
    assert!(energy["after"].as_f64().unwrap() < energy["before"].as_f64().unwrap());
    assert_eq!(report["frames_out"], 181);
    let back = import_file(&out, 0.056444, &Limits::default()).unwrap();
    let times = back.clips[0].rotations()[0].times();
    assert_eq!(times.len(), 181, "the trimmed take's frames");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_bad_parameter_is_refused_by_name() {
    let input = walk();
    let o = rigstream(&[
        "mocap",
        "clean",
        input.to_str().unwrap(),
        "--filter",
        r#"{"kind": "butterworth", "cutoff_hz": 90}"#,
    ]);
    assert_eq!(o.status.code(), Some(65));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("filters[0].cutoff_hz = 90"), "{err}");
    let o = rigstream(&[
        "mocap",
        "clean",
        input.to_str().unwrap(),
        "--filter",
        r#"{"kind": "loop", "start_s": 0, "end_s": 1}"#,
        "--live",
    ]);
    assert_eq!(o.status.code(), Some(65));
    assert!(String::from_utf8_lossy(&o.stderr).contains("cannot run live"));
}
