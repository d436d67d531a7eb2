//! Encode → decode on every clip in tests/assets: the profile's error bound holds, chains
//! can be joined mid-stream, and bad input leaves the decoder as it was.

mod common;

use std::sync::Arc;

use proptest::prelude::*;
use rigstream_anim::glam::{Quat, Vec3};
use rigstream_anim::{NO_PARENT, Transform};
use rigstream_codec::{
    Channels, CodecError, DecodedPose, Decoder, Encoder, ErrorStats, Layout, LayoutSpec, PoseRef,
    Profile,
};

fn measure(
    parents: &[u16],
    poses: &[(Vec<Transform>, Vec<f32>)],
    stream: &rigstream_codec::StreamFile,
) -> f32 {
    let decoded = stream.decode_all().unwrap();
    let mut stats = ErrorStats::new();
    for ((orig, _), (_, dec)) in poses.iter().zip(&decoded) {
        stats.add(
            parents,
            (&Transform::IDENTITY, &dec.world),
            (orig, &dec.local),
        );
    }
    stats.summary().max_m
}

#[test]
fn error_bound_holds_on_every_test_bvh_at_30_and_60_hz() {
    for (file, scale) in common::bvh_files() {
        let asset = common::asset(&file, scale);
        for hz in [30.0, 60.0] {
            for profile in [Profile::Exact, Profile::Preview] {
                let (poses, stream) = common::clip_stream(&asset, 0, hz, profile, usize::MAX);
                let max = measure(asset.skeleton.parents(), &poses, &stream);
                assert!(
                    max <= profile.bound_m(),
                    "{file} @ {hz} Hz {}: max error {max} m over {} m",
                    profile.name(),
                    profile.bound_m()
                );
            }
        }
    }
}

/// Error diffusion (the encoder's choice of rounding down the chain) must leave smaller
/// errors than rounding to the nearest unit, on real mocap, at the same precision and for
/// about the same bytes.
#[test]
fn error_diffusion_lowers_the_error_at_the_same_precision() {
    let asset = common::asset("bvh/cmu_02_01_walk.bvh", 0.0564);
    let clip = &asset.clips[0];
    let poses = rigstream_codec::sample_at_rate(&asset.skeleton, clip, 60.0).unwrap();
    let channels = rigstream_codec::channels_from_clip(&asset.skeleton, clip);
    let spec = LayoutSpec {
        parents: asset.skeleton.parents(),
        rest: asset.skeleton.rest_pose(),
        channels: &channels,
        world: Channels::NONE,
        morph_defaults: &[],
        physics: false,
    };
    // Margin 1: fine enough that neither run needs refinements, so only the rounding differs.
    let layout = Arc::new(Layout::build_with_margin(&spec, Profile::Exact, 1.0).unwrap());
    let run = |diffusion: bool| {
        let mut enc = Encoder::new(layout.clone());
        enc.set_error_diffusion(diffusion);
        let mut frames = Vec::new();
        for (tick, (local, _)) in poses.iter().enumerate() {
            let mut bytes = Vec::new();
            let pose = PoseRef {
                world: Transform::IDENTITY,
                local,
                morph: &[],
                physics: 0.0,
            };
            enc.encode(tick as u64, &pose, &mut bytes).unwrap();
            frames.push((tick as u64, bytes));
        }
        assert_eq!(enc.refinements(), 0, "diffusion {diffusion}: refined");
        let size: usize = frames.iter().map(|(_, f)| f.len()).sum();
        let stream = rigstream_codec::StreamFile {
            hz: 60.0,
            joint_names: asset.skeleton.names().to_vec(),
            morph_names: vec![],
            layout: layout.clone(),
            frames,
        };
        (measure(asset.skeleton.parents(), &poses, &stream), size)
    };
    let (nearest, nearest_bytes) = run(false);
    let (diffused, diffused_bytes) = run(true);
    assert!(
        diffused < 0.8 * nearest,
        "max error {diffused} m with diffusion, {nearest} m without"
    );
    assert!(
        (diffused_bytes as f64) < 1.05 * nearest_bytes as f64,
        "{diffused_bytes} bytes with diffusion, {nearest_bytes} without"
    );
}

/// Every glTF clip at its file's size keeps the `exact` bound: the Fox is modelled in
/// centimetres and imported at 78 m, joints up to 78 m from the origin, where the f32
/// bound check's own rounding (about 5e-5 m) passes its 5 % slack; the encoder checks such
/// joints again in f64 (1.0101e-4 and 1.0127e-4 m on the Fox's first and third clips with
/// the f32 check alone).
#[test]
fn regression_error_bound_holds_on_every_gltf_clip_at_its_files_size() {
    let dir = common::root().join("tests/assets/gltf");
    for entry in std::fs::read_dir(&dir).unwrap() {
        let name = entry.unwrap().file_name().into_string().unwrap();
        let asset = common::asset(&format!("gltf/{name}"), 1.0);
        for clip in 0..asset.clips.len() {
            let (poses, stream) = common::clip_stream(&asset, clip, 60.0, Profile::Exact, 240);
            let max = measure(asset.skeleton.parents(), &poses, &stream);
            assert!(max <= 1e-4, "{name} clip {clip}: {max} m");
        }
    }
}

