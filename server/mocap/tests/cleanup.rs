//! Cleanup filters on a synthetic signal with known noise and on the shared CMU and ACCAD
//! takes: zero-phase offline and causal live, jitter removed above the cut-off and the
//! motion kept below it, pops bridged, a loop's seam blended, and a cleaned take exported
//! as BVH and read back to the same poses.

use std::path::Path;

use rigstream_anim::glam::{Affine3A, Quat, Vec3};
use rigstream_anim::{NO_PARENT, Skeleton, Transform, local_to_model};
use rigstream_assets::{Asset, BvhExport, Limits, export_bvh, import_bvh, import_file};
use rigstream_mocap::{FilterSpec, FilterStack, MocapError, Mode, Take};

const RATE: f32 = 120.0;

/// A deterministic uniform noise in -1..1 (a 64-bit LCG).
struct Noise(u64);
impl Noise {
    fn next(&mut self) -> f32 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    }
}

fn cmu() -> Asset {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/cmu_02_01_walk.bvh");
    import_file(&path, 0.056444, &Limits::default()).unwrap()
}

fn take_of(a: &Asset) -> Take {
    Take::from_clip(&a.skeleton, &a.clips[0], RATE).unwrap()
}

/// A two-joint take whose child swings ±0.5 rad at 1 Hz about x, with ±0.03 rad noise; and
/// the clean angles.
fn swing(frames: usize) -> (Take, Vec<f32>) {
    let sk = Skeleton::new(
        vec!["root".into(), "arm".into()],
        vec![NO_PARENT, 0],
        vec![
            Transform::IDENTITY,
            Transform {
                translation: Vec3::Y,
                ..Transform::IDENTITY
            },
        ],
    )
    .unwrap();
    let mut noise = Noise(7);
    let clean: Vec<f32> = (0..frames)
        .map(|f| 0.5 * (std::f32::consts::TAU * f as f32 / RATE).sin())
        .collect();
    let frames = clean
        .iter()
        .map(|a| {
            let mut p = sk.rest_pose().to_vec();
            p[1].rotation = Quat::from_rotation_x(a + 0.03 * noise.next());
            p
        })
        .collect();
    (
        Take {
            skeleton: sk,
            rate_hz: RATE,
            frames,
        },
        clean,
    )
}

/// The arm's signed angle about x per frame.
fn angles(t: &Take) -> Vec<f32> {
    t.frames
        .iter()
        .map(|p| p[1].rotation.to_axis_angle())
        .map(|(ax, a)| a * ax.x.signum())
        .collect()
}

/// The shift (frames, output later than `clean` when positive) that best lines `out` up with `clean`.
fn lag(out: &[f32], clean: &[f32]) -> i32 {
    (-10..=10)
        .min_by(|&a, &b| {
            let err = |s: i32| -> f32 {
                (100..out.len() - 100)
                    .map(|i| (out[i] - clean[(i as i32 - s) as usize]).powi(2))
                    .sum()
            };
            err(a).total_cmp(&err(b))
        })
        .unwrap()
}

fn stack(filters: Vec<FilterSpec>) -> FilterStack {
    FilterStack {
        filters,
        report_cutoff_hz: None,
    }
}

fn butterworth(cutoff_hz: f64) -> FilterSpec {
    FilterSpec::Butterworth {
        cutoff_hz,
        order: 2,
        joints: vec![],
        chains: vec![],
    }
}

