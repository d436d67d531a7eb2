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

#[test]
fn a_take_exported_as_glb_and_as_bvh_reimports_to_the_same_poses() {
    use rigstream_anim::glam::{Affine3A, Vec3};
    use rigstream_anim::{SamplingCursor, Skeleton, local_to_model, sample_clip};
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let dir = std::env::temp_dir().join(format!("rigstream-mocap-glb-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (glb, bvh) = (dir.join("man.glb"), dir.join("man.bvh"));
    let input = root.join("assets/accad_male2_B3_walk.bvh");
    for out in [&glb, &bvh] {
        let o = rigstream(&[
            "mocap",
            "clean",
            input.to_str().unwrap(),
            "--unit-scale",
            "0.01",
            "--rate",
            "60",
            "--onto",
            root.join("assets/CesiumMan.glb").to_str().unwrap(),
            "--filter",
            r#"{"kind": "foot_lock"}"#,
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let a = import_file(&glb, 1.0, &Limits::default()).unwrap();
    let b = import_file(&bvh, 1.0, &Limits::default()).unwrap();
    let clip_a = &a.clips[a.find_clip("baked").expect("the baked animation")];
    let clip_b = &b.clips[0];
    let world = |sk: &Skeleton, clip: &rigstream_anim::Clip, t: f32| -> Vec<(String, Vec3)> {
        let mut pose = sk.rest_pose().to_vec();
        let mut cursor = SamplingCursor::new(clip);
        sample_clip(
            clip,
            sk,
            t,
            &mut cursor,
            &mut pose,
            &mut sk.default_morph_weights(),
        )
        .unwrap();
        let mut m = vec![Affine3A::IDENTITY; sk.joint_count()];
        local_to_model(sk, &pose, &Affine3A::IDENTITY, &mut m).unwrap();
        sk.names()
            .iter()
            .cloned()
            .zip(m.iter().map(|x| Vec3::from(x.translation)))
            .collect()
    };
    let (mut worst, mut compared) = (0.0f32, 0usize);
    for f in 0..=240 {
        let t = f as f32 / 60.0;
        let ja = world(&a.skeleton, clip_a, t);
        let jb: std::collections::HashMap<String, Vec3> =
            world(&b.skeleton, clip_b, t).into_iter().collect();
        for (name, p) in ja {
            if let Some(q) = jb.get(&name) {
                worst = worst.max(p.distance(*q));
                compared += 1;
            }
        }
    }
    assert!(compared >= 241 * 19, "joints compared by name: {compared}");
    // CesiumMan is about 1.5 m tall: 1e-4 of it.
    assert!(worst <= 1.5e-4, "the GLB and BVH exports part by {worst} m");
    std::fs::remove_dir_all(&dir).ok();
}
