//! The batched encoder on real mocap: 16 characters playing the same take at different
//! phases, each lane's stream decoded by the ordinary decoder and measured against the
//! original poses; the bytes against 16 scalar encoders on the same poses.

#![allow(clippy::too_many_lines, reason = "a test reads as one scenario")]

mod common;

use rigstream_anim::Transform;
use rigstream_codec::encoder_batch::BATCH;
use rigstream_codec::{
    DecodedPose, Decoder, Encoder, EncoderBatch, ErrorStats, PoseRef, Profile, encode_poses,
};

fn pose_ref<'a>(p: &'a (Vec<Transform>, Vec<f32>)) -> PoseRef<'a> {
    PoseRef {
        world: Transform::IDENTITY,
        local: &p.0,
        morph: &p.1,
        physics: 0.0,
    }
}

/// Whether the batched encoder's vector path can run here (it needs AVX-512F; elsewhere
/// every lane goes to its own encoder, which the tests check too).
fn avx512() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx512f")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

#[test]
fn every_lane_decodes_within_the_bound_and_as_small_as_the_scalar_encoder() {
    let avx512 = avx512();
    for (file, scale) in [
        ("bvh/cmu_02_01_walk.bvh", 0.0564),
        ("bvh/accad_male2_C3_run.bvh", 0.01),
        ("bvh/cmu_10_01_soccer_kick_daz.bvh", 0.01),
    ] {
        let asset = common::asset(file, scale);
        let clip = &asset.clips[0];
        let poses = rigstream_codec::sample_at_rate(&asset.skeleton, clip, 60.0).unwrap();
        let channels = rigstream_codec::channels_from_clip(&asset.skeleton, clip);
        let parents = asset.skeleton.parents();
        let frames = poses.len().min(400);
        for profile in [Profile::Exact, Profile::Preview] {
            let layout = encode_poses(
                &asset.skeleton,
                &channels,
                &poses[..1],
                60.0,
                profile,
                vec![],
            )
            .unwrap()
            .layout;
            let phase = |l: usize, t: usize| &poses[(t + l * 37) % poses.len()];
            let mut batch = EncoderBatch::new(layout.clone());
            let mut scalar: Vec<Encoder> =
                (0..BATCH).map(|_| Encoder::new(layout.clone())).collect();
            let mut decoders: Vec<Decoder> =
                (0..BATCH).map(|_| Decoder::new(layout.clone())).collect();
            let mut stats: Vec<ErrorStats> = (0..BATCH).map(|_| ErrorStats::new()).collect();
            let mut out = DecodedPose::new(&layout);
            let (mut batch_bytes, mut scalar_bytes, mut same) = (0usize, 0usize, 0usize);
            for t in 0..frames {
                let refs: [PoseRef<'_>; BATCH] = std::array::from_fn(|l| pose_ref(phase(l, t)));
                let mut outs: [Vec<u8>; BATCH] = std::array::from_fn(|_| Vec::new());
                let kinds = batch.encode(t as u64, &refs, &mut outs);
                for l in 0..BATCH {
                    kinds[l].as_ref().unwrap();
                    let mut alone = Vec::new();
                    scalar[l].encode(t as u64, &refs[l], &mut alone).unwrap();
                    batch_bytes += outs[l].len();
                    scalar_bytes += alone.len();
                    same += usize::from(alone == outs[l]);
                    decoders[l].decode(t as u64, &outs[l]).unwrap();
                    decoders[l].pose(&mut out).unwrap();
                    stats[l].add(
                        parents,
                        (&Transform::IDENTITY, &out.world),
                        (&phase(l, t).0, &out.local),
                    );
                }
            }
            let worst = stats.iter().map(|s| s.summary().max_m).fold(0f32, f32::max);
            let lane_frames = (frames * BATCH) as u64;
            eprintln!(
                "{file} {}: max error {:.4} mm (bound {} mm), {} vs {} bytes, {} of {} frames \
                 byte-identical, {} on the vector path",
                profile.name(),
                worst * 1e3,
                layout.bound_m * 1e3,
                batch_bytes,
                scalar_bytes,
                same,
                lane_frames,
                batch.vector_frames()
            );
            assert!(worst <= layout.bound_m, "{file}: {worst} m over the bound");
            let ratio = batch_bytes as f64 / scalar_bytes as f64;
            assert!(
                (0.99..=1.01).contains(&ratio),
                "{file}: {batch_bytes} vs {scalar_bytes} bytes"
            );
            if avx512 {
                // First frames, refinements and edge cases go to the lanes' encoders.
                assert!(
                    batch.vector_frames() * 10 >= lane_frames * 9,
                    "{file}: only {} of {lane_frames} frames on the vector path",
                    batch.vector_frames()
                );
            } else {
                assert_eq!(batch.vector_frames(), 0);
            }
        }
    }
}

#[test]
fn a_bad_lane_fails_alone_and_keeps_its_chain() {
    let asset = common::asset("bvh/cmu_02_01_walk.bvh", 0.0564);
    let clip = &asset.clips[0];
    let poses = rigstream_codec::sample_at_rate(&asset.skeleton, clip, 60.0).unwrap();
    let channels = rigstream_codec::channels_from_clip(&asset.skeleton, clip);
    let layout = encode_poses(
        &asset.skeleton,
        &channels,
        &poses[..1],
        60.0,
        Profile::Preview,
        vec![],
    )
    .unwrap()
    .layout;
    let mut batch = EncoderBatch::new(layout.clone());
    let mut bad = poses[5].clone();
    bad.0[3].rotation.x = f32::NAN;
    let short = (poses[5].0[..3].to_vec(), poses[5].1.clone());
    for t in 0..10u64 {
        let refs: [PoseRef<'_>; BATCH] = std::array::from_fn(|l| {
            if l == 7 && t == 6 {
                pose_ref(&bad)
            } else if (l == 0 || l == 15) && t == 8 {
                pose_ref(&short)
            } else {
                pose_ref(&poses[t as usize + l])
            }
        });
        let mut outs: [Vec<u8>; BATCH] = std::array::from_fn(|_| Vec::new());
        let kinds = batch.encode(t, &refs, &mut outs);
        for (l, k) in kinds.iter().enumerate() {
            if l == 7 && t == 6 {
                let err = k.as_ref().unwrap_err();
                assert_eq!(err.code(), "unrepresentable", "{err}");
                assert!(outs[l].is_empty());
                assert_eq!(batch.lane(l).tick(), Some(5));
            } else if (l == 0 || l == 15) && t == 8 {
                // A pose with too few joints: refused, without reading past it.
                let err = k.as_ref().unwrap_err();
                assert_eq!(err.code(), "pose_mismatch", "{err}");
                assert_eq!(batch.lane(l).tick(), Some(7));
            } else {
                k.as_ref().unwrap();
                assert_eq!(batch.lane(l).tick(), Some(t));
            }
        }
    }
}