#[test]
fn butterworth_is_zero_phase_offline_and_causal_live_and_one_euro_is_causal() {
    let (take, clean) = swing(1200);
    let noisy_rms = (angles(&take)
        .iter()
        .zip(&clean)
        .map(|(a, c)| (a - c).powi(2))
        .sum::<f32>()
        / 1200.0)
        .sqrt();
    let s = stack(vec![butterworth(4.0)]);
    let one_euro = stack(vec![FilterSpec::OneEuro {
        min_cutoff_hz: 1.0,
        beta: 0.3,
        joints: vec![],
        chains: vec![],
    }]);
    let (offline, _) = s.apply(&take, Mode::Offline).unwrap();
    let (live, _) = s.apply(&take, Mode::Live).unwrap();
    let (oe, _) = one_euro.apply(&take, Mode::Offline).unwrap();
    let rms = |t: &Take| {
        (angles(t)
            .iter()
            .zip(&clean)
            .skip(100)
            .take(1000)
            .map(|(a, c)| (a - c).powi(2))
            .sum::<f32>()
            / 1000.0)
            .sqrt()
    };
    eprintln!(
        "noise rms {noisy_rms:.4} rad; offline {:.4} (lag {}), live {:.4} (lag {}), one-euro {:.4} (lag {})",
        rms(&offline),
        lag(&angles(&offline), &clean),
        rms(&live),
        lag(&angles(&live), &clean),
        rms(&oe),
        lag(&angles(&oe), &clean)
    );
    assert_eq!(lag(&angles(&offline), &clean), 0, "zero-phase: no lag");
    assert!(
        rms(&offline) < noisy_rms / 3.0,
        "the noise mostly removed: {} of {noisy_rms}",
        rms(&offline)
    );
    assert!(lag(&angles(&live), &clean) >= 2, "a causal low-pass lags");
    // Causality: change every frame from 600 on; live outputs before 600 keep their bits,
    // offline ones do not.
    let mut later = take.clone();
    for p in &mut later.frames[600..] {
        p[1].rotation = Quat::from_rotation_x(1.2);
    }
    let (live2, _) = s.apply(&later, Mode::Live).unwrap();
    let (oe2, _) = one_euro.apply(&later, Mode::Offline).unwrap();
    let (offline2, _) = s.apply(&later, Mode::Offline).unwrap();
    assert_eq!(
        live.frames[..600],
        live2.frames[..600],
        "live Butterworth reads no later frame"
    );
    assert_eq!(
        oe.frames[..600],
        oe2.frames[..600],
        "one-euro reads no later frame"
    );
    assert_ne!(
        offline.frames[590..600],
        offline2.frames[590..600],
        "zero-phase reads both ways"
    );
}

#[test]
fn jitter_above_the_cutoff_drops_five_fold_and_the_motion_below_it_stays_within_a_degree() {
    for file in ["cmu_02_01_walk.bvh", "accad_male2_B3_walk.bvh"] {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../assets")
            .join(file);
        let a = import_file(&path, 0.01, &Limits::default()).unwrap();
        let mut take = take_of(&a);
        // ±1° of uniform jitter on every rotation.
        let mut noise = Noise(11);
        for p in &mut take.frames {
            for t in p.iter_mut() {
                let jitter =
                    Vec3::new(noise.next(), noise.next(), noise.next()) * 1f32.to_radians();
                t.rotation = (t.rotation * Quat::from_scaled_axis(jitter)).normalize();
            }
        }
        // A 10 Hz fourth-order low-pass; the figures split at 6 Hz, the walk's own motion
        // lying below it.
        let filter = FilterSpec::Butterworth {
            cutoff_hz: 10.0,
            order: 4,
            joints: vec![],
            chains: vec![],
        };
        let s = FilterStack {
            filters: vec![filter],
            report_cutoff_hz: Some(6.0),
        };
        let (_, reports) = s.apply(&take, Mode::Offline).unwrap();
        let f = &reports[0].figures;
        let ratio = f[0].before / f[0].after;
        eprintln!(
            "{file}: {} {:.3e} → {:.3e} ({ratio:.1}×); {} {:.3}",
            f[0].name, f[0].before, f[0].after, f[1].name, f[1].after
        );
        assert!(ratio >= 5.0, "{file}: jitter reduced {ratio}×");
        assert!(
            f[1].after <= 1.0,
            "{file}: {} degrees changed below the cut-off",
            f[1].after
        );
    }
}

