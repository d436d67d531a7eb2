//! Per-character animation cost: sample 3 clips, blend, local-to-model, palette; on the real
//! 31-joint CMU rig and on a 65-joint rig (the same rig padded with 34 animated helper
//! joints). Also LBS and DQS nanoseconds per vertex on CesiumMan. After criterion, the same
//! 3-clip workload runs through three.js's AnimationMixer in Node (tests/threejs/bench.mjs)
//! and the ratio is printed.
//!
//! ```text
//! cargo bench -p rigstream-assets --bench character_tick
//! ```

#![allow(missing_docs)]

use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::time::Instant;

use criterion::measurement::WallTime;
use criterion::{BenchmarkGroup, Criterion, Throughput};
use rigstream_anim::glam::{Affine3A, Mat4, Quat, Vec3};
use rigstream_anim::{
    BATCH, BatchLayer, BatchScratch, BlendLayer, Clip, ClipLayer, DualQuat, Interpolation,
    MatrixBatch, PoseBatch, PoseSoa, SampleBlendScratch, SamplingCursor, Skeleton, Skin, Track,
    Transform, blend_poses, blend_soa, dual_quat_palette, local_to_model, local_to_model_batch,
    local_to_model_soa, sample_blend_batch, sample_blend_soa, sample_clip, sample_clip_soa,
    skin_dual_quat, skin_linear, skinning_palette, skinning_palette_batch, skinning_palette_mat4,
};
use rigstream_assets::{Limits, import_file};

const CLIPS: [&str; 3] = [
    "cmu_02_01_walk.bvh",
    "cmu_16_11_walk_veer_left.bvh",
    "cmu_141_16_wave_hello.bvh",
];
const WEIGHTS: [f32; 3] = [0.5, 0.3, 0.2];
const DT: f32 = 1.0 / 60.0;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

struct Rig {
    skeleton: Skeleton,
    rest: PoseSoa,
    clips: Vec<Clip>,
    skin: Skin,
    animated_joints: usize,
}

