//! One world tick of 1,000 Foxes: a blend space plus a masked overlay layer with IK on a tenth,
//! beside the same characters playing one clip on one layer, in the same run.
//!
//! ```text
//! cargo bench -p rigstream-sim --bench tick
//! ```

#![allow(missing_docs)] // criterion_group! generates undocumented items.

use std::path::Path;
use std::sync::Arc;

use criterion::{Criterion, criterion_group, criterion_main};
use rigstream_anim::glam::Vec3;
use rigstream_anim::{JointMask, LoopMode, Transform};
use rigstream_assets::{Limits, import_file};
use rigstream_sim::{
    BlendSpace, CharacterAsset, Command, Easing, IkChain, LayerDef, LayerOp, World,
};

fn bench(c: &mut Criterion) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/Fox.glb");
    let fox = import_file(&path, 1.0, &Limits::default()).unwrap();
    let (walk, run, survey) = (
        fox.find_clip("Walk").unwrap() as u16,
        fox.find_clip("Run").unwrap() as u16,
        fox.find_clip("Survey").unwrap() as u16,
    );
    let mask = Arc::new(JointMask::from_subtrees(&fox.skeleton, &["b_Neck_04"]).unwrap());
    let mut layered = CharacterAsset::new(
        "layered".into(),
        fox.skeleton.clone(),
        fox.clips.clone(),
        vec![
            LayerDef::default(),
            LayerDef {
                name: "head".into(),
                mask: Some(mask),
                ..Default::default()
            },
        ],
        None,
    )
    .unwrap();
    layered.blend_spaces.push(
        BlendSpace {
            name: "gait".into(),
            dims: 1,
            points: vec![(walk, [1.0, 0.0]), (run, [3.0, 0.0])],
        }
        .sorted(),
    );
    let head = fox.skeleton.find("b_Head_05").unwrap() as u16;
    layered.ik.push(IkChain::LookAt {
        name: "look".into(),
        joint: head,
        forward: Vec3::Y,
        max_angle: 0.8,
    });
    let layered = Arc::new(layered);
    let plain = Arc::new(
        CharacterAsset::new(
            "plain".into(),
            fox.skeleton.clone(),
            fox.clips.clone(),
            vec![LayerDef::default()],
            None,
        )
        .unwrap(),
    );
    let n = 1000u32;
    let mut wp = World::new(60, 0).unwrap();
    let mut wl = World::new(60, 0).unwrap();
    for i in 0..n {
        let t = Transform {
            translation: Vec3::new(i as f32, 0.0, 0.0),
            ..Transform::IDENTITY
        };
        let id = wp.spawn(plain.clone(), t);
        wp.apply(
            id,
            Command::Layer {
                layer: 0,
                op: LayerOp::Play {
                    clip: walk,
                    fade: 0.0,
                    easing: Easing::Linear,
                    mode: LoopMode::Loop,
                },
            },
        )
        .unwrap();
        let id = wl.spawn(layered.clone(), t);
        wl.apply(
            id,
            Command::Layer {
                layer: 0,
                op: LayerOp::PlaySpace {
                    space: 0,
                    fade: 0.0,
                    easing: Easing::Linear,
                    param: [1.0 + (i % 20) as f32 / 10.0, 0.0],
                },
            },
        )
        .unwrap();
        wl.apply(
            id,
            Command::Layer {
                layer: 1,
                op: LayerOp::Play {
                    clip: survey,
                    fade: 0.0,
                    easing: Easing::Linear,
                    mode: LoopMode::Loop,
                },
            },
        )
        .unwrap();
        wl.apply(
            id,
            Command::Layer {
                layer: 1,
                op: LayerOp::Weight {
                    weight: 0.7,
                    duration: 0.0,
                    easing: Easing::Linear,
                },
            },
        )
        .unwrap();
        if i % 10 == 0 {
            wl.apply(
                id,
                Command::Ik {
                    chain: 0,
                    target: t.translation + Vec3::new(1.0, 1.0, 2.0),
                    pole: None,
                    weight: 1.0,
                    duration: 0.0,
                },
            )
            .unwrap();
        }
    }
    c.bench_function("tick/1000/single_clip", |b| b.iter(|| wp.step()));
    c.bench_function("tick/1000/layered_ik", |b| b.iter(|| wl.step()));
}

criterion_group!(benches, bench);
criterion_main!(benches);
