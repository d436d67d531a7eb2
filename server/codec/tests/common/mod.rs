//! Shared helpers of the codec's integration tests: the repository's test assets and the
//! stream vectors built from them.

#![allow(dead_code)]
#![allow(clippy::too_many_lines, reason = "a test reads as one scenario")]

use std::path::{Path, PathBuf};
use std::sync::Arc;

use rigstream_anim::Transform;
use rigstream_anim::glam::{Quat, Vec3};
use rigstream_assets::{Asset, Limits, import_file};
use rigstream_codec::{
    Channels, Encoder, Layout, LayoutSpec, PoseRef, Profile, StreamFile, channels_from_clip,
    encode_poses, sample_at_rate,
};

/// The repository root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// Imports a test asset (`bvh/…` or `gltf/…`).
pub fn asset(rel: &str, unit_scale: f32) -> Asset {
    import_file(
        &root().join("tests/assets").join(rel),
        unit_scale,
        &Limits::default(),
    )
    .unwrap_or_else(|e| panic!("{rel}: {e}"))
}

/// Every BVH in tests/assets with its unit scale, read from the manifest.
pub fn bvh_files() -> Vec<(String, f32)> {
    let text = std::fs::read_to_string(root().join("tests/assets/manifest.toml")).unwrap();
    let mut out = Vec::new();
    let mut cur: Option<String> = None;
    for line in text.lines() {
        if let Some(f) = line.strip_prefix("[files.\"") {
            cur = Some(f.trim_end_matches("\"]").to_string());
        }
        if let (Some(f), Some(u)) = (&cur, line.strip_prefix("unit_scale_m = ")) {
            out.push((f.clone(), u.trim().parse().unwrap()));
            cur = None;
        }
    }
    assert!(out.len() >= 15, "manifest lists {} BVH files", out.len());
    out
}

/// Samples clip `clip` of `asset` at `hz`, keeps the first `max_frames` and encodes them.
pub fn clip_stream(
    asset: &Asset,
    clip: usize,
    hz: f32,
    profile: Profile,
    max_frames: usize,
) -> (rigstream_codec::SampledPoses, StreamFile) {
    let c = &asset.clips[clip];
    let mut poses = sample_at_rate(&asset.skeleton, c, hz).unwrap();
    poses.truncate(max_frames);
    let channels = channels_from_clip(&asset.skeleton, c);
    let names: Vec<String> = (0..asset.skeleton.morph_weight_count())
        .map(|i| format!("weight{i}"))
        .collect();
    let stream = encode_poses(&asset.skeleton, &channels, &poses, hz, profile, names).unwrap();
    (poses, stream)
}

/// A synthetic three-joint character that exercises every channel kind: a moving world
/// transform, a scaled joint, two morph weights, the physics weight, and a rotation whose
/// largest component changes (a re-index).
pub fn synthetic_stream(profile: Profile, frames: usize) -> StreamFile {
    let parents = [rigstream_anim::NO_PARENT, 0, 1];
    let rest = [
        Transform::IDENTITY,
        Transform {
            translation: Vec3::new(0.0, 0.5, 0.0),
            ..Transform::IDENTITY
        },
        Transform {
            translation: Vec3::new(0.0, 0.4, 0.0),
            ..Transform::IDENTITY
        },
    ];
    let channels = [
        Channels {
            rotation: true,
            translation: true,
            scale: false,
        },
        Channels {
            rotation: true,
            translation: false,
            scale: true,
        },
        Channels {
            rotation: true,
            translation: false,
            scale: false,
        },
    ];
    let layout = Arc::new(
        Layout::build(
            &LayoutSpec {
                parents: &parents,
                rest: &rest,
                channels: &channels,
                world: Channels {
                    rotation: true,
                    translation: true,
                    scale: false,
                },
                morph_defaults: &[0.0, 0.0],
                physics: true,
            },
            profile,
        )
        .unwrap(),
    );
    let mut enc = Encoder::new(layout.clone());
    let mut out = Vec::new();
    for f in 0..frames {
        let t = f as f32 / 30.0;
        let world = Transform {
            translation: Vec3::new(10.0 + 1.3 * t, 0.0, -4.0 + 0.2 * t),
            rotation: Quat::from_rotation_y(0.4 * t),
            scale: Vec3::ONE,
        };
        let local = [
            Transform {
                translation: Vec3::new(0.02 * (3.0 * t).sin(), 1.0 + 0.03 * (6.0 * t).cos(), 0.0),
                // Turns past 90°, so w stops being the largest component.
                rotation: Quat::from_rotation_x(2.4 * t),
                scale: Vec3::ONE,
            },
            Transform {
                translation: rest[1].translation,
                rotation: Quat::from_euler(
                    rigstream_anim::glam::EulerRot::XYZ,
                    0.3 * t.sin(),
                    0.9 * t,
                    0.1,
                ),
                scale: Vec3::splat(1.0 + 0.2 * (2.0 * t).sin()),
            },
            Transform {
                translation: rest[2].translation,
                rotation: Quat::from_rotation_z(-0.7 * (1.5 * t).sin()),
                scale: Vec3::ONE,
            },
        ];
        let morph = [(2.0 * t).sin().abs(), 0.5 * (1.0 + (5.0 * t).cos())];
        let mut bytes = Vec::new();
        enc.encode(
            f as u64 * 2,
            &PoseRef {
                world,
                local: &local,
                morph: &morph,
                physics: (t / 2.0).min(1.0),
            },
            &mut bytes,
        )
        .unwrap();
        out.push((f as u64 * 2, bytes));
    }
    StreamFile {
        hz: 30.0,
        joint_names: vec!["root".into(), "spine".into(), "head".into()],
        morph_names: vec!["smile".into(), "blink".into()],
        layout,
        frames: out,
    }
}