#[test]
fn pops_are_bridged_and_a_loop_seam_is_blended() {
    let a = cmu();
    let mut take = take_of(&a);
    let knee = take.joint("LeftLeg", "test").unwrap();
    for f in [60, 150, 250] {
        take.frames[f][knee].rotation =
            (take.frames[f][knee].rotation * Quat::from_rotation_x(0.6)).normalize();
    }
    let spikes = FilterSpec::Spikes {
        half_window: 3,
        threshold_sigma: 4.0,
        floor_deg: 5.0,
        joints: vec![],
        chains: vec![],
    };
    let (clean, reports) = stack(vec![spikes]).apply(&take, Mode::Offline).unwrap();
    let f = &reports[0].figures;
    eprintln!(
        "spikes: {} {}; {} {:.0} → {:.0}",
        f[0].name, f[0].after, f[1].name, f[1].before, f[1].after
    );
    assert!(
        f[0].after >= 3.0 && f[0].after <= 12.0,
        "{} joint-frames replaced",
        f[0].after
    );
    for fr in [60, 150, 250] {
        let step = clean.frames[fr][knee]
            .rotation
            .angle_between(clean.frames[fr - 1][knee].rotation);
        assert!(step < 0.1, "frame {fr}: still a {step} rad pop");
    }
    assert!(f[1].after < 0.5 * f[1].before);
    let lp = FilterSpec::Loop {
        start_s: 0.8,
        end_s: 1.8,
        blend_s: 0.25,
    };
    let (looped, reports) = stack(vec![lp]).apply(&clean, Mode::Offline).unwrap();
    let f = &reports[0].figures;
    eprintln!(
        "loop: {} {:.1} → {:.1}; {} {:.2} → {:.2}",
        f[1].name, f[1].before, f[1].after, f[2].name, f[2].before, f[2].after
    );
    assert_eq!(looped.frame_count(), 120);
    assert!(f[1].after < f[1].before, "the seam closes");
    assert!(
        f[1].after <= 2.0 * f[2].before.max(1.0),
        "the seam is no bigger than a frame's step"
    );
}

#[test]
fn a_cleaned_take_exports_as_bvh_and_reads_back_to_the_same_poses() {
    let a = cmu();
    let take = take_of(&a);
    let filters = vec![
        FilterSpec::Spikes {
            half_window: 3,
            threshold_sigma: 4.0,
            floor_deg: 5.0,
            joints: vec![],
            chains: vec![],
        },
        butterworth(8.0),
        FilterSpec::RootSmooth { cutoff_hz: 2.0 },
        FilterSpec::Trim {
            start_s: 0.5,
            end_s: 2.5,
        },
    ];
    let (clean, _) = stack(filters).apply(&take, Mode::Offline).unwrap();
    let text = export_bvh(&BvhExport {
        skeleton: &clean.skeleton,
        end_site: &a.end_site,
        frames: &clean.frames,
        frame_time: 1.0 / RATE as f64,
        unit_scale: 0.056444,
    })
    .unwrap();
    let b = import_bvh("clean.bvh", text.as_bytes(), 0.056444, &Limits::default()).unwrap();
    let back = take_of(&b);
    assert_eq!(back.frame_count(), clean.frame_count());
    let n = clean.skeleton.joint_count();
    let (mut x, mut y) = (vec![Affine3A::IDENTITY; n], vec![Affine3A::IDENTITY; n]);
    local_to_model(
        &clean.skeleton,
        &clean.frames[0],
        &Affine3A::IDENTITY,
        &mut x,
    )
    .unwrap();
    let height = x.iter().map(|m| m.translation.y).fold(f32::MIN, f32::max)
        - x.iter().map(|m| m.translation.y).fold(f32::MAX, f32::min);
    let mut worst = 0.0f32;
    for (p, q) in clean.frames.iter().zip(&back.frames) {
        local_to_model(&clean.skeleton, p, &Affine3A::IDENTITY, &mut x).unwrap();
        local_to_model(&b.skeleton, q, &Affine3A::IDENTITY, &mut y).unwrap();
        for (m, k) in x.iter().zip(&y) {
            worst = worst.max(Vec3::from(m.translation).distance(Vec3::from(k.translation)));
        }
    }
    eprintln!("BVH round trip: worst joint {worst:.2e} m of a {height:.3} m figure");
    assert!(
        worst <= 1e-4 * height,
        "{worst} m apart, bound {}",
        1e-4 * height
    );
    // And the take as a clip plays the same frames.
    let clip = clean.to_clip("clean").unwrap();
    let again = Take::from_clip(&clean.skeleton, &clip, RATE).unwrap();
    assert_eq!(again.frame_count(), clean.frame_count());
}