/// The CMU rig with the three clips; `extra` helper joints appended, each a child of animated
/// joint `k % 31` driven by a copy of that joint's rotation track.
fn rig(extra: usize) -> Rig {
    let dir = repo().join("tests/assets/bvh");
    let assets: Vec<_> = CLIPS
        .iter()
        .map(|f| import_file(&dir.join(f), 0.0564, &Limits::default()).expect("bench asset"))
        .collect();
    let base = &assets[0].skeleton;
    let animated: Vec<usize> = (0..base.joint_count())
        .filter(|&j| !assets[0].end_site[j])
        .collect();
    let mut names = base.names().to_vec();
    let mut parents = base.parents().to_vec();
    let mut rest = base.rest_pose().to_vec();
    for k in 0..extra {
        names.push(format!("helper{k}"));
        parents.push(animated[k % animated.len()] as u16);
        rest.push(Transform {
            translation: Vec3::new(0.0, 0.05, 0.0),
            ..Transform::IDENTITY
        });
    }
    let skeleton = Skeleton::new(names, parents, rest).unwrap();
    let n = skeleton.joint_count();
    let clips = assets
        .iter()
        .map(|a| {
            let c = &a.clips[0];
            let mut rotations: Vec<Track<Quat>> = c.rotations().to_vec();
            for k in 0..extra {
                let src = &c.rotations()[k % c.rotations().len()];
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
            Clip::new(
                c.name.clone(),
                c.translations().to_vec(),
                rotations,
                vec![],
                vec![],
                n,
                0,
            )
            .unwrap()
        })
        .collect();
    let mut model = vec![Affine3A::IDENTITY; n];
    local_to_model(
        &skeleton,
        skeleton.rest_pose(),
        &Affine3A::IDENTITY,
        &mut model,
    )
    .unwrap();
    let skin = Skin {
        name: None,
        joints: (0..n as u16).collect(),
        inverse_bind: model.iter().map(|m| (*m).inverse().into()).collect(),
    };
    Rig {
        rest: PoseSoa::from_pose(skeleton.rest_pose()),
        animated_joints: animated.len() + extra,
        skeleton,
        clips,
        skin,
    }
}

/// One character's state on the plane (structure-of-arrays) path: the core's fast jobs.
struct Character {
    /// Sample and blend in one pass (`sample_blend_soa`), or one pose per clip
    /// (`sample_clip_soa`, then `blend_soa`).
    fused: bool,
    cursors: Vec<SamplingCursor>,
    poses: Vec<PoseSoa>,
    weights: Vec<f32>,
    blended: PoseSoa,
    scratch: SampleBlendScratch,
    model: Vec<Mat4>,
    palette: Vec<Mat4>,
    time: f32,
}

impl Character {
    fn new(rig: &Rig, fused: bool) -> Self {
        let n = rig.skeleton.joint_count();
        Self {
            fused,
            cursors: rig.clips.iter().map(SamplingCursor::new).collect(),
            poses: vec![rig.rest.clone(); 3],
            weights: vec![0.0; rig.rest.width()],
            blended: rig.rest.clone(),
            scratch: SampleBlendScratch::new(n),
            model: vec![Mat4::IDENTITY; n],
            palette: vec![Mat4::IDENTITY; n],
            time: 0.0,
        }
    }

    /// The three clips at `time`, sampled and blended in one pass into `blended`.
    fn sample_blend(&mut self, rig: &Rig, time: f32) {
        let layers: [ClipLayer; 3] = std::array::from_fn(|k| ClipLayer {
            clip: &rig.clips[k],
            time: time % rig.clips[k].duration(),
            weight: WEIGHTS[k],
        });
        sample_blend_soa(
            &rig.skeleton,
            &layers,
            &mut self.cursors,
            &rig.rest,
            &mut self.scratch,
            &mut self.blended,
        )
        .unwrap();
    }

    /// The three clips at `time`, each sampled into its own pose.
    fn sample_each(&mut self, rig: &Rig, time: f32) {
        for (k, clip) in rig.clips.iter().enumerate() {
            sample_clip_soa(
                clip,
                &rig.skeleton,
                time % clip.duration(),
                &mut self.cursors[k],
                &rig.rest,
                &mut self.poses[k],
            )
            .unwrap();
        }
    }

    /// The three poses of [`Character::sample_each`] blended into `blended`.
    fn blend_each(&mut self, rig: &Rig) {
        let blend: [(&PoseSoa, f32); 3] = std::array::from_fn(|k| (&self.poses[k], WEIGHTS[k]));
        blend_soa(&blend, &rig.rest, &mut self.weights, &mut self.blended).unwrap();
    }

    fn tick(&mut self, rig: &Rig) {
        self.time += DT;
        if self.fused {
            self.sample_blend(rig, self.time);
        } else {
            self.sample_each(rig, self.time);
            self.blend_each(rig);
        }
        local_to_model_soa(
            &rig.skeleton,
            &self.blended,
            &Affine3A::IDENTITY,
            &mut self.model,
        )
        .unwrap();
        skinning_palette_mat4(&rig.skin, &self.model, &mut self.palette).unwrap();
        black_box(&self.palette);
    }
}

/// [`BATCH`] characters through the batched jobs (one character per lane), each at its own
/// point of the clips (0.37 s apart) with its own key cursors.
struct Crowd {
    cursors: Vec<SamplingCursor>,
    scratch: BatchScratch,
    pose: PoseBatch,
    model: MatrixBatch,
    palette: MatrixBatch,
    time: f32,
}

impl Crowd {
    fn new(rig: &Rig) -> Self {
        let n = rig.skeleton.joint_count();
        Self {
            cursors: (0..BATCH * 3)
                .map(|i| SamplingCursor::new(&rig.clips[i % 3]))
                .collect(),
            scratch: BatchScratch::new(n),
            pose: PoseBatch::new(n),
            model: MatrixBatch::new(n),
            palette: MatrixBatch::new(rig.skin.joints.len()),
            time: 0.0,
        }
    }

    fn sample_blend(&mut self, rig: &Rig, time: f32) {
        let layers: [BatchLayer; 3] = std::array::from_fn(|k| BatchLayer {
            clip: &rig.clips[k],
            time: std::array::from_fn(|l| (time + l as f32 * 0.37) % rig.clips[k].duration()),
            weight: [WEIGHTS[k]; BATCH],
        });
        sample_blend_batch(
            &rig.skeleton,
            &layers,
            &mut self.cursors,
            &rig.rest,
            &mut self.scratch,
            &mut self.pose,
        )
        .unwrap();
    }

    /// One tick of all [`BATCH`] characters.
    fn tick(&mut self, rig: &Rig) {
        self.time += DT;
        self.sample_blend(rig, self.time);
        local_to_model_batch(
            &rig.skeleton,
            &self.pose,
            &Affine3A::IDENTITY,
            &mut self.model,
        )
        .unwrap();
        skinning_palette_batch(&rig.skin, &self.model, &mut self.palette).unwrap();
        black_box(&self.palette);
    }
}

/// The same workload through the per-joint jobs (`Transform` slices): the baseline the
/// plane path is measured against in the same run.
struct PerJointCharacter {
    cursors: Vec<SamplingCursor>,
    poses: Vec<Vec<Transform>>,
    blended: Vec<Transform>,
    scratch: Vec<f32>,
    model: Vec<Affine3A>,
    palette: Vec<Affine3A>,
    time: f32,
}

impl PerJointCharacter {
    fn new(rig: &Rig) -> Self {
        let n = rig.skeleton.joint_count();
        Self {
            cursors: rig.clips.iter().map(SamplingCursor::new).collect(),
            poses: vec![rig.skeleton.rest_pose().to_vec(); 3],
            blended: rig.skeleton.rest_pose().to_vec(),
            scratch: vec![0.0; n],
            model: vec![Affine3A::IDENTITY; n],
            palette: vec![Affine3A::IDENTITY; n],
            time: 0.0,
        }
    }

    fn tick(&mut self, rig: &Rig) {
        self.time += DT;
        for k in 0..3 {
            let clip = &rig.clips[k];
            let t = self.time % clip.duration();
            sample_clip(
                clip,
                &rig.skeleton,
                t,
                &mut self.cursors[k],
                &mut self.poses[k],
                &mut [],
            )
            .unwrap();
        }
        let layers: [BlendLayer<'_>; 3] = std::array::from_fn(|k| BlendLayer {
            pose: &self.poses[k],
            weight: WEIGHTS[k],
            mask: None,
        });
        blend_poses(
            &layers,
            rig.skeleton.rest_pose(),
            &mut self.scratch,
            &mut self.blended,
        )
        .unwrap();
        local_to_model(
            &rig.skeleton,
            &self.blended,
            &Affine3A::IDENTITY,
            &mut self.model,
        )
        .unwrap();
        skinning_palette(&rig.skin, &self.model, &mut self.palette).unwrap();
        black_box(&self.palette);
    }
}

