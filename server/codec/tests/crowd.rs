//! The crowd profile on real takes: the error bound holds one chain at a time and on the
//! batched path (on a layout that codes a scale too), the stream stays within its byte
//! goal, joiners and resyncs start from a shared keyframe, and truncated or corrupt crowd
//! frames are typed errors.

#![allow(clippy::too_many_lines, reason = "a test reads as one scenario")]

mod common;

use std::sync::Arc;

use rigstream_anim::Transform;
use rigstream_anim::glam::{Quat, Vec3};
use rigstream_codec::encoder_batch::BATCH;
use rigstream_codec::{
    BatchScratch, Chain, ChainKey, ChainSource, Channels, CharacterChains, DecodedPose, Decoder,
    Encoder, EncoderBatch, ErrorStats, FrameKind, Layout, LayoutSpec, PoseRef, Profile,
    encode_chains, frame_kind,
};

/// A take sampled at `hz`, its layout for `profile` and the real joint count (BVH End Sites
/// excluded).
struct Take {
    poses: Vec<(Vec<Transform>, Vec<f32>)>,
    parents: Vec<u16>,
    layout: Arc<Layout>,
    joints: usize,
}

fn take(file: &str, scale: f32, hz: f32, profile: Profile) -> Take {
    take_clip(file, scale, 0, Channels::NONE, hz, profile)
}

/// [`take`] of clip `clip`, the world transform's channels `world`.
fn take_clip(
    file: &str,
    scale: f32,
    clip: usize,
    world: Channels,
    hz: f32,
    profile: Profile,
) -> Take {
    let asset = common::asset(file, scale);
    let clip = &asset.clips[clip];
    let poses = rigstream_codec::sample_at_rate(&asset.skeleton, clip, hz).unwrap();
    let channels = rigstream_codec::channels_from_clip(&asset.skeleton, clip);
    let layout = Layout::build(
        &LayoutSpec {
            parents: asset.skeleton.parents(),
            rest: asset.skeleton.rest_pose(),
            channels: &channels,
            world,
            morph_defaults: &[],
            physics: false,
        },
        profile,
    )
    .unwrap();
    Take {
        poses,
        parents: asset.skeleton.parents().to_vec(),
        layout: Arc::new(layout),
        joints: asset.end_site.iter().filter(|e| !**e).count(),
    }
}

fn pose(local: &[Transform]) -> PoseRef<'_> {
    placed(Transform::IDENTITY, local)
}

fn placed(world: Transform, local: &[Transform]) -> PoseRef<'_> {
    PoseRef {
        world,
        local,
        morph: &[],
        physics: 0.0,
    }
}

/// Decodes `frames` and returns the worst virtual-vertex error against the take's poses
/// `offset..`.
fn max_error(t: &Take, offset: usize, frames: &[(u64, Vec<u8>)]) -> f32 {
    max_error_placed(t, offset, |_| Transform::IDENTITY, frames)
}

/// [`max_error`] of poses placed at `world(frame)`.
fn max_error_placed(
    t: &Take,
    offset: usize,
    world: impl Fn(usize) -> Transform,
    frames: &[(u64, Vec<u8>)],
) -> f32 {
    let mut dec = Decoder::new(t.layout.clone());
    let mut out = DecodedPose::new(&t.layout);
    let mut stats = ErrorStats::new();
    for (i, (tick, f)) in frames.iter().enumerate() {
        dec.decode(*tick, f).unwrap();
        dec.pose(&mut out).unwrap();
        stats.add(
            &t.parents,
            (&world(i), &out.world),
            (&t.poses[offset + i].0, &out.local),
        );
    }
    stats.summary().max_m
}

#[test]
fn crowd_streams_keep_the_bound_and_the_byte_goal_on_every_test_bvh_at_60_hz() {
    let (mut bytes, mut joint_frames) = (0usize, 0usize);
    for (file, scale) in common::bvh_files() {
        let t = take(&file, scale, 60.0, Profile::Crowd);
        let mut enc = Encoder::new(t.layout.clone());
        let mut frames = Vec::new();
        for (tick, (local, _)) in t.poses.iter().enumerate() {
            let mut out = Vec::new();
            enc.encode(tick as u64, &pose(local), &mut out).unwrap();
            if tick > 0 {
                assert_eq!(out[0], 0x36, "{file}: a crowd delta is version 3, kind 6");
            }
            frames.push((tick as u64, out));
        }
        let max = max_error(&t, 0, &frames);
        assert!(max <= 1e-3, "{file}: max error {max} m");
        let size: usize = frames.iter().map(|(_, f)| f.len()).sum();
        println!(
            "{file}: {:.3} B/joint-frame, max {:.3} mm, {} refined",
            size as f64 / (t.joints * frames.len()) as f64,
            max * 1e3,
            enc.refinements()
        );
        bytes += size;
        joint_frames += t.joints * frames.len();
    }
    let mean = bytes as f64 / joint_frames as f64;
    println!("all takes: {mean:.3} B/joint-frame");
    assert!(mean <= 1.6, "{mean} bytes per joint-frame");
}