/// The test vectors: (name, stream). Built from real mocap and glTF files in tests/assets
/// plus the synthetic stream.
pub fn vectors() -> Vec<(String, StreamFile)> {
    let cmu = asset("bvh/cmu_02_01_walk.bvh", 0.0564);
    let accad = asset("bvh/accad_male2_C3_run.bvh", 0.01);
    let cube = asset("gltf/AnimatedMorphCube.glb", 1.0);
    let fox = asset("gltf/Fox.glb", 1.0);
    vec![
        (
            "cmu_02_01_walk_exact_60".into(),
            clip_stream(&cmu, 0, 60.0, Profile::Exact, 90).1,
        ),
        (
            "cmu_02_01_walk_preview_30".into(),
            clip_stream(&cmu, 0, 30.0, Profile::Preview, 60).1,
        ),
        (
            "accad_c3_run_exact_60".into(),
            clip_stream(&accad, 0, 60.0, Profile::Exact, 90).1,
        ),
        (
            "accad_c3_run_raw_30".into(),
            clip_stream(&accad, 0, 30.0, Profile::Raw, 20).1,
        ),
        (
            "fox_run_preview_60".into(),
            clip_stream(&fox, 2, 60.0, Profile::Preview, 60).1,
        ),
        (
            "morph_cube_exact_30".into(),
            clip_stream(&cube, 0, 30.0, Profile::Exact, 60).1,
        ),
        (
            "synthetic_exact_30".into(),
            synthetic_stream(Profile::Exact, 60),
        ),
        (
            "synthetic_raw_30".into(),
            synthetic_stream(Profile::Raw, 10),
        ),
        (
            "cmu_02_01_walk_crowd_60".into(),
            clip_stream(&cmu, 0, 60.0, Profile::Crowd, 90).1,
        ),
        (
            "synthetic_crowd_30".into(),
            synthetic_stream(Profile::Crowd, 60),
        ),
    ]
}

/// The decoded values of a stream as the vectors store them: per frame, the world
/// transform (10 f32), each joint's local transform (10 f32: t xyz, r xyzw, s xyz), the
/// morph weights and the physics weight, as little-endian f32.
pub fn expected_bytes(stream: &StreamFile) -> Vec<u8> {
    let mut out = Vec::new();
    let put = |t: &Transform, out: &mut Vec<u8>| {
        for v in t
            .translation
            .to_array()
            .into_iter()
            .chain(t.rotation.to_array())
            .chain(t.scale.to_array())
        {
            out.extend_from_slice(&v.to_le_bytes());
        }
    };
    for (_, pose) in stream.decode_all().unwrap() {
        put(&pose.world, &mut out);
        for t in &pose.local {
            put(t, &mut out);
        }
        for w in &pose.morph {
            out.extend_from_slice(&w.to_le_bytes());
        }
        out.extend_from_slice(&pose.physics.to_le_bytes());
    }
    out
}
