//! Malformed and hostile inputs give typed errors naming the file, never a panic or a hang;
//! synthetic glTF files cover what the real assets lack (8 weights per vertex, weights that
//! do not sum to 1, a skinned mesh with morph targets).

use std::path::{Path, PathBuf};

use base64::Engine;
use rigstream_anim::SkinningMethod;
use rigstream_anim::glam::Vec3;
use rigstream_assets::{
    AssetError, BufferSource, Limits, evaluate, import_bytes, import_file, import_gltf,
};
use serde_json::json;

fn asset(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/assets")
        .join(rel)
}

#[test]
fn truncated_glb_is_an_error_at_every_length() {
    let bytes = std::fs::read(asset("gltf/Fox.glb")).unwrap();
    let cuts: Vec<usize> = (0..64).chain((64..bytes.len()).step_by(997)).collect();
    for cut in cuts {
        let r = import_bytes("Fox.glb", &bytes[..cut], 1.0, &Limits::default());
        let err = r.expect_err("truncated file must not import");
        assert!(
            err.to_string().starts_with("Fox.glb"),
            "error names the file: {err}"
        );
    }
}

#[test]
fn glb_header_lengths_under_12_are_refused() {
    let mut bytes = std::fs::read(asset("gltf/RiggedSimple.glb")).unwrap();
    bytes[8..12].copy_from_slice(&7u32.to_le_bytes());
    let err = import_bytes("bad.glb", &bytes, 1.0, &Limits::default()).unwrap_err();
    assert!(matches!(err, AssetError::Gltf { .. }), "{err}");
}

fn with_buffer_uri(uri: &str) -> Vec<u8> {
    json!({
        "asset": {"version": "2.0"},
        "buffers": [{"uri": uri, "byteLength": 12}],
        "bufferViews": [{"buffer": 0, "byteLength": 12}],
        "accessors": [{"bufferView": 0, "componentType": 5126, "count": 1, "type": "VEC3", "min": [0,0,0], "max": [0,0,0]}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
        "nodes": [{"mesh": 0}],
    })
    .to_string()
    .into_bytes()
}

#[test]
fn buffer_uris_outside_the_asset_folder_are_refused() {
    let dir = asset("gltf");
    for uri in [
        "../bvh/cmu_02_01_walk.bvh",
        "/etc/passwd",
        "file:///etc/passwd",
        "%FF%FE.bin",
        "a/../../x.bin",
        "http://example.invalid/x.bin",
    ] {
        let err = import_gltf(
            "evil.gltf",
            &with_buffer_uri(uri),
            BufferSource::Folder(&dir),
            &Limits::default(),
        )
        .unwrap_err();
        assert!(matches!(err, AssetError::BadUri { .. }), "{uri}: {err}");
        assert!(err.to_string().contains("evil.gltf"));
    }
}

/// A glTF with one buffer holding `data`, as a data URI.
fn gltf_with(data: &[u8], mut doc: serde_json::Value) -> Vec<u8> {
    let uri = format!(
        "data:application/octet-stream;base64,{}",
        base64::engine::general_purpose::STANDARD.encode(data)
    );
    doc["asset"] = json!({"version": "2.0"});
    doc["buffers"] = json!([{"uri": uri, "byteLength": data.len()}]);
    doc.to_string().into_bytes()
}

fn floats(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|f| f.to_le_bytes()).collect()
}

