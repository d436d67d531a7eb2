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
use rigstream_anim::Transform;
use rigstream_assets::{Limits, import_file};
use rigstream_codec::baseline::pack_plain;
use rigstream_codec::{
    DecodedPose, Decoder, Encoder, Layout, PoseRef, Profile, channels_from_clip, encode_poses,
    sample_at_rate,
};

fn bench(c: &mut Criterion) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/assets/bvh");
    for (file, scale) in [
        ("cmu_02_01_walk.bvh", 0.0564),
        ("cmu_10_01_soccer_kick_daz.bvh", 0.01),
    ] {
        let asset = import_file(&root.join(file), scale, &Limits::default()).unwrap();
        let clip = &asset.clips[0];
        let poses = sample_at_rate(&asset.skeleton, clip, 60.0).unwrap();
        let channels = channels_from_clip(&asset.skeleton, clip);
        let tag = format!("{}j", asset.skeleton.joint_count());
        for profile in [Profile::Exact, Profile::Preview] {
            let stream =
                encode_poses(&asset.skeleton, &channels, &poses, 60.0, profile, vec![]).unwrap();
            let layout: Arc<Layout> = stream.layout.clone();
            // With error diffusion (the default) and with nearest rounding, same run.
            for (suffix, diffusion) in [("", true), ("_nearest", false)] {
                let name = format!("encode/{}{suffix}/{tag}", profile.name());
                c.bench_function(&name, |b| {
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
            c.bench_function(&format!("decode/{}/{tag}", profile.name()), |b| {
                let mut dec = Decoder::new(layout.clone());
                let mut pose = DecodedPose::new(&layout);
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
        let layout = encode_poses(
            &asset.skeleton,
            &channels,
            &poses[..1],
            60.0,
            Profile::Exact,
            vec![],
        )
        .unwrap()
        .layout;
        c.bench_function(&format!("baseline_12bit/{tag}"), |b| {
            let mut buf = Vec::with_capacity(4096);
            let mut i = 0usize;
            b.iter(|| {
                buf.clear();
                std::hint::black_box(pack_plain(&layout, &poses[i % poses.len()].0, &mut buf));
                i += 1;
            });
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
