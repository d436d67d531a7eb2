//! The per-tick digest of 10,000 layered Foxes (the crowd of `rigstream bench crowd`):
//! `World::digest_tick` (state words, `rigstream_sim::digest`) beside the checkpoint pose
//! digest and, as the baseline in the same run, SHA-256 over every pose's bits (what the tick
//! digest hashed before). The budget: ≤ 5 % of a 60 Hz tick (0.83 ms). `state_hashes_alone`
//! is the part no SHA instruction speeds up (the XXH3 of every character's state words);
//! the rest is SHA-256 over 120 KB of records. Build with
//! `RUSTFLAGS='--cfg sha2_backend="soft"'` (and its own target dir) for a CPU without SHA
//! instructions.
//!
//! ```text
//! cargo bench -p rigstream-sim --bench digest
//! ```

#![allow(missing_docs)] // criterion_group! generates undocumented items.

use std::path::Path;

use criterion::{Criterion, criterion_group, criterion_main};
use rigstream_assets::{Limits, import_file};
use rigstream_sim::World;
use rigstream_sim::crowd::{CrowdSpec, crowd_worlds};
use sha2::{Digest, Sha256};

/// SHA-256 over every character's world transform, pose and morph weights: the tick digest
/// before state words.
fn every_pose(w: &World) -> [u8; 32] {
    let mut h = Sha256::new();
    for c in w.characters() {
        h.update(c.id.to_le_bytes());
        for t in std::iter::once(&c.world).chain(&c.pose) {
            for v in t
                .translation
                .to_array()
                .into_iter()
                .chain(t.rotation.to_array())
                .chain(t.scale.to_array())
            {
                h.update(v.to_bits().to_le_bytes());
            }
        }
        for v in &c.morph {
            h.update(v.to_bits().to_le_bytes());
        }
    }
    h.finalize().into()
}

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
        count: 10_000,
        seconds: 60.0,
        threads: 0,
        walk: clip("Walk"),
        run: clip("Run"),
        survey: clip("Survey"),
    };
    let (_, mut layered) = crowd_worlds(sk, &fox.clips, neck, head, spec).unwrap();
    for _ in 0..30 {
        layered.step();
    }
    let prev = [0u8; 32];
    c.bench_function("digest/10000/tick_state_words", |b| {
        b.iter(|| layered.digest_tick(&prev))
    });
    c.bench_function("digest/10000/state_hashes_alone", |b| {
        b.iter(|| layered.character_hashes())
    });
    c.bench_function("digest/10000/checkpoint_poses", |b| {
        b.iter(|| layered.pose_digest())
    });
    c.bench_function("digest/10000/baseline_sha256_every_pose", |b| {
        b.iter(|| every_pose(&layered))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