#[test]
fn accessor_reading_past_its_buffer_is_refused() {
    let data = floats(&[0.0; 9]);
    let doc = json!({
        "bufferViews": [{"buffer": 0, "byteLength": 36}],
        "accessors": [{"bufferView": 0, "componentType": 5126, "count": 1000, "type": "VEC3", "min": [0,0,0], "max": [0,0,0]}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
        "nodes": [{"mesh": 0}],
    });
    let err =
        import_bytes("bad.gltf", &gltf_with(&data, doc), 1.0, &Limits::default()).unwrap_err();
    assert!(
        matches!(err, AssetError::BadAccessor { accessor: 0, .. }),
        "{err}"
    );
}

#[test]
fn wrong_accessor_type_for_positions_is_refused() {
    let data = floats(&[0.0; 9]);
    let doc = json!({
        "bufferViews": [{"buffer": 0, "byteLength": 36}],
        "accessors": [{"bufferView": 0, "componentType": 5126, "count": 9, "type": "SCALAR"}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
        "nodes": [{"mesh": 0}],
    });
    let err =
        import_bytes("bad.gltf", &gltf_with(&data, doc), 1.0, &Limits::default()).unwrap_err();
    assert!(
        matches!(
            err,
            AssetError::BadAccessor { .. } | AssetError::Gltf { .. }
        ),
        "{err}"
    );
}

#[test]
fn nan_key_times_and_values_are_refused() {
    for (times, values) in [
        ([0.0, f32::NAN], [0.0f32; 6]),
        ([0.0, 1.0], [0.0, f32::NAN, 0.0, 0.0, 0.0, 0.0]),
    ] {
        let mut data = floats(&times);
        data.extend(floats(&values));
        let doc = json!({
            "bufferViews": [{"buffer": 0, "byteLength": 8}, {"buffer": 0, "byteOffset": 8, "byteLength": 24}],
            "accessors": [
                {"bufferView": 0, "componentType": 5126, "count": 2, "type": "SCALAR"},
                {"bufferView": 1, "componentType": 5126, "count": 2, "type": "VEC3"}
            ],
            "nodes": [{}],
            "animations": [{"channels": [{"sampler": 0, "target": {"node": 0, "path": "translation"}}],
                            "samplers": [{"input": 0, "output": 1}]}],
        });
        let err =
            import_bytes("nan.gltf", &gltf_with(&data, doc), 1.0, &Limits::default()).unwrap_err();
        assert!(matches!(err, AssetError::Anim { .. }), "{err}");
    }
    let bvh = std::fs::read_to_string(asset("bvh/accad_male2_C3_run.bvh")).unwrap();
    let lines: Vec<&str> = bvh.lines().collect();
    let motion = lines
        .iter()
        .position(|l| l.starts_with("Frame Time"))
        .unwrap()
        + 5;
    let mut bad = lines.clone();
    let poisoned = lines[motion].replacen(' ', " nan ", 1);
    bad[motion] = &poisoned;
    let err = import_bytes(
        "nan.bvh",
        bad.join("\n").as_bytes(),
        1.0,
        &Limits::default(),
    )
    .unwrap_err();
    assert!(
        matches!(err, AssetError::Bvh { line, .. } if line == motion + 1),
        "{err}"
    );
}

#[test]
fn huge_counts_are_refused_by_limits() {
    let data = floats(&[0.0; 9]);
    let doc = json!({
        "bufferViews": [{"buffer": 0, "byteLength": 36}],
        "accessors": [{"bufferView": 0, "componentType": 5126, "count": 4_000_000_000u64, "type": "VEC3"}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
        "nodes": [{"mesh": 0}],
    });
    let err =
        import_bytes("huge.gltf", &gltf_with(&data, doc), 1.0, &Limits::default()).unwrap_err();
    assert!(
        matches!(err, AssetError::TooLarge { .. } | AssetError::Gltf { .. }),
        "{err}"
    );
    let small = Limits {
        max_file_bytes: 1000,
        ..Limits::default()
    };
    let err = import_file(&asset("gltf/Fox.glb"), 1.0, &small).unwrap_err();
    assert!(
        matches!(
            err,
            AssetError::TooLarge {
                what: "file size",
                ..
            }
        ),
        "{err}"
    );
}

#[test]
fn node_cycles_are_refused() {
    let doc = json!({"nodes": [{"children": [1]}, {"children": [0]}]});
    let err = import_bytes(
        "cycle.gltf",
        &gltf_with(&[0; 4], doc),
        1.0,
        &Limits::default(),
    )
    .unwrap_err();
    assert!(
        matches!(err, AssetError::Hierarchy { .. } | AssetError::Gltf { .. }),
        "{err}"
    );
}

#[test]
fn every_shared_asset_imports() {
    for dir in ["gltf", "bvh"] {
        for entry in std::fs::read_dir(asset(dir)).unwrap() {
            let path = entry.unwrap().path();
            let a = import_file(&path, 1.0, &Limits::default()).unwrap_or_else(|e| panic!("{e}"));
            assert!(a.skeleton.joint_count() > 0, "{}", path.display());
        }
    }
}

/// One skinned, morphed triangle: 2 joints (joint 1 translated +1 in x by the clip's only
/// key), 8 influence slots with weights that do not sum to 1, and one morph target with
/// weight 0.5 moving every vertex +2 in y.
fn synthetic(eight: bool) -> Vec<u8> {
    let mut d = Vec::new();
    d.extend(floats(&[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0])); // 0: positions (36)
    d.extend(floats(&[0.0, 2.0, 0.0, 0.0, 2.0, 0.0, 0.0, 2.0, 0.0])); // 36: morph deltas (36)
    let joints0: [u8; 12] = [0, 1, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0];
    d.extend(joints0); // 72: JOINTS_0 (12)
    d.extend(floats(&[
        0.1, 0.1, 0.0, 0.0, 0.3, 0.1, 0.0, 0.0, 0.0, 0.2, 0.0, 0.0,
    ])); // 84: WEIGHTS_0 (48)
    let joints1: [u8; 12] = [1, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0];
    d.extend(joints1); // 132: JOINTS_1 (12)
    d.extend(floats(&[
        0.2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.2, 0.0, 0.0, 0.0,
    ])); // 144: WEIGHTS_1 (48)
    d.extend(floats(&[0.0])); // 192: key time
    d.extend(floats(&[1.0, 0.0, 0.0])); // 196: joint 1 translation
    d.extend(floats(&[0.5])); // 208: morph weight
    let mut attrs = json!({"POSITION": 0, "JOINTS_0": 2, "WEIGHTS_0": 3});
    if eight {
        attrs["JOINTS_1"] = json!(4);
        attrs["WEIGHTS_1"] = json!(5);
    }
    let doc = json!({
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": 36}, {"buffer": 0, "byteOffset": 36, "byteLength": 36},
            {"buffer": 0, "byteOffset": 72, "byteLength": 12}, {"buffer": 0, "byteOffset": 84, "byteLength": 48},
            {"buffer": 0, "byteOffset": 132, "byteLength": 12}, {"buffer": 0, "byteOffset": 144, "byteLength": 48},
            {"buffer": 0, "byteOffset": 192, "byteLength": 4}, {"buffer": 0, "byteOffset": 196, "byteLength": 12},
            {"buffer": 0, "byteOffset": 208, "byteLength": 4}
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3", "min": [0,0,0], "max": [1,1,0]},
            {"bufferView": 1, "componentType": 5126, "count": 3, "type": "VEC3", "min": [0,2,0], "max": [0,2,0]},
            {"bufferView": 2, "componentType": 5121, "count": 3, "type": "VEC4"},
            {"bufferView": 3, "componentType": 5126, "count": 3, "type": "VEC4"},
            {"bufferView": 4, "componentType": 5121, "count": 3, "type": "VEC4"},
            {"bufferView": 5, "componentType": 5126, "count": 3, "type": "VEC4"},
            {"bufferView": 6, "componentType": 5126, "count": 1, "type": "SCALAR", "min": [0], "max": [0]},
            {"bufferView": 7, "componentType": 5126, "count": 1, "type": "VEC3"},
            {"bufferView": 8, "componentType": 5126, "count": 1, "type": "SCALAR"}
        ],
        "meshes": [{"primitives": [{"attributes": attrs, "targets": [{"POSITION": 1}]}],
                    "extras": {"targetNames": ["raise"]}}],
        "skins": [{"joints": [1, 2]}],
        "nodes": [{"mesh": 0, "skin": 0}, {"children": [2]}, {}],
        "scenes": [{"nodes": [0, 1]}],
        "animations": [{"channels": [
            {"sampler": 0, "target": {"node": 2, "path": "translation"}},
            {"sampler": 1, "target": {"node": 0, "path": "weights"}}
        ], "samplers": [{"input": 6, "output": 7}, {"input": 6, "output": 8}]}],
    });
    gltf_with(&d, doc)
}

#[test]
fn eight_unnormalised_weights_on_a_morphed_skinned_mesh() {
    let a = import_bytes("synthetic.gltf", &synthetic(true), 1.0, &Limits::default()).unwrap();
    assert_eq!(
        a.meshes[0]
            .primitive
            .influences
            .as_ref()
            .unwrap()
            .per_vertex(),
        8
    );
    assert_eq!(a.morph_target_names, vec![vec!["raise".to_string()]]);
    let pose = evaluate(&a, Some(0), 0.0, SkinningMethod::Linear).unwrap();
    // Weight on joint 1 (translated +1 x) after renormalisation over all 8 slots:
    // v0: (0.1 + 0.2) / 0.4, v1: 0.1 / 0.4, v2: (0.2 + 0.2) / 0.4.
    let w1 = [0.3 / 0.4, 0.1 / 0.4, 0.4 / 0.4];
    let base = [Vec3::ZERO, Vec3::X, Vec3::Y];
    for (v, p) in pose.meshes[0].positions.iter().enumerate() {
        let expect = base[v] + Vec3::new(w1[v], 1.0, 0.0);
        assert!((*p - expect).length() < 1e-6, "vertex {v}: {p} vs {expect}");
    }
    // The same file with 4 slots only: other weights, other result.
    let a4 = import_bytes(
        "synthetic4.gltf",
        &synthetic(false),
        1.0,
        &Limits::default(),
    )
    .unwrap();
    let p4 = evaluate(&a4, Some(0), 0.0, SkinningMethod::Linear).unwrap();
    assert!((p4.meshes[0].positions[0] - Vec3::new(0.5, 1.0, 0.0)).length() < 1e-6);
    // DQS agrees with LBS for pure translations.
    let dq = evaluate(&a, Some(0), 0.0, SkinningMethod::DualQuaternion).unwrap();
    for (x, y) in dq.meshes[0].positions.iter().zip(&pose.meshes[0].positions) {
        assert!((*x - *y).length() < 1e-5);
    }
}

/// A one-node glTF with one translation track (times 0 and `end`), its channel path, sampler
/// interpolation and animation extras as given.
fn one_track(end: f32, path: &str, interpolation: &str, extras: serde_json::Value) -> Vec<u8> {
    let mut data = floats(&[0.0, end]);
    data.extend(floats(&[0.0; 6]));
    let doc = json!({
        "bufferViews": [{"buffer": 0, "byteLength": 8}, {"buffer": 0, "byteOffset": 8, "byteLength": 24}],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 2, "type": "SCALAR"},
            {"bufferView": 1, "componentType": 5126, "count": 2, "type": "VEC3"}
        ],
        "nodes": [{}],
        "animations": [{"channels": [{"sampler": 0, "target": {"node": 0, "path": path}}],
                        "samplers": [{"input": 0, "output": 1, "interpolation": interpolation}],
                        "extras": extras}],
    });
    gltf_with(&data, doc)
}