#[test]
fn bad_parameters_name_the_parameter() {
    let take = take_of(&cmu());
    let err = |s: FilterStack, mode| match s.apply(&take, mode) {
        Err(e) => e.to_string(),
        Ok(_) => panic!("accepted"),
    };
    assert!(
        err(
            stack(vec![butterworth(6.0), butterworth(100.0)]),
            Mode::Offline
        )
        .starts_with("filters[1].cutoff_hz = 100")
    );
    let unknown = FilterSpec::Butterworth {
        cutoff_hz: 6.0,
        order: 2,
        joints: vec!["Tail".into()],
        chains: vec![],
    };
    assert!(err(stack(vec![unknown]), Mode::Offline).contains("no joint `Tail`"));
    let trim = FilterSpec::Trim {
        start_s: 0.0,
        end_s: 1.0,
    };
    assert!(matches!(
        stack(vec![trim]).apply(&take, Mode::Live),
        Err(MocapError::OfflineOnly { .. })
    ));
    let nan = FilterSpec::RootSmooth {
        cutoff_hz: f64::NAN,
    };
    assert!(err(stack(vec![nan]), Mode::Offline).contains("filters[0].cutoff_hz"));
    let wide = FilterSpec::Loop {
        start_s: 1.0,
        end_s: 2.0,
        blend_s: 0.9,
    };
    assert!(err(stack(vec![wide]), Mode::Offline).contains("filters[0].blend_s"));
    // A trim that would leave one frame, a second trim past the first one's end, too many feet.
    let last = take.duration() as f64;
    let one = FilterSpec::Trim {
        start_s: last,
        end_s: last + 1.0,
    };
    assert!(err(stack(vec![one]), Mode::Offline).contains("filters[0].start_s"));
    let first = FilterSpec::Trim {
        start_s: 0.0,
        end_s: 1.0,
    };
    let second = FilterSpec::Trim {
        start_s: 1.5,
        end_s: 2.0,
    };
    assert!(err(stack(vec![first, second]), Mode::Offline).contains("filters[1].start_s"));
    let feet: FilterSpec = serde_json::from_value(
        serde_json::json!({"kind": "foot_lock", "feet": vec!["LeftFoot"; 9]}),
    )
    .unwrap();
    assert!(err(stack(vec![feet]), Mode::Offline).contains("filters[0].feet (count)"));
    // As JSON: an unknown kind or field is refused by name.
    let json = |s: &str| {
        serde_json::from_str::<FilterStack>(s)
            .unwrap_err()
            .to_string()
    };
    assert!(json(r#"{"filters": [{"kind": "blur"}]}"#).contains("blur"));
    assert!(
        json(r#"{"filters": [{"kind": "butterworth", "cutoff_hz": 6, "cutof": 1}]}"#)
            .contains("cutof")
    );
}

#[test]
fn foot_lock_finds_the_plants_of_a_walk_and_holds_them_without_popping_the_knee() {
    for (file, unit) in [
        ("cmu_02_01_walk.bvh", 0.056444),
        ("accad_male2_B3_walk.bvh", 0.01),
    ] {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../assets")
            .join(file);
        let take = take_of(&import_file(&path, unit, &Limits::default()).unwrap());
        let lock: FilterSpec = serde_json::from_str(r#"{"kind": "foot_lock"}"#).unwrap();
        for mode in [Mode::Offline, Mode::Live] {
            let (_, reports) = stack(vec![lock.clone()]).apply(&take, mode).unwrap();
            let f = &reports[0].figures;
            eprintln!(
                "{file} {mode:?}: plants cover {:.1} % of frames; sliding {:.3} → {:.4} cm/s; knee peak {:.0} → {:.0} °/s",
                f[0].after * 100.0,
                f[1].before,
                f[1].after,
                f[2].before,
                f[2].after
            );
            // Offline detection sees whole plants; live holds a plant only once it has lasted
            // `min_plant_s`, so it covers less.
            if mode == Mode::Offline {
                assert!(f[0].after >= 0.3, "{file}: plants cover {}", f[0].after);
            }
            let bound = if mode == Mode::Offline { 0.1 } else { 0.5 };
            assert!(
                f[1].after <= bound,
                "{file} {mode:?}: {} cm/s sliding",
                f[1].after
            );
            assert!(f[1].after < f[1].before);
            assert!(
                f[2].after <= f[2].before * 1.0001,
                "{file} {mode:?}: the knee pops"
            );
        }
    }
}

#[test]
fn live_foot_lock_reads_no_later_frame() {
    let take = take_of(&cmu());
    let lock: FilterSpec = serde_json::from_str(r#"{"kind": "foot_lock"}"#).unwrap();
    let s = stack(vec![lock]);
    let (live, _) = s.apply(&take, Mode::Live).unwrap();
    let (offline, _) = s.apply(&take, Mode::Offline).unwrap();
    // From frame 150 (inside a stance of the right foot) on, the take stands still.
    let mut later = take.clone();
    let still = later.frames[150].clone();
    for p in &mut later.frames[150..] {
        p.clone_from(&still);
    }
    let (live2, _) = s.apply(&later, Mode::Live).unwrap();
    let (offline2, _) = s.apply(&later, Mode::Offline).unwrap();
    assert_eq!(
        live.frames[..150],
        live2.frames[..150],
        "live frames before 150 unchanged"
    );
    assert_ne!(
        offline.frames[..150],
        offline2.frames[..150],
        "offline plants see the whole take"
    );
}

/// The walk pushed one pose at a time through a [`LiveFilter`] gives, sample by sample, the
/// bits of the live stack over the whole take: the streamed filter reads no later sample and
/// is the same filter.
#[test]
fn a_live_filter_streams_the_live_stacks_bits() {
    use rigstream_mocap::{LiveFilter, LiveFilterSpec};
    let take = take_of(&cmu());
    let specs = [
        (
            LiveFilterSpec::Butterworth {
                cutoff_hz: 6.0,
                order: 2,
            },
            butterworth(6.0),
        ),
        (
            LiveFilterSpec::OneEuro {
                min_cutoff_hz: 1.0,
                beta: 0.3,
            },
            FilterSpec::OneEuro {
                min_cutoff_hz: 1.0,
                beta: 0.3,
                joints: vec![],
                chains: vec![],
            },
        ),
    ];
    for (live, spec) in specs {
        let (batch, _) = stack(vec![spec]).apply(&take, Mode::Live).unwrap();
        let mut f = LiveFilter::new(live, f64::from(RATE)).unwrap();
        let mut pose = take.skeleton.rest_pose().to_vec();
        for (i, frame) in take.frames.iter().enumerate() {
            let rotations: Vec<Quat> = frame.iter().map(|t| t.rotation).collect();
            f.push(&rotations, Some((0, frame[0].translation)), &mut pose)
                .unwrap();
            for (j, (got, want)) in pose.iter().zip(&batch.frames[i]).enumerate() {
                assert_eq!(got.rotation, want.rotation, "{live:?} frame {i} joint {j}");
            }
            assert_eq!(pose[0].translation, batch.frames[i][0].translation);
        }
    }
}

/// The ACCAD idle stands with its hands hanging nearly still: `hand_lock` finds those holds
/// and pins the wrists through the arms' two-bone IK without speeding up the elbows; on a
/// skeleton without hands it says to name them.
#[test]
fn hand_lock_holds_resting_hands_without_popping_the_elbow() {
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/accad_male2_A1_stand_idle.bvh");
    let take = take_of(&import_file(&path, 0.01, &Limits::default()).unwrap());
    let lock: FilterSpec = serde_json::from_str(r#"{"kind": "hand_lock"}"#).unwrap();
    for mode in [Mode::Offline, Mode::Live] {
        let (out, reports) = stack(vec![lock.clone()]).apply(&take, mode).unwrap();
        let f = &reports[0].figures;
        eprintln!(
            "ACCAD idle {mode:?}: holds cover {:.1} % of frames; wrist sliding {:.3} → {:.4} cm/s; elbow peak {:.0} → {:.0} °/s",
            f[0].after * 100.0,
            f[1].before,
            f[1].after,
            f[2].before,
            f[2].after
        );
        assert!(f[0].name.contains("hand held"), "{}", f[0].name);
        assert!(f[0].after > 0.1, "{mode:?}: holds cover {}", f[0].after);
        assert!(
            f[1].after < 0.1 && f[1].after < f[1].before,
            "{mode:?}: {}",
            f[1].after
        );
        assert!(
            f[2].after <= f[2].before * 1.0001,
            "{mode:?}: the elbow pops"
        );
        // The legs are not touched.
        let knee = take.joint("LeftLeg", "test").unwrap();
        for (a, b) in out.frames.iter().zip(&take.frames) {
            assert_eq!(a[knee].rotation, b[knee].rotation);
        }
    }
    let (swing, _) = swing(240);
    let e = stack(vec![lock])
        .validate(&swing, Mode::Offline)
        .unwrap_err();
    assert!(
        e.to_string().contains("list the wrist joints in `hands`"),
        "{e}"
    );
}