#[test]
fn raw_profile_is_lossless() {
    let asset = common::asset("bvh/cmu_02_01_walk.bvh", 0.0564);
    let (poses, stream) = common::clip_stream(&asset, 0, 60.0, Profile::Raw, 30);
    for ((orig, _), (_, dec)) in poses.iter().zip(stream.decode_all().unwrap()) {
        assert_eq!(orig, &dec.local);
    }
}

#[test]
fn encoder_keyframe_mid_stream_matches_the_continuous_decoder() {
    let asset = common::asset("bvh/cmu_16_11_walk_veer_left.bvh", 0.0564);
    let (poses, stream) = common::clip_stream(&asset, 0, 60.0, Profile::Exact, 120);
    let layout = stream.layout.clone();
    let mut enc = Encoder::new(layout.clone());
    let mut continuous = Decoder::new(layout.clone());
    let mut late = Decoder::new(layout.clone());
    let (mut a, mut b) = (DecodedPose::new(&layout), DecodedPose::new(&layout));
    let mut joined = 0;
    for (tick, (local, morph)) in poses.iter().enumerate() {
        let tick = tick as u64;
        let mut frame = Vec::new();
        enc.encode(
            tick,
            &PoseRef {
                world: Transform::IDENTITY,
                local,
                morph,
                physics: 0.0,
            },
            &mut frame,
        )
        .unwrap();
        assert_eq!(frame, stream.frames[tick as usize].1, "shared chain bytes");
        continuous.decode(tick, &frame).unwrap();
        if tick == 40 {
            let mut key = Vec::new();
            enc.keyframe(&mut key).unwrap();
            late.decode(tick, &key).unwrap();
        } else if tick > 40 {
            late.decode(tick, &frame).unwrap();
        }
        if tick >= 40 {
            continuous.pose(&mut a).unwrap();
            late.pose(&mut b).unwrap();
            assert_eq!(a, b, "tick {tick}");
            joined += 1;
        }
    }
    assert_eq!(joined, 80);
}

#[test]
fn a_rejected_frame_leaves_the_decoder_as_it_was() {
    let stream = common::synthetic_stream(Profile::Exact, 20);
    let layout = stream.layout.clone();
    let mut dec = Decoder::new(layout.clone());
    let mut reference = Decoder::new(layout.clone());
    for (i, (tick, frame)) in stream.frames.iter().enumerate() {
        if i == 7 {
            // Truncated, then out of sequence, then garbage: all refused.
            assert_eq!(
                dec.decode(*tick, &frame[..frame.len() / 2])
                    .unwrap_err()
                    .code(),
                "truncated"
            );
            assert_eq!(
                dec.decode(*tick + 100, frame).unwrap_err().code(),
                "out_of_sequence"
            );
            assert!(dec.decode(*tick, &[0x1f, 0xff]).is_err());
        }
        dec.decode(*tick, frame).unwrap();
        reference.decode(*tick, frame).unwrap();
    }
    let (mut a, mut b) = (DecodedPose::new(&layout), DecodedPose::new(&layout));
    dec.pose(&mut a).unwrap();
    reference.pose(&mut b).unwrap();
    assert_eq!(a, b);
}