/// Best of 5 runs of 200k character-ticks, for the batched path, the plane path and the
/// per-joint path interleaved.
fn ticks_per_second(rig: &Rig) -> (f64, f64, f64) {
    let mut crowd = Crowd::new(rig);
    let mut ch = Character::new(rig, true);
    let mut pj = PerJointCharacter::new(rig);
    let (mut best_batch, mut best, mut best_pj) = (0.0f64, 0.0f64, 0.0f64);
    let n = 200_000;
    for _ in 0..5 {
        let start = Instant::now();
        for _ in 0..n / BATCH {
            crowd.tick(rig);
        }
        best_batch = best_batch.max((n / BATCH * BATCH) as f64 / start.elapsed().as_secs_f64());
        let start = Instant::now();
        for _ in 0..n {
            ch.tick(rig);
        }
        best = best.max(n as f64 / start.elapsed().as_secs_f64());
        let start = Instant::now();
        for _ in 0..n {
            pj.tick(rig);
        }
        best_pj = best_pj.max(n as f64 / start.elapsed().as_secs_f64());
    }
    (best_batch, best, best_pj)
}

fn main() {
    let rigs = [("cmu31", rig(0)), ("cmu65", rig(34))];
    let mut c = Criterion::default().configure_from_args();
    // Whole character ticks on each rig: the fast path, its plane stages, the per-joint
    // jobs, and batches.
    bench_ticks(&mut c, &rigs);
    // The fast path's stages alone, on the 65-joint rig.
    {
        let rig = &rigs[1].1;
        let mut g = c.benchmark_group("character_stage_cmu65");
        g.throughput(Throughput::Elements(1));
        bench_stages(&mut g, rig);
        // The batched stages, per batch of `BATCH` characters (throughput per character).
        g.throughput(Throughput::Elements(BATCH as u64));
        bench_batch_stages(&mut g, rig);
        g.finish();
    }
    // Skinning on the CesiumMan mesh (3,273 vertices, 4 weights), posed mid-walk.
    bench_skinning(&mut c);
    c.final_summary();
    // `cargo test --all-targets` runs this binary without `--bench` (criterion's test mode):
    // stop here rather than time unoptimised code.
    // `--profile-time` (criterion's profiling mode) skips the summary too, so a profiler sees
    // only the benchmarks asked for.
    if !std::env::args().any(|a| a == "--bench") || std::env::args().any(|a| a == "--profile-time")
    {
        return;
    }
    // Side by side: the same workload through three.js in Node.
    compare_with_threejs(&rigs);
}

