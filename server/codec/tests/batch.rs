//! The batched encoder on real mocap: 16 characters playing the same take at different
//! phases, each lane's stream decoded by the ordinary decoder and measured against the
//! original poses; the bytes against 16 scalar encoders on the same poses.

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

#[test]
fn every_lane_decodes_within_the_bound_and_as_small_as_the_scalar_encoder() {
    let avx512 = cfg!(target_arch = "x86_64") && {
        #[cfg(target_arch = "x86_64")]
        {
            std::arch::is_x86_feature_detected!("avx512f")
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            false
        }
    };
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
    for t in 0..10u64 {
        let refs: [PoseRef<'_>; BATCH] = std::array::from_fn(|l| {
            if l == 7 && t == 6 {
                pose_ref(&bad)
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
            } else {
                k.as_ref().unwrap();
                assert_eq!(batch.lane(l).tick(), Some(t));
            }
        }
    }
}
