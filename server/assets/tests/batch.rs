//! The batched jobs (16 characters per vector lane) on real mocap: every lane equals the
//! one-character fast path for that character, bit for bit, on the CMU rig and clips the
//! character-tick benchmark uses.

use std::path::Path;

use rigstream_anim::glam::{Affine3A, Mat4};
use rigstream_anim::{
    BATCH, BatchLayer, BatchScratch, ClipLayer, MatrixBatch, PoseBatch, PoseSoa,
    SampleBlendScratch, SamplingCursor, Skin, local_to_model_batch, local_to_model_soa,
    sample_blend_batch, sample_blend_soa, skinning_palette_batch, skinning_palette_mat4,
};
use rigstream_assets::{Limits, import_file};

#[test]
fn a_batch_of_cmu_characters_matches_each_character_alone() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/assets/bvh");
    let files = [
        "cmu_02_01_walk.bvh",
        "cmu_16_11_walk_veer_left.bvh",
        "cmu_141_16_wave_hello.bvh",
    ];
    let assets: Vec<_> = files
        .iter()
        .map(|f| import_file(&dir.join(f), 0.0564, &Limits::default()).unwrap())
        .collect();
    let sk = &assets[0].skeleton;
    let n = sk.joint_count();
    let clips: Vec<_> = assets.iter().map(|a| &a.clips[0]).collect();
    let rest = PoseSoa::from_pose(sk.rest_pose());
    let mut model = vec![Affine3A::IDENTITY; n];
    rigstream_anim::local_to_model(sk, sk.rest_pose(), &Affine3A::IDENTITY, &mut model).unwrap();
    let skin = Skin {
        name: None,
        joints: (0..n as u16).collect(),
        inverse_bind: model.iter().map(|m| Mat4::from(m.inverse())).collect(),
    };
    let mut cursors: Vec<_> = (0..BATCH * 3)
        .map(|i| SamplingCursor::new(clips[i % 3]))
        .collect();
    let mut ref_cursors = cursors.clone();
    let (mut scratch, mut single) = (BatchScratch::new(n), SampleBlendScratch::new(n));
    let (mut pose, mut one) = (PoseBatch::new(n), PoseSoa::new(n));
    let (mut mb, mut pb) = (MatrixBatch::new(n), MatrixBatch::new(n));
    let (mut m1, mut p1) = (vec![Mat4::IDENTITY; n], vec![Mat4::IDENTITY; n]);
    let mut slerped = 0;
    for tick in 0..240 {
        let t = tick as f32 / 60.0;
        // Each character at its own point of the clips, with its own weights.
        let layers: Vec<BatchLayer> = (0..3)
            .map(|i| BatchLayer {
                clip: clips[i],
                time: std::array::from_fn(|l| (t + l as f32 * 0.37) % clips[i].duration()),
                weight: std::array::from_fn(|l| [0.5, 0.3, 0.2][i] + 0.01 * (l % 4) as f32),
            })
            .collect();
        sample_blend_batch(sk, &layers, &mut cursors, &rest, &mut scratch, &mut pose).unwrap();
        local_to_model_batch(sk, &pose, &Affine3A::IDENTITY, &mut mb).unwrap();
        skinning_palette_batch(&skin, &mb, &mut pb).unwrap();
        for l in 0..BATCH {
            let one_layers: Vec<ClipLayer> = layers.iter().map(|b| b.lane(l)).collect();
            let cur = &mut ref_cursors[l * 3..(l + 1) * 3];
            sample_blend_soa(sk, &one_layers, cur, &rest, &mut single, &mut one).unwrap();
            local_to_model_soa(sk, &one, &Affine3A::IDENTITY, &mut m1).unwrap();
            skinning_palette_mat4(&skin, &m1, &mut p1).unwrap();
            slerped += layers
                .iter()
                .filter(|b| {
                    let k = (b.time[l] * 120.0) as usize;
                    b.clip.rotations().iter().any(|r| r.needs_slerp(k))
                })
                .count();
            for j in 0..n {
                let (a, b) = (pose.get(l, j), one.get(j));
                let bits = |t: &rigstream_anim::Transform| {
                    [t.translation.to_array(), t.scale.to_array()]
                        .concat()
                        .into_iter()
                        .chain(t.rotation.to_array())
                        .map(f32::to_bits)
                        .collect::<Vec<_>>()
                };
                assert_eq!(bits(&a), bits(&b), "tick {tick}, lane {l}, joint {j}");
                let mbits = |m: Mat4| m.to_cols_array().map(f32::to_bits);
                assert_eq!(mbits(mb.get(l, j)), mbits(m1[j]), "model {tick}/{l}/{j}");
                assert_eq!(mbits(pb.get(l, j)), mbits(p1[j]), "palette {tick}/{l}/{j}");
            }
        }
    }
    assert!(
        slerped > 0,
        "some samples fall on intervals sampled with slerp"
    );
}
