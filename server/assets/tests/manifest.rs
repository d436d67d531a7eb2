//! Every file in tests/assets is described by tests/assets/manifest.toml, has its license
//! files, and matches what the manifest says; BVH unit scales put the rest skeleton at a human
//! size in metres.

use std::path::{Path, PathBuf};

use rigstream_anim::glam::Affine3A;
use rigstream_anim::local_to_model;
use rigstream_assets::{Limits, import_file};

fn dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/assets")
}

#[test]
fn manifest_describes_every_asset() {
    let text = std::fs::read_to_string(dir().join("manifest.toml")).unwrap();
    let manifest: toml::Table = toml::from_str(&text).unwrap();
    let files = manifest["files"].as_table().unwrap();
    let mut on_disk = Vec::new();
    for sub in ["gltf", "bvh"] {
        for e in std::fs::read_dir(dir().join(sub)).unwrap() {
            on_disk.push(format!(
                "{sub}/{}",
                e.unwrap().file_name().to_string_lossy()
            ));
        }
    }
    on_disk.sort();
    let mut listed: Vec<String> = files.keys().cloned().collect();
    listed.sort();
    assert_eq!(on_disk, listed, "manifest lists exactly the files on disk");
    for (rel, entry) in files {
        for lic in entry["license_files"].as_array().unwrap() {
            assert!(
                dir().join(lic.as_str().unwrap()).exists(),
                "{rel}: license file {lic}"
            );
        }
        let int = |k: &str| entry.get(k).and_then(|v| v.as_integer());
        let scale = entry
            .get("unit_scale_m")
            .and_then(|v| v.as_float())
            .unwrap_or(1.0) as f32;
        let a = import_file(&dir().join(rel), scale, &Limits::default()).unwrap();
        if rel.starts_with("bvh/") {
            let joints = a.end_site.iter().filter(|e| !**e).count() as i64;
            assert_eq!(Some(joints), int("joints"), "{rel}: joints");
            assert_eq!(
                Some(a.skeleton.joint_count() as i64 - joints),
                int("end_sites"),
                "{rel}"
            );
            let mut model = vec![Affine3A::IDENTITY; a.skeleton.joint_count()];
            local_to_model(
                &a.skeleton,
                a.skeleton.rest_pose(),
                &Affine3A::IDENTITY,
                &mut model,
            )
            .unwrap();
            let extent = (0..3)
                .map(|k| {
                    let v = model.iter().map(|m| m.translation[k]);
                    v.clone().fold(f32::MIN, f32::max) - v.fold(f32::MAX, f32::min)
                })
                .fold(0.0, f32::max);
            assert!(
                (1.0..2.3).contains(&extent),
                "{rel}: rest skeleton {extent} m tall at unit scale {scale}"
            );
        } else {
            assert_eq!(Some(a.skins.len() as i64), int("skins"), "{rel}: skins");
            assert_eq!(Some(a.clips.len() as i64), int("clips"), "{rel}: clips");
            let verts: usize = a.meshes.iter().map(|m| m.primitive.vertex_count()).sum();
            assert_eq!(Some(verts as i64), int("vertices"), "{rel}: vertices");
        }
    }
}
