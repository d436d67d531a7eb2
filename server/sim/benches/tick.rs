//! One world tick of 1,000 Foxes: a blend space plus a masked overlay layer with IK on a tenth
//! ([`rigstream_sim::crowd`], the crowd `rigstream bench crowd` runs), beside the same
//! characters playing one clip on one layer, in the same run.
//!
//! ```text
//! cargo bench -p rigstream-sim --bench tick
//! ```

#![allow(missing_docs)] // criterion_group! generates undocumented items.

use std::path::Path;

use criterion::{Criterion, criterion_group, criterion_main};
use rigstream_assets::{Limits, import_file};
use rigstream_sim::crowd::{CrowdSpec, crowd_worlds};

fn bench(c: &mut Criterion) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/Fox.glb");
    let fox = import_file(&path, 1.0, &Limits::default()).unwrap();
    let clip = |n: &str| fox.find_clip(n).unwrap() as u16;
    let sk = &fox.skeleton;
    let (neck, head) = (
        sk.find("b_Neck_04").unwrap(),
        sk.find("b_Head_05").unwrap() as u16,
    );
    let spec = CrowdSpec {
        count: 1000,
        seconds: 60.0,
        threads: 0,
        walk: clip("Walk"),
        run: clip("Run"),
        survey: clip("Survey"),
    };
    let (mut plain, mut layered) = crowd_worlds(sk, &fox.clips, neck, head, spec).unwrap();
    c.bench_function("tick/1000/single_clip", |b| b.iter(|| plain.step()));
    c.bench_function("tick/1000/layered_ik", |b| b.iter(|| layered.step()));
}

criterion_group!(benches, bench);
criterion_main!(benches);