#[test]
fn encode_batch_takes_runs_of_equal_layouts_and_every_encoder_decodes() {
    let walk = common::asset("bvh/cmu_02_01_walk.bvh", 0.0564);
    let kick = common::asset("bvh/cmu_10_01_soccer_kick_daz.bvh", 0.01);
    let take = |a: &rigstream_assets::Asset, profile| {
        let clip = &a.clips[0];
        let poses = rigstream_codec::sample_at_rate(&a.skeleton, clip, 60.0).unwrap();
        let channels = rigstream_codec::channels_from_clip(&a.skeleton, clip);
        let layout = encode_poses(&a.skeleton, &channels, &poses[..1], 60.0, profile, vec![])
            .unwrap()
            .layout;
        (poses, layout, a.skeleton.parents().to_vec())
    };
    let takes = [take(&walk, Profile::Preview), take(&kick, Profile::Exact)];
    // 21 characters: 13 walking, 8 kicking; first interleaved (runs of one), then sorted.
    for sorted in [false, true] {
        let mut which: Vec<usize> = (0..21).map(|i| usize::from(i % 3 == 1 || i > 17)).collect();
        if sorted {
            which.sort();
        }
        let mut encoders: Vec<Encoder> = which
            .iter()
            .map(|&w| Encoder::new(takes[w].1.clone()))
            .collect();
        let mut decoders: Vec<Decoder> = which
            .iter()
            .map(|&w| Decoder::new(takes[w].1.clone()))
            .collect();
        let mut scratch = rigstream_codec::BatchScratch::default();
        let mut vector = 0;
        let mut worst = 0f32;
        for t in 0..60usize {
            let poses: Vec<PoseRef<'_>> = which
                .iter()
                .enumerate()
                .map(|(i, &w)| pose_ref(&takes[w].0[(t + i * 5) % takes[w].0.len()]))
                .collect();
            let mut refs: Vec<&mut Encoder> = encoders.iter_mut().collect();
            let mut outs = vec![Vec::new(); which.len()];
            let mut results = Vec::new();
            vector += rigstream_codec::encode_batch(
                &mut refs,
                &mut scratch,
                t as u64,
                &poses,
                &mut outs,
                &mut results,
            );
            assert_eq!(results.len(), which.len());
            for (i, &w) in which.iter().enumerate() {
                results[i].as_ref().unwrap();
                let (layout, parents) = (&takes[w].1, &takes[w].2);
                let mut out = DecodedPose::new(layout);
                decoders[i].decode(t as u64, &outs[i]).unwrap();
                decoders[i].pose(&mut out).unwrap();
                let mut stats = ErrorStats::new();
                stats.add(
                    parents,
                    (&Transform::IDENTITY, &out.world),
                    (poses[i].local, &out.local),
                );
                worst = worst.max(stats.summary().max_m / layout.bound_m);
            }
        }
        assert!(worst <= 1.0, "worst error {worst} of the bound");
        eprintln!(
            "sorted {sorted}: {vector} of {} frames on the vector path",
            60 * which.len()
        );
        if avx512() {
            assert!(
                vector * 10 >= 59 * which.len() * 9,
                "{vector} on the vector path"
            );
        }
    }
}