/// One character tick on each rig, four ways: the fast path, its plane stages one by one,
/// the per-joint jobs, and a batch of [`BATCH`].
fn bench_ticks(c: &mut Criterion, rigs: &[(&str, Rig)]) {
    let mut g = c.benchmark_group("character_tick");
    g.throughput(Throughput::Elements(1));
    for (name, rig) in rigs {
        let mut ch = Character::new(rig, true);
        g.bench_function(format!("{name}_3clips_blend_fk_palette"), |b| {
            b.iter(|| ch.tick(rig))
        });
        let mut st = Character::new(rig, false);
        g.bench_function(
            format!("{name}_3clips_blend_fk_palette_plane_stages"),
            |b| b.iter(|| st.tick(rig)),
        );
        let mut pj = PerJointCharacter::new(rig);
        g.bench_function(format!("{name}_3clips_blend_fk_palette_per_joint"), |b| {
            b.iter(|| pj.tick(rig))
        });
        // Criterion times one batch; its throughput is per character.
        g.throughput(Throughput::Elements(BATCH as u64));
        let mut crowd = Crowd::new(rig);
        g.bench_function(
            format!("{name}_3clips_blend_fk_palette_batch{BATCH}"),
            |b| b.iter(|| crowd.tick(rig)),
        );
        g.throughput(Throughput::Elements(1));
    }
    g.finish();
}

/// The one-character stages: sampling and blending (fused, separate, at a fixed time), FK,
/// the palette.
fn bench_stages(g: &mut BenchmarkGroup<'_, WallTime>, rig: &Rig) {
    let mut ch = Character::new(rig, true);
    ch.tick(rig);
    g.bench_function("sample_blend", |b| {
        b.iter(|| {
            ch.time += DT;
            ch.sample_blend(rig, ch.time);
            black_box(&ch.blended);
        })
    });
    let mut st = Character::new(rig, false);
    st.tick(rig);
    g.bench_function("sample_clip_soa_x3", |b| {
        b.iter(|| {
            st.time += DT;
            st.sample_each(rig, st.time);
            black_box(&st.poses);
        })
    });
    g.bench_function("blend_soa", |b| {
        b.iter(|| {
            st.blend_each(rig);
            black_box(&st.blended);
        })
    });
    // The same instant every time: the keys stay in the first-level cache.
    let t0 = ch.time;
    g.bench_function("sample_blend_same_time", |b| {
        b.iter(|| {
            ch.sample_blend(rig, t0);
            black_box(&ch.blended);
        })
    });
    g.bench_function("local_to_model", |b| {
        b.iter(|| {
            local_to_model_soa(
                &rig.skeleton,
                black_box(&ch.blended),
                &Affine3A::IDENTITY,
                &mut ch.model,
            )
            .unwrap();
            black_box(&ch.model);
        })
    });
    g.bench_function("palette", |b| {
        b.iter(|| {
            skinning_palette_mat4(&rig.skin, black_box(&ch.model), &mut ch.palette).unwrap();
            black_box(&ch.palette);
        })
    });
}