#[test]
fn markers_come_from_animation_extras_and_bad_ones_are_dropped() {
    for markers in [
        json!([{"name": "left_foot", "time": 0.5}, {"name": "late", "time": 9.0}, {"name": 3}]),
        json!({"left_foot": 0.5, "late": 9.0, "bad": "x"}),
    ] {
        let file = one_track(2.0, "translation", "LINEAR", json!({"markers": markers}));
        let a = import_bytes("markers.gltf", &file, 1.0, &Limits::default()).unwrap();
        assert_eq!(a.clips[0].markers, vec![("left_foot".to_string(), 0.5)]);
    }
}

/// Imports a kept fuzzer input and checks it is refused with a message naming the problem.
fn assert_regression_refused(file: &str, needle: &str) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/regressions")
        .join(file);
    let err = import_file(&path, 1.0, &Limits::default()).unwrap_err();
    assert!(err.to_string().contains(needle), "{file}: {err}");
}

/// Found by the `import_gltf` fuzzer: an animation output accessor of the wrong type reached
/// the `gltf` crate's reader, which asserts the element size. Kept beside this file.
#[test]
fn regression_animation_output_of_the_wrong_type_is_an_error() {
    assert_regression_refused("fuzz_output_type_mismatch.glb", "animation output");
}

/// Found by the `import_gltf` fuzzer: a mesh attribute naming an accessor past the end made
/// the `gltf` crate's own validator index out of bounds. Kept beside this file.
#[test]
fn regression_attribute_accessor_out_of_range_is_an_error() {
    assert_regression_refused("fuzz_attribute_accessor_out_of_range.glb", "uses accessor");
}

