//! Encode and decode cost per character on real mocap, beside plain 12-bit smallest-three
//! packing of the same poses in the same run.
//!
//! ```text
//! cargo bench -p rigstream-codec --bench codec
//! ```

#![allow(missing_docs)] // criterion_group! generates undocumented items.

use std::path::Path;
use std::sync::Arc;

use criterion::{Criterion, criterion_group, criterion_main};
use rigstream_anim::glam::{Quat, Vec3};
use rigstream_anim::{Clip, Interpolation, Skeleton, Track, Transform};
use rigstream_assets::{Asset, Limits, import_file};
use rigstream_codec::baseline::pack_plain_into;
use rigstream_codec::encoder_batch::BATCH;
use rigstream_codec::{
    DecodedPose, Decoder, Encoder, EncoderBatch, Layout, PoseRef, Profile, StreamFile,
    channels_from_clip, encode_poses, sample_at_rate,
};

/// The issue's 65-joint character: the CMU walk (31 animated joints) with 34 helper joints
/// added, each a child of an animated joint 5 cm from it and playing a copy of another
/// joint's rotation track (the rig the animation bench pads the same way).
fn padded_65(asset: &Asset) -> (Skeleton, Clip) {
    let base = &asset.skeleton;
    let clip = &asset.clips[0];
    let animated: Vec<usize> = (0..base.joint_count())
        .filter(|&j| !asset.end_site[j])
        .collect();
    let extra = 65 - animated.len();
    let mut names = base.names().to_vec();
    let mut parents = base.parents().to_vec();
    let mut rest = base.rest_pose().to_vec();
    let mut rotations: Vec<Track<Quat>> = clip.rotations().to_vec();
    for k in 0..extra {
        names.push(format!("helper{k}"));
        parents.push(animated[k % animated.len()] as u16);
        rest.push(Transform {
            translation: Vec3::new(0.0, 0.05, 0.0),
            ..Transform::IDENTITY
        });
        let src = &clip.rotations()[(k * 7 + 3) % clip.rotations().len()];
        rotations.push(
            Track::new(
                (base.joint_count() + k) as u16,
                Interpolation::Linear,
                src.times().to_vec(),
                src.values().to_vec(),
                1,
                "helper",
            )
            .unwrap(),
        );
    }
    let skeleton = Skeleton::new(names, parents, rest).unwrap();
    let n = skeleton.joint_count();
    let clip = Clip::new(
        clip.name.clone(),
        clip.translations().to_vec(),
        rotations,
        vec![],
        vec![],
        n,
        0,
    )
    .unwrap();
    (skeleton, clip)
}

fn bench(c: &mut Criterion) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/assets/bvh");
    let walk = import_file(&root.join("cmu_02_01_walk.bvh"), 0.0564, &Limits::default()).unwrap();
    let kick = import_file(
        &root.join("cmu_10_01_soccer_kick_daz.bvh"),
        0.01,
        &Limits::default(),
    )
    .unwrap();
    let (skeleton65, clip65) = padded_65(&walk);
    for (skeleton, clip, tag) in [
        (&walk.skeleton, &walk.clips[0], "38j".to_string()),
        (&kick.skeleton, &kick.clips[0], "57j".to_string()),
        (&skeleton65, &clip65, "cmu65".to_string()),
    ] {
        let poses = sample_at_rate(skeleton, clip, 60.0).unwrap();
        let channels = channels_from_clip(skeleton, clip);
        for profile in [Profile::Exact, Profile::Preview] {
            let stream = encode_poses(skeleton, &channels, &poses, 60.0, profile, vec![]).unwrap();
            let layout: Arc<Layout> = stream.layout.clone();
            // With error diffusion (the default) and with nearest rounding, same run.
            for (suffix, diffusion) in [("", true), ("_nearest", false)] {
                let name = format!("encode/{}{suffix}/{tag}", profile.name());
                bench_encode(c, &name, &layout, &poses, diffusion);
            }
            let name = format!("encode_batch16/{}/{tag}", profile.name());
            bench_encode_batch16(c, &name, &layout, &poses);
            bench_decode(c, &format!("decode/{}/{tag}", profile.name()), &stream);
        }
        let layout = encode_poses(
            skeleton,
            &channels,
            &poses[..1],
            60.0,
            Profile::Exact,
            vec![],
        )
        .unwrap()
        .layout;
        bench_baseline(c, &format!("baseline_12bit/{tag}"), &layout, &poses);
    }
}

