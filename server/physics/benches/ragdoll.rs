//! Criterion: one 60 Hz step of 50 active ragdolls (CMU rig, 16 bodies) in rigstream's
//! ragdoll world and in a plain rapier world of the same ragdolls.
//!
//! `cargo bench -p rigstream-physics --bench ragdoll`
#![allow(missing_docs)] // criterion_group! generates an undocumented function

use std::path::PathBuf;

use criterion::{Criterion, criterion_group, criterion_main};
use rigstream_anim::glam::Affine3A;
use rigstream_physics::{Overrides, RagdollDef, RigInput, bench};

fn setup() -> (RagdollDef, Vec<Affine3A>) {
    let path =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/assets/bvh/cmu_02_01_walk.bvh");
    let a = rigstream_assets::import_file(&path, 0.0564, &Default::default()).unwrap();
    let input = RigInput {
        candidates: a.body_candidates(),
        points: vec![],
        motion: RigInput::sample_motion(&a.skeleton, &a.clips, 30),
    };
    let pose = a.neutral_pose();
    let def = RagdollDef::build(&a.skeleton, &pose, &input, &Overrides::default()).unwrap();
    let mut joints = vec![Affine3A::IDENTITY; pose.len()];
    rigstream_anim::local_to_model(&a.skeleton, &pose, &Affine3A::IDENTITY, &mut joints).unwrap();
    (def, joints)
}

fn steps(c: &mut Criterion) {
    let (def, joints) = setup();
    let mut g = c.benchmark_group("ragdoll_step_50");
    g.sample_size(20);
    g.bench_function("rigstream", |b| {
        b.iter_batched_ref(
            || bench::ragdoll_grid(&def, &joints, 50),
            |(w, r)| bench::run_ragdolls(w, r, 10),
            criterion::BatchSize::LargeInput,
        )
    });
    g.bench_function("plain_rapier", |b| {
        b.iter_batched_ref(
            || bench::plain_grid(&def, &joints, 50),
            |p| bench::run_plain(p, 10),
            criterion::BatchSize::LargeInput,
        )
    });
    g.finish();
}

criterion_group!(benches, steps);
criterion_main!(benches);