/// The batched stages, one batch of [`BATCH`] characters per iteration.
fn bench_batch_stages(g: &mut BenchmarkGroup<'_, WallTime>, rig: &Rig) {
    let mut crowd = Crowd::new(rig);
    crowd.tick(rig);
    g.bench_function(format!("sample_blend_batch{BATCH}"), |b| {
        b.iter(|| {
            crowd.time += DT;
            crowd.sample_blend(rig, crowd.time);
            black_box(&crowd.pose);
        })
    });
    g.bench_function(format!("local_to_model_batch{BATCH}"), |b| {
        b.iter(|| {
            local_to_model_batch(
                &rig.skeleton,
                black_box(&crowd.pose),
                &Affine3A::IDENTITY,
                &mut crowd.model,
            )
            .unwrap();
            black_box(&crowd.model);
        })
    });
    g.bench_function(format!("palette_batch{BATCH}"), |b| {
        b.iter(|| {
            skinning_palette_batch(&rig.skin, black_box(&crowd.model), &mut crowd.palette).unwrap();
            black_box(&crowd.palette);
        })
    });
}

/// LBS and DQS per vertex on CesiumMan's mesh, posed at 1 s into its walk.
fn bench_skinning(c: &mut Criterion) {
    let cesium = import_file(
        &repo().join("tests/assets/gltf/CesiumMan.glb"),
        1.0,
        &Limits::default(),
    )
    .expect("CesiumMan");
    let mesh = &cesium.meshes[0];
    let skin = &cesium.skins[mesh.skin.unwrap()];
    let pose = rigstream_assets::evaluate(&cesium, Some(0), 1.0, Default::default()).unwrap();
    let mut palette = vec![Affine3A::IDENTITY; skin.joints.len()];
    skinning_palette(skin, &pose.world, &mut palette).unwrap();
    let mut dq = vec![DualQuat::IDENTITY; skin.joints.len()];
    dual_quat_palette(skin, &pose.world, &mut dq).unwrap();
    let prim = &mesh.primitive;
    let inf = prim.influences.as_ref().unwrap();
    let normals = prim.normals.clone().unwrap();
    let n = prim.vertex_count();
    let (mut op, mut on) = (vec![Vec3::ZERO; n], vec![Vec3::ZERO; n]);
    {
        let mut g = c.benchmark_group("skinning_per_vertex");
        g.throughput(Throughput::Elements(n as u64));
        g.bench_function("lbs4_cesiumman", |b| {
            b.iter(|| {
                skin_linear(inf, &palette, &prim.positions, &normals, &mut op, &mut on).unwrap()
            })
        });
        g.bench_function("dqs4_cesiumman", |b| {
            b.iter(|| {
                skin_dual_quat(inf, &dq, &prim.positions, &normals, &mut op, &mut on).unwrap()
            })
        });
        g.finish();
    }
}

/// Ticks per second of each rig, batched, one at a time and per joint, beside three.js's
/// AnimationMixer on the same workload (`tests/threejs/bench.mjs`, when node is there).
fn compare_with_threejs(rigs: &[(&str, Rig)]) {
    println!(
        "\nrigstream vs three.js AnimationMixer (3 clips, weights 0.5/0.3/0.2, FK, palette), one core:"
    );
    for (name, rig) in rigs {
        let (batched, ours, per_joint) = ticks_per_second(rig);
        let script = repo().join("tests/threejs/bench.mjs");
        let out = std::process::Command::new("node")
            .arg(&script)
            .arg(rig.animated_joints.to_string())
            .output();
        let theirs = out
            .ok()
            .filter(|o| o.status.success())
            .and_then(|o| String::from_utf8(o.stdout).ok())
            .and_then(|s| s.trim().parse::<f64>().ok());
        match theirs {
            Some(t) => println!(
                "  {name} ({} animated joints): rigstream batched ({BATCH} characters per batch) {:.0} character-ticks/s, one character at a time {:.0} (per-joint jobs {:.0}, {:.2}x), three.js {:.0}, ratio {:.1}x batched, {:.1}x one at a time",
                rig.animated_joints,
                batched,
                ours,
                per_joint,
                ours / per_joint,
                t,
                batched / t,
                ours / t
            ),
            None => println!(
                "  {name}: rigstream batched {batched:.0}, one at a time {ours:.0} character-ticks/s; three.js not run (needs node and `npm ci` in tests/threejs)"
            ),
        }
    }
}