/// One character's poses, frame by frame, on one encoder.
fn bench_encode(
    c: &mut Criterion,
    name: &str,
    layout: &Arc<Layout>,
    poses: &[(Vec<Transform>, Vec<f32>)],
    diffusion: bool,
) {
    c.bench_function(name, |b| {
        let mut enc = Encoder::new(layout.clone());
        enc.set_error_diffusion(diffusion);
        let mut buf = Vec::with_capacity(4096);
        let mut tick = 0u64;
        b.iter(|| {
            let (local, morph) = &poses[tick as usize % poses.len()];
            buf.clear();
            enc.encode(
                tick,
                &PoseRef {
                    world: Transform::IDENTITY,
                    local,
                    morph,
                    physics: 0.0,
                },
                &mut buf,
            )
            .unwrap();
            tick += 1;
        });
    });
}

/// Sixteen characters on the same take at different phases, one per lane.
fn bench_encode_batch16(
    c: &mut Criterion,
    name: &str,
    layout: &Arc<Layout>,
    poses: &[(Vec<Transform>, Vec<f32>)],
) {
    c.bench_function(name, |b| {
        let mut batch = EncoderBatch::new(layout.clone());
        let mut outs: [Vec<u8>; BATCH] = std::array::from_fn(|_| Vec::with_capacity(4096));
        let mut tick = 0u64;
        b.iter(|| {
            let refs: [PoseRef<'_>; BATCH] = std::array::from_fn(|l| {
                let (local, morph) = &poses[(tick as usize + l * 37) % poses.len()];
                PoseRef {
                    world: Transform::IDENTITY,
                    local,
                    morph,
                    physics: 0.0,
                }
            });
            for o in &mut outs {
                o.clear();
            }
            for r in batch.encode(tick, &refs, &mut outs) {
                r.unwrap();
            }
            tick += 1;
        });
    });
}

/// The stream's frames in order, each decoded and dequantised.
fn bench_decode(c: &mut Criterion, name: &str, stream: &StreamFile) {
    let layout = &stream.layout;
    c.bench_function(name, |b| {
        let mut dec = Decoder::new(layout.clone());
        let mut pose = DecodedPose::new(layout);
        let mut i = 0usize;
        b.iter(|| {
            if i == stream.frames.len() {
                i = 0;
            }
            let (tick, f) = &stream.frames[i];
            dec.decode(*tick, f).unwrap();
            dec.pose(&mut pose).unwrap();
            i += 1;
        });
    });
}

/// Plain 12-bit smallest-three packing of the same poses.
fn bench_baseline(
    c: &mut Criterion,
    name: &str,
    layout: &Layout,
    poses: &[(Vec<Transform>, Vec<f32>)],
) {
    c.bench_function(name, |b| {
        let mut buf = Vec::with_capacity(4096);
        let mut decoded = poses[0].0.clone();
        let mut i = 0usize;
        b.iter(|| {
            buf.clear();
            pack_plain_into(layout, &poses[i % poses.len()].0, &mut buf, &mut decoded);
            std::hint::black_box((&buf, &decoded));
            i += 1;
        });
    });
}

fn coder(c: &mut Criterion) {
    use rigstream_codec::range::{P_STOP, P_ZERO, RangeWriter};
    let mut seed = 0x2545_F491_4F6C_DD1Du64;
    let mut next = move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        seed
    };
    let table: Vec<u16> = P_ZERO
        .iter()
        .flatten()
        .chain(P_STOP.iter().flatten())
        .copied()
        .collect();
    let decisions: Vec<(u16, bool)> = (0..4096)
        .map(|_| {
            let p = table[next() as usize % table.len()];
            (p, (next() % 2048) as u16 >= p)
        })
        .collect();
    let mut buf = Vec::with_capacity(1 << 14);
    c.bench_function("range_coder/decisions_4096", |b| {
        b.iter(|| {
            buf.clear();
            let mut w = RangeWriter::new(&mut buf);
            for &(p, bit) in &decisions {
                w.bit(p, bit);
            }
            w.finish();
            std::hint::black_box(&buf);
        });
    });
    let words: Vec<u32> = (0..1024).map(|_| next() as u32).collect();
    c.bench_function("range_coder/bypass_bits_4096", |b| {
        b.iter(|| {
            buf.clear();
            let mut w = RangeWriter::new(&mut buf);
            for &v in &words {
                w.bypass(v, 4);
            }
            w.finish();
            std::hint::black_box(&buf);
        });
    });
}

criterion_group!(benches, bench, coder);
criterion_main!(benches);