#[test]
fn encoder_refuses_bad_poses_without_changing_the_chain() {
    let stream = common::synthetic_stream(Profile::Exact, 3);
    let mut enc = Encoder::new(stream.layout.clone());
    let local: Vec<Transform> = stream.layout.nodes[1..].iter().map(|n| n.default).collect();
    let ok = PoseRef {
        world: Transform::IDENTITY,
        local: &local,
        morph: &[0.0, 0.0],
        physics: 0.0,
    };
    let mut out = Vec::new();
    enc.encode(5, &ok, &mut out).unwrap();
    let before = enc.clone();
    let two = vec![Transform::IDENTITY; 2];
    let cases: Vec<(PoseRef<'_>, u64, &str)> = vec![
        (PoseRef { local: &two, ..ok }, 6, "pose_mismatch"),
        (
            PoseRef {
                morph: &[0.0],
                ..ok
            },
            6,
            "pose_mismatch",
        ),
        (
            PoseRef {
                physics: f32::NAN,
                ..ok
            },
            6,
            "unrepresentable",
        ),
        (ok, 5, "pose_mismatch"),
    ];
    for (p, tick, code) in cases {
        let mut buf = Vec::new();
        let err: CodecError = enc.encode(tick, &p, &mut buf).unwrap_err();
        assert_eq!(err.code(), code, "{err}");
        assert!(buf.is_empty());
    }
    let mut nan = local.clone();
    nan[1].rotation = Quat::from_xyzw(f32::NAN, 0.0, 0.0, 1.0);
    let mut buf = Vec::new();
    assert_eq!(
        enc.encode(6, &PoseRef { local: &nan, ..ok }, &mut buf)
            .unwrap_err()
            .code(),
        "unrepresentable"
    );
    // A joint whose rotation is not coded must stay at its default.
    let mut moved = local.clone();
    moved[2].translation = Vec3::new(0.0, 0.9, 0.0);
    assert_eq!(
        enc.encode(
            6,
            &PoseRef {
                local: &moved,
                ..ok
            },
            &mut buf
        )
        .unwrap_err()
        .code(),
        "pose_mismatch"
    );
    // Still the chain it was: the next good frame encodes as if nothing happened.
    let (mut x, mut y) = (Vec::new(), Vec::new());
    enc.encode(6, &ok, &mut x).unwrap();
    let mut fresh = before;
    fresh.encode(6, &ok, &mut y).unwrap();
    assert_eq!(x, y);
}

fn chain_layout(bones: &[f32], profile: Profile) -> (Vec<u16>, Arc<Layout>) {
    let n = bones.len();
    let parents: Vec<u16> = (0..n)
        .map(|j| if j == 0 { NO_PARENT } else { j as u16 - 1 })
        .collect();
    let rest: Vec<Transform> = bones
        .iter()
        .map(|&b| Transform {
            translation: Vec3::new(0.0, b, 0.0),
            ..Transform::IDENTITY
        })
        .collect();
    let mut channels = vec![
        Channels {
            rotation: true,
            ..Channels::NONE
        };
        n
    ];
    channels[0].translation = true;
    let layout = Layout::build(
        &LayoutSpec {
            parents: &parents,
            rest: &rest,
            channels: &channels,
            world: Channels::NONE,
            morph_defaults: &[],
            physics: false,
        },
        profile,
    )
    .unwrap();
    (parents, Arc::new(layout))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// Random chains moving by random smooth motions stay within the profile's bound.
    #[test]
    fn encode_decode_stays_within_the_bound(
        bones in prop::collection::vec(0.02f32..0.5, 1..14),
        seeds in prop::collection::vec((-3.0f32..3.0, -3.0f32..3.0, -3.0f32..3.0, 0.1f32..6.0), 14),
        exact in any::<bool>(),
    ) {
        let profile = if exact { Profile::Exact } else { Profile::Preview };
        let (parents, layout) = chain_layout(&bones, profile);
        let n = bones.len();
        let mut enc = Encoder::new(layout.clone());
        let mut dec = Decoder::new(layout.clone());
        let mut out = DecodedPose::new(&layout);
        let mut stats = ErrorStats::new();
        for tick in 0..40u64 {
            let t = tick as f32 / 60.0;
            let local: Vec<Transform> = (0..n)
                .map(|j| {
                    let (a, b, c, w) = seeds[j];
                    Transform {
                        translation: if j == 0 { Vec3::new(a * t, 1.0 + 0.1 * (w * t).sin(), c * t) } else { Vec3::new(0.0, bones[j], 0.0) },
                        rotation: Quat::from_euler(rigstream_anim::glam::EulerRot::ZYX, a * (w * t).sin(), b * t, c * (w * t).cos()),
                        scale: Vec3::ONE,
                    }
                })
                .collect();
            let mut frame = Vec::new();
            enc.encode(tick, &PoseRef { world: Transform::IDENTITY, local: &local, morph: &[], physics: 0.0 }, &mut frame).unwrap();
            dec.decode(tick, &frame).unwrap();
            dec.pose(&mut out).unwrap();
            stats.add(&parents, (&Transform::IDENTITY, &out.world), (&local, &out.local));
        }
        let max = stats.summary().max_m;
        prop_assert!(max <= profile.bound_m(), "max {} over {}", max, profile.bound_m());
    }

    /// Arbitrary bytes never panic the decoder.
    #[test]
    fn arbitrary_frames_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..300)) {
        let stream = common::synthetic_stream(Profile::Exact, 2);
        let mut dec = Decoder::new(stream.layout.clone());
        dec.decode(stream.frames[0].0, &stream.frames[0].1).unwrap();
        let _ = dec.decode(stream.frames[0].0 + 1, &bytes);
        let _ = rigstream_codec::StreamFile::read(&bytes);
    }
}
