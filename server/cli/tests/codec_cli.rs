//! The `rigstream codec` commands as a user runs them: the real binary on a real BVH take,
//! encoding a stream file, decoding it to JSON, the bench report, and a clear error (not a
//! panic) for a stream that is not one.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn rigstream(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_rigstream"))
        .args(args)
        .current_dir(root())
        .output()
        .unwrap()
}

fn json_of(out: &Output) -> Value {
    assert!(
        out.status.success(),
        "exit {:?}: {}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

const WALK: &str = "tests/assets/bvh/cmu_02_01_walk.bvh";

fn temp(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("rigstream-codec-cli-{name}-{}", std::process::id()))
}

#[test]
fn encode_then_decode_gives_every_frame_of_the_take() {
    let stream = temp("walk.rgst");
    let s = stream.to_str().unwrap();
    let out = rigstream(&[
        "codec",
        "encode",
        WALK,
        "--unit-scale",
        "0.0564",
        "--hz",
        "30",
        "--profile",
        "preview",
        "--out",
        s,
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // One line says what was written.
    let said = String::from_utf8_lossy(&out.stdout);
    let bytes = std::fs::metadata(&stream).unwrap().len();
    assert!(
        said.starts_with(&format!("wrote {s}: ")) && said.contains(&format!("{bytes} bytes")),
        "{said}"
    );
    assert_eq!(said.lines().count(), 1, "{said}");
    let decoded = json_of(&rigstream(&["codec", "decode", s, "--json"]));
    assert_eq!(decoded["format"], "rigstream.stream/1");
    assert_eq!(decoded["hz"], 30.0);
    let joints = decoded["joints"].as_array().unwrap();
    let parents = decoded["parents"].as_array().unwrap();
    assert_eq!(joints.len(), parents.len());
    assert_eq!(parents[0], -1);
    let frames = decoded["frames"].as_array().unwrap();
    // The walk is 2.8 s long: about 85 frames at 30 Hz, ticks 0, 1, 2, …
    assert!((80..=90).contains(&frames.len()), "{} frames", frames.len());
    for (i, f) in frames.iter().enumerate() {
        assert_eq!(f["tick"], i as u64);
        let local = f["local"].as_array().unwrap();
        assert_eq!(local.len(), joints.len());
        for t in local {
            let t: Vec<f64> = t
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect();
            assert_eq!(t.len(), 10);
            let q = (t[3] * t[3] + t[4] * t[4] + t[5] * t[5] + t[6] * t[6]).sqrt();
            assert!((q - 1.0).abs() < 1e-4, "rotation of norm {q}");
        }
    }
    // Translations come out in metres: the hips of a 1.7 m CMU subject are well under 2 m
    // off the floor, not in the BVH's inches-like units.
    let hips_y = frames[0]["local"][0][1].as_f64().unwrap();
    assert!(hips_y > 0.3 && hips_y < 2.0, "hips at {hips_y} m");
    let _ = std::fs::remove_file(&stream);
}

#[test]
fn bench_reports_sizes_and_errors_within_the_bound_and_no_timing_skips_the_times() {
    let args = |timing: bool| {
        let mut a = vec![
            "codec",
            "bench",
            WALK,
            "--unit-scale",
            "0.0564",
            "--hz",
            "60",
            "--profile",
            "exact",
            "--json",
        ];
        if !timing {
            a.push("--no-timing");
        }
        a
    };
    let fast = json_of(&rigstream(&args(false)));
    assert_eq!(fast["format"], "rigstream.codec-bench/1");
    let avg = fast["bytes_per_joint"]["average"].as_f64().unwrap();
    assert!(avg > 0.5 && avg < 3.0, "{avg} bytes per joint");
    let e = &fast["error_m"];
    let bound = e["bound"].as_f64().unwrap();
    assert!(
        (bound - 1e-4).abs() < 1e-9,
        "exact is 0.1 mm, got {bound} m"
    );
    assert!(e["max"].as_f64().unwrap() <= bound);
    for k in [
        "encode_ns_per_character",
        "encode_batch16_ns_per_character",
        "decode_ns_per_character",
    ] {
        assert!(fast[k].is_null(), "{k} with --no-timing: {}", fast[k]);
    }
    assert!(fast["baseline_12bit"]["encode_ns_per_character"].is_null());
    // The baseline's bytes and error are still measured.
    assert!(fast["baseline_12bit"]["bytes_per_joint"].as_f64().unwrap() > avg);

    let timed = json_of(&rigstream(&args(true)));
    // The same encoder on the same poses: the sizes do not depend on timing.
    assert_eq!(timed["bytes_per_joint"], fast["bytes_per_joint"]);
    assert_eq!(timed["error_m"], fast["error_m"]);
    for k in [
        "encode_ns_per_character",
        "encode_batch16_ns_per_character",
        "decode_ns_per_character",
    ] {
        assert!(timed[k].as_f64().unwrap() > 0.0, "{k}: {}", timed[k]);
    }
}

#[test]
fn decoding_a_file_that_is_not_a_stream_is_a_clear_error() {
    let bad = temp("bad.rgst");
    std::fs::write(&bad, b"RGSX this is not a stream").unwrap();
    let out = rigstream(&["codec", "decode", bad.to_str().unwrap(), "--json"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad.rgst"), "{err}");
    assert!(err.to_lowercase().contains("magic"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    let _ = std::fs::remove_file(&bad);
}