/// Found by the `import_gltf` fuzzer: a buffer view whose byteStride is smaller than the
/// accessor's element (the spec forbids it; the `gltf` crate asserts it). The input (a
/// mutated RiggedFigure.glb, CC-BY 4.0 like its source) is kept beside this file.
#[test]
fn regression_stride_below_the_element_size_is_an_error() {
    assert_regression_refused(
        "fuzz_stride_below_element.glb",
        "smaller than its 16-byte elements",
    );
}

/// Found by the `import_gltf` fuzzer: an animation channel whose target node does not exist
/// made the `gltf` crate index its nodes unchecked and panic (caught, but as a parser panic
/// rather than an error naming the channel). The input (a mutated SimpleSkin.gltf) is kept
/// beside this file.
#[test]
fn regression_channel_to_a_missing_node_is_an_error() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/regressions/fuzz_channel_to_missing_node.gltf");
    let err = import_file(&path, 1.0, &Limits::default()).unwrap_err();
    assert!(
        !matches!(err, AssetError::ParserPanic { .. }),
        "refused before the parser: {err}"
    );
    assert!(
        err.to_string()
            .contains("animation 0 channel 0 targets node 4"),
        "{err}"
    );
}

/// Found by the `import_gltf` fuzzer: an animation channel whose target path is not one the
/// `gltf` crate knows made its accessor `unwrap` and panic. The input (a mutated
/// RiggedFigure.glb, CC-BY 4.0 like its source) is kept beside this file.
#[test]
fn regression_unknown_enum_values_are_errors_not_panics() {
    assert_regression_refused("fuzz_invalid_animation_path.glb", "unknown target path");
    for (path, interp) in [("scalexyz", "LINEAR"), ("translation", "SMOOTH")] {
        let file = one_track(1.0, path, interp, json!({}));
        let r =
            std::panic::catch_unwind(|| import_bytes("enum.gltf", &file, 1.0, &Limits::default()));
        let err = r.expect("no panic").unwrap_err();
        assert!(
            !matches!(err, AssetError::ParserPanic { .. }),
            "caught before the parser could panic: {err}"
        );
    }
}