/// Sixteen characters of one take at sixteen phases through [`EncoderBatch`]: the lanes
/// go through the vector path, every lane decodes within the bound, and its stream is about
/// the size of the one-at-a-time encoder's.
#[test]
fn batched_crowd_lanes_keep_the_bound_and_the_size_of_one_chain() {
    for (file, scale) in [
        ("bvh/cmu_02_01_walk.bvh", 0.0564),
        ("bvh/accad_male2_C3_run.bvh", 0.01),
        ("bvh/cmu_60_10_salsa_daz_scaled.bvh", 0.01),
    ] {
        let t = take(file, scale, 60.0, Profile::Crowd);
        let frames = t.poses.len();
        let offset = |l: usize| l * frames / 64;
        let span = frames - offset(BATCH - 1);
        let mut batch = EncoderBatch::new(t.layout.clone());
        let mut streams: Vec<Vec<(u64, Vec<u8>)>> = vec![Vec::new(); BATCH];
        for tick in 0..span {
            let refs: [PoseRef<'_>; BATCH] =
                std::array::from_fn(|l| pose(&t.poses[offset(l) + tick].0));
            let mut outs: [Vec<u8>; BATCH] = std::array::from_fn(|_| Vec::new());
            for r in batch.encode(tick as u64, &refs, &mut outs) {
                r.unwrap();
            }
            for (s, o) in streams.iter_mut().zip(outs) {
                s.push((tick as u64, o));
            }
        }
        assert!(
            batch.vector_frames() as usize >= (span - 1) * BATCH * 9 / 10,
            "{file}: {} of {} lane-frames on the vector path",
            batch.vector_frames(),
            (span - 1) * BATCH
        );
        for (l, s) in streams.iter().enumerate() {
            let max = max_error(&t, offset(l), s);
            assert!(max <= 1e-3, "{file} lane {l}: max error {max} m");
            let mut one = Encoder::new(t.layout.clone());
            let mut single = 0usize;
            for tick in 0..span {
                let mut out = Vec::new();
                one.encode(tick as u64, &pose(&t.poses[offset(l) + tick].0), &mut out)
                    .unwrap();
                single += out.len();
            }
            let batched: usize = s.iter().map(|(_, f)| f.len()).sum();
            assert!(
                (batched as f64) < 1.02 * single as f64,
                "{file} lane {l}: {batched} bytes batched, {single} one at a time"
            );
        }
    }
}

/// The Fox's Survey clip on the service's layout (the world transform's rotation,
/// translation and scale coded), at the service's size (0.01).
fn fox_in_world() -> Take {
    let asset = common::asset("gltf/Fox.glb", 0.01);
    let survey = asset
        .clips
        .iter()
        .position(|c| c.name == "Survey")
        .expect("the Fox has a Survey clip");
    let t = take_clip(
        "gltf/Fox.glb",
        0.01,
        survey,
        Channels::ALL,
        60.0,
        Profile::Crowd,
    );
    assert!(
        t.layout.nodes[0].channels.scale,
        "the world's scale is coded"
    );
    t
}

/// Lane `l`'s world transform at frame `i`: walking along x and turning, at scale one (as
/// the service places characters; the scale is coded all the same).
fn world_of(l: usize, i: usize) -> Transform {
    let t = i as f32 / 60.0;
    Transform {
        translation: Vec3::new(0.5 * t + l as f32, 0.0, -(l as f32)),
        rotation: Quat::from_rotation_y(0.4 * t + 0.3 * l as f32),
        scale: Vec3::ONE,
    }
}

/// Sixteen Foxes at sixteen phases on a layout that codes a scale (the world's): the lanes
/// take it, every lane's stream decodes with the ordinary decoder
/// within the 1 mm bound on every frame, and is within 2 % of the one-at-a-time encoder's
/// size.
#[test]
fn batched_crowd_lanes_take_a_scaled_layout_and_keep_the_bound_and_the_size() {
    let t = fox_in_world();
    let frames = t.poses.len();
    let offset = |l: usize| l * frames / 64;
    let span = frames - offset(BATCH - 1);
    let mut batch = EncoderBatch::new(t.layout.clone());
    let mut streams: Vec<Vec<(u64, Vec<u8>)>> = vec![Vec::new(); BATCH];
    for tick in 0..span {
        let refs: [PoseRef<'_>; BATCH] =
            std::array::from_fn(|l| placed(world_of(l, tick), &t.poses[offset(l) + tick].0));
        let mut outs: [Vec<u8>; BATCH] = std::array::from_fn(|_| Vec::new());
        for r in batch.encode(tick as u64, &refs, &mut outs) {
            r.unwrap();
        }
        for (s, o) in streams.iter_mut().zip(outs) {
            s.push((tick as u64, o));
        }
    }
    assert!(
        batch.vector_frames() as usize >= (span - 1) * BATCH * 9 / 10,
        "{} of {} lane-frames on the vector path",
        batch.vector_frames(),
        (span - 1) * BATCH
    );
    let (mut all_batched, mut all_single, mut worst) = (0usize, 0usize, 0f32);
    for (l, s) in streams.iter().enumerate() {
        let max = max_error_placed(&t, offset(l), |i| world_of(l, i), s);
        assert!(max <= 1e-3, "lane {l}: max error {max} m");
        worst = worst.max(max);
        let mut one = Encoder::new(t.layout.clone());
        let mut single = 0usize;
        for tick in 0..span {
            let mut out = Vec::new();
            let p = placed(world_of(l, tick), &t.poses[offset(l) + tick].0);
            one.encode(tick as u64, &p, &mut out).unwrap();
            single += out.len();
        }
        let batched: usize = s.iter().map(|(_, f)| f.len()).sum();
        assert!(
            (batched as f64) < 1.02 * single as f64,
            "lane {l}: {batched} bytes batched, {single} one at a time"
        );
        all_batched += batched;
        all_single += single;
    }
    println!(
        "Fox Survey, the world's scale coded: {} of {} lane-frames on the lanes, {all_batched} bytes \
         batched, {all_single} one at a time, max {:.3} mm",
        batch.vector_frames(),
        (span - 1) * BATCH,
        worst * 1e3
    );
}

/// `encode_batch` on sixteen crowd chains of a layout that codes a scale (the service's
/// layout of the Fox) takes every delta on the lanes: it returns sixteen for each tick after
/// the keyframe.
#[test]
fn encode_batch_takes_a_scaled_crowd_layout_on_the_lanes() {
    let t = fox_in_world();
    let mut encoders: Vec<Encoder> = (0..BATCH).map(|_| Encoder::new(t.layout.clone())).collect();
    let mut scratch = BatchScratch::default();
    for tick in 0..8usize {
        let poses: Vec<PoseRef<'_>> = (0..BATCH)
            .map(|l| placed(world_of(l, tick), &t.poses[tick + 5 * l].0))
            .collect();
        let mut refs: Vec<&mut Encoder> = encoders.iter_mut().collect();
        let mut outs = vec![Vec::new(); BATCH];
        let mut results = Vec::new();
        let vector = rigstream_codec::encode_batch(
            &mut refs,
            &mut scratch,
            tick as u64,
            &poses,
            &mut outs,
            &mut results,
        );
        for r in results {
            r.unwrap();
        }
        assert_eq!(vector, if tick == 0 { 0 } else { BATCH }, "tick {tick}");
    }
}

/// Sixteen characters on crowd chains through `encode_chains` (the service's path): a
/// subscriber joining mid-stream and one resyncing after a lost frame start from the chain's
/// shared keyframe and decode what an always-subscribed decoder decodes.
#[test]
fn crowd_chains_take_joiners_and_resyncs_from_a_shared_keyframe() {
    let asset = common::asset("bvh/cmu_02_01_walk.bvh", 0.0564);
    let poses = rigstream_codec::sample_at_rate(&asset.skeleton, &asset.clips[0], 60.0).unwrap();
    let source = ChainSource {
        parents: asset.skeleton.parents().to_vec(),
        rest: asset.skeleton.rest_pose().to_vec(),
        channels: rigstream_codec::channels_from_clip(&asset.skeleton, &asset.clips[0]),
        world: Channels::NONE,
        morph_defaults: vec![],
        physics: false,
    };
    let key = ChainKey {
        profile: Profile::Crowd,
        rate_divisor: 1,
        joints: None,
    };
    let mut crowd: Vec<CharacterChains> = (0..BATCH)
        .map(|_| CharacterChains::new(source.clone()))
        .collect();
    let layout = crowd[0].retain(&key).unwrap().layout.clone();
    for c in &mut crowd[1..] {
        c.retain(&key).unwrap();
    }
    let mut always = Decoder::new(layout.clone());
    let mut joiner = Decoder::new(layout.clone());
    let mut resync = Decoder::new(layout.clone());
    let (mut a, mut b) = (DecodedPose::new(&layout), DecodedPose::new(&layout));
    let mut scratch = BatchScratch::default();
    for tick in 0..120u64 {
        let mut work: Vec<(&mut Chain, PoseRef<'_>)> = crowd
            .iter_mut()
            .enumerate()
            .map(|(i, c)| {
                let p = &poses[(tick as usize + 7 * i) % poses.len()].0;
                (c.get_mut(&key).unwrap(), pose(p))
            })
            .collect();
        for r in encode_chains(&mut work, tick, &mut scratch) {
            r.unwrap();
        }
        let chain = crowd[0].get_mut(&key).unwrap();
        let (t, frame) = chain.latest().unwrap();
        assert_eq!(t, tick);
        always.decode(t, &frame).unwrap();
        match tick {
            // The joiner arrives at tick 40 and starts from the shared keyframe.
            40 => {
                let (kt, key_frame) = chain.join().unwrap();
                assert_eq!(frame_kind(&key_frame), Some(FrameKind::Keyframe));
                joiner.decode(kt, &key_frame).unwrap();
            }
            t if t > 40 => {
                joiner.decode(t, &frame).unwrap();
            }
            _ => {}
        }
        // The resyncing subscriber misses tick 70: the next delta is out of sequence, and the
        // keyframe of tick 71 puts it back on the chain.
        if tick == 70 {
            continue;
        }
        match resync.decode(tick, &frame) {
            Ok(_) => {}
            Err(e) => {
                assert_eq!((tick, e.code()), (71, "out_of_sequence"));
                let (kt, key_frame) = chain.join().unwrap();
                resync.decode(kt, &key_frame).unwrap();
            }
        }
        if tick > 40 {
            always.pose(&mut a).unwrap();
            for d in [&joiner, &resync] {
                d.pose(&mut b).unwrap();
                assert_eq!(a, b, "tick {tick}");
            }
        }
    }
    assert!(crowd[0].get_mut(&key).unwrap().keyframes_encoded >= 2);
}

/// Truncated, extended and corrupted crowd deltas of a real take are typed errors, never a
/// panic, and leave the decoder on the frame it held.
#[test]
fn bad_crowd_frames_are_typed_errors_and_leave_the_decoder_as_it_was() {
    let t = take("bvh/accad_male2_C3_run.bvh", 0.01, 60.0, Profile::Crowd);
    let mut enc = Encoder::new(t.layout.clone());
    let mut frames = Vec::new();
    for (tick, (local, _)) in t.poses.iter().enumerate().take(40) {
        let mut out = Vec::new();
        enc.encode(tick as u64, &pose(local), &mut out).unwrap();
        frames.push(out);
    }
    let mut dec = Decoder::new(t.layout.clone());
    let mut held = DecodedPose::new(&t.layout);
    let mut after = DecodedPose::new(&t.layout);
    for (tick, f) in frames.iter().enumerate().take(20) {
        dec.decode(tick as u64, f).unwrap();
    }
    dec.pose(&mut held).unwrap();
    let next = &frames[20];
    let mut bad: Vec<Vec<u8>> = (1..next.len()).map(|n| next[..n].to_vec()).collect();
    bad.push([next.as_slice(), &[0]].concat());
    bad.push([next.as_slice(), &[0, 0, 0, 0]].concat());
    for i in 1..next.len() {
        for bit in [0x01u8, 0x08, 0x80] {
            let mut b = next.clone();
            b[i] ^= bit;
            bad.push(b);
        }
    }
    let mut refused = 0;
    for b in &bad {
        let mut d = dec.clone();
        match d.decode(20, b) {
            Err(e) => {
                refused += 1;
                assert!(
                    ["truncated", "malformed"].contains(&e.code()),
                    "{}: {e}",
                    e.code()
                );
                assert_eq!(d.tick(), Some(19));
                d.pose(&mut after).unwrap();
                assert_eq!(after, held, "a refused frame changed the decoder");
            }
            // A flipped bit can still make a valid frame: it decodes to some pose.
            Ok(_) => d.pose(&mut after).unwrap(),
        }
    }
    assert!(refused >= next.len() - 1, "every truncation refused");
    // A keyframe of the chain cut short is refused too.
    let mut key = Vec::new();
    enc.keyframe(&mut key).unwrap();
    for n in 1..key.len() {
        assert!(
            dec.clone().decode(40, &key[..n]).is_err(),
            "keyframe cut at {n}"
        );
    }
}

/// A lane whose pose is not finite, or moves a channel the layout does not code, gets the
/// encoder's error on the batched path; the other lanes encode and its chain is unchanged.
#[test]
fn a_bad_pose_in_one_crowd_lane_is_that_lanes_error() {
    let t = take("bvh/cmu_02_01_walk.bvh", 0.0564, 60.0, Profile::Crowd);
    let mut batch = EncoderBatch::new(t.layout.clone());
    let mut nan = t.poses[1].0.clone();
    nan[3].rotation.x = f32::NAN;
    let mut moved = t.poses[1].0.clone();
    let uncoded = (0..moved.len())
        .find(|&j| !t.layout.nodes[j + 1].channels.translation)
        .unwrap();
    moved[uncoded].translation.x += 0.5;
    for tick in 0..2u64 {
        let refs: [PoseRef<'_>; BATCH] = std::array::from_fn(|l| match (tick, l) {
            (1, 2) => pose(&nan),
            (1, 9) => pose(&moved),
            _ => pose(&t.poses[tick as usize].0),
        });
        let mut outs: [Vec<u8>; BATCH] = std::array::from_fn(|_| Vec::new());
        let results = batch.encode(tick, &refs, &mut outs);
        for (l, r) in results.iter().enumerate() {
            match (tick, l) {
                (1, 2) => assert_eq!(r.as_ref().unwrap_err().code(), "unrepresentable"),
                (1, 9) => assert_eq!(r.as_ref().unwrap_err().code(), "pose_mismatch"),
                _ => assert!(r.is_ok(), "lane {l}: {r:?}"),
            }
        }
    }
    assert_eq!(batch.lane(2).tick(), Some(0));
    assert_eq!(batch.lane(9).tick(), Some(0));
    assert_eq!(batch.lane(0).tick(), Some(1));
}

/// Sixteen CesiumMen on the crowd lanes: the glTF's uncoded channels sit within f32
/// rounding of their rest values (not exactly on them), which the one-chain encoder accepts
/// as the default; the lanes accept them too (at least 80 % of the lane-frames after the
/// keyframe go through the lanes, counted as the scale-on-lanes test counts them), and every
/// lane writes the bytes a one-chain encoder writes for the same poses.
#[test]
fn regression_the_crowd_lanes_take_near_default_channels_and_write_one_chains_bytes() {
    let t = take("gltf/CesiumMan.glb", 1.0, 60.0, Profile::Crowd);
    let frames = t.poses.len();
    let offset = |l: usize| l * frames / 64;
    let span = frames - offset(BATCH - 1);
    let mut batch = EncoderBatch::new(t.layout.clone());
    let mut singles: Vec<Encoder> = (0..BATCH).map(|_| Encoder::new(t.layout.clone())).collect();
    for tick in 0..span {
        let refs: [PoseRef<'_>; BATCH] =
            std::array::from_fn(|l| pose(&t.poses[offset(l) + tick].0));
        let mut outs: [Vec<u8>; BATCH] = std::array::from_fn(|_| Vec::new());
        for r in batch.encode(tick as u64, &refs, &mut outs) {
            r.unwrap();
        }
        for (l, (one, batched)) in singles.iter_mut().zip(&outs).enumerate() {
            let mut out = Vec::new();
            one.encode(tick as u64, &refs[l], &mut out).unwrap();
            assert_eq!(
                &out, batched,
                "lane {l}, tick {tick}: lanes and one chain differ"
            );
        }
    }
    let all = (span as u64 - 1) * BATCH as u64;
    println!(
        "{} of {all} lane-frames on the lanes",
        batch.vector_frames()
    );
    assert!(
        batch.vector_frames() * 10 >= all * 8,
        "{} of {all} lane-frames on the lanes",
        batch.vector_frames()
    );
}

/// A lane whose uncoded scale or translation holds a NaN component, on a leaf joint (no
/// child composes it, so no bound check downstream sees it), gets the one-chain encoder's
/// "not finite" error: the lanes' tolerance test refuses what is not finite (a component-wise
/// maximum passes over a NaN) instead of encoding the rest.
#[test]
fn a_nan_in_an_uncoded_channel_of_a_crowd_lane_is_that_lanes_error() {
    let t = take("bvh/cmu_02_01_walk.bvh", 0.0564, 60.0, Profile::Crowd);
    let leaf = (0..t.parents.len())
        .find(|&j| !t.parents.contains(&(j as u16)) && !t.layout.nodes[j + 1].channels.translation)
        .unwrap();
    assert!(!t.layout.nodes[leaf + 1].channels.scale);
    let mut scale = t.poses[1].0.clone();
    scale[leaf].scale.y = f32::NAN;
    let mut translation = t.poses[1].0.clone();
    translation[leaf].translation.z = f32::NAN;
    let mut batch = EncoderBatch::new(t.layout.clone());
    for tick in 0..2u64 {
        let refs: [PoseRef<'_>; BATCH] = std::array::from_fn(|l| match (tick, l) {
            (1, 4) => pose(&scale),
            (1, 6) => pose(&translation),
            _ => pose(&t.poses[tick as usize].0),
        });
        let mut outs: [Vec<u8>; BATCH] = std::array::from_fn(|_| Vec::new());
        for (l, r) in batch.encode(tick, &refs, &mut outs).iter().enumerate() {
            match (tick, l) {
                (1, 4 | 6) => assert_eq!(r.as_ref().unwrap_err().code(), "unrepresentable"),
                _ => assert!(r.is_ok(), "lane {l}: {r:?}"),
            }
        }
    }
    assert_eq!(batch.lane(4).tick(), Some(0));
    assert_eq!(batch.lane(6).tick(), Some(0));
    assert_eq!(batch.vector_frames(), BATCH as u64 - 2);
}

/// Sixteen walkers 150 m from the origin on a layout that codes the world transform: there
/// the f32 bound check's own rounding (about 1.5e-4 m at that reach) passes its slack, so
/// the one-chain encoder settles joints near the bound in f64; a lane the f32 check cannot
/// settle leaves the lanes for its own encoder. Every lane writes the one chain's bytes and
/// decodes within the 1 mm bound.
#[test]
fn far_crowd_lanes_write_one_chains_bytes_and_keep_the_bound() {
    let t = take_clip(
        "bvh/cmu_02_01_walk.bvh",
        0.0564,
        0,
        Channels::ALL,
        60.0,
        Profile::Crowd,
    );
    let frames = t.poses.len();
    let offset = |l: usize| l * frames / 64;
    let span = frames - offset(BATCH - 1);
    let world = |l: usize, _i: usize| Transform {
        translation: Vec3::new(150.0 + 2.0 * l as f32, 0.0, -100.0),
        rotation: Quat::from_rotation_y(0.3 * l as f32),
        scale: Vec3::ONE,
    };
    let mut batch = EncoderBatch::new(t.layout.clone());
    let mut singles: Vec<Encoder> = (0..BATCH).map(|_| Encoder::new(t.layout.clone())).collect();
    let mut streams: Vec<Vec<(u64, Vec<u8>)>> = vec![Vec::new(); BATCH];
    for tick in 0..span {
        let refs: [PoseRef<'_>; BATCH] =
            std::array::from_fn(|l| placed(world(l, tick), &t.poses[offset(l) + tick].0));
        let mut outs: [Vec<u8>; BATCH] = std::array::from_fn(|_| Vec::new());
        for r in batch.encode(tick as u64, &refs, &mut outs) {
            r.unwrap();
        }
        for (l, one) in singles.iter_mut().enumerate() {
            let mut out = Vec::new();
            one.encode(tick as u64, &refs[l], &mut out).unwrap();
            assert_eq!(
                out, outs[l],
                "lane {l}, tick {tick}: lanes and one chain differ"
            );
        }
        for (s, o) in streams.iter_mut().zip(outs) {
            s.push((tick as u64, o));
        }
    }
    println!(
        "{} of {} lane-frames on the lanes",
        batch.vector_frames(),
        (span - 1) * BATCH
    );
    for (l, s) in streams.iter().enumerate() {
        let max = max_error_placed(&t, offset(l), |i| world(l, i), s);
        assert!(max <= 1e-3, "lane {l}: max error {max} m");
    }
}
