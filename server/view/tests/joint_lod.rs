//! Joint levels of detail on real assets: the Fox (glTF, at the service's 0.01 scale) and a
//! CMU humanoid with fingers and toes (BVH, Daz rig). The kept sets shrink as the tiers'
//! bounds grow, stay closed under ancestors, and the rest fill of what they drop, measured
//! here by plain FK with the dropped joints at rest, is within each tier's bound.

use std::path::{Path, PathBuf};

use rigstream_anim::glam::{Affine3A, Vec3};
use rigstream_anim::{SamplingCursor, local_to_model, sample_clip};
use rigstream_assets::{Asset, Limits, import_file};
use rigstream_view::{FILL_SHARE, JointLod, JointLodBuilder, TIER_COUNT, TierTable, vertex_error};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn load(rel: &str, unit_scale: f32) -> Asset {
    import_file(&root().join(rel), unit_scale, &Limits::default()).unwrap()
}

/// The largest error, at 60 Hz over every clip, of the pose with every joint outside `kept`
/// at rest, against the exact pose.
fn rest_fill_error(asset: &Asset, scale: f32, kept: &[u16]) -> f32 {
    let s = &asset.skeleton;
    let n = s.joint_count();
    let root = Affine3A::from_scale(Vec3::splat(scale));
    let mut worst = 0f32;
    for clip in &asset.clips {
        let mut cursor = SamplingCursor::new(clip);
        let frames = (clip.duration() * 60.0).floor() as usize + 1;
        for f in 0..frames {
            let t = (f as f32 / 60.0).min(clip.duration());
            let mut pose = s.rest_pose().to_vec();
            let mut morph = vec![0.0; s.morph_weight_count()];
            sample_clip(clip, s, t, &mut cursor, &mut pose, &mut morph).unwrap();
            let mut filled = s.rest_pose().to_vec();
            for &j in kept {
                filled[usize::from(j)] = pose[usize::from(j)];
            }
            let (mut exact, mut shown) = (vec![Affine3A::IDENTITY; n], vec![Affine3A::IDENTITY; n]);
            local_to_model(s, &pose, &root, &mut exact).unwrap();
            local_to_model(s, &filled, &root, &mut shown).unwrap();
            for j in 0..n {
                worst = worst.max(vertex_error(&shown[j], &exact[j]));
            }
        }
    }
    worst
}

fn check(asset: &Asset, scale: f32) -> JointLod {
    let table = TierTable::standard();
    let lod = JointLodBuilder::new(&asset.skeleton, &asset.clips)
        .scale(scale)
        .build(&table)
        .unwrap();
    let n = asset.skeleton.joint_count();
    assert_eq!(lod.sets[0].joints.len(), n, "tier 0 keeps every joint");
    for t in 0..TIER_COUNT {
        let set = &lod.sets[t];
        // Closed under ancestors.
        for &j in &set.joints {
            if let Some(p) = asset.skeleton.parent(usize::from(j)) {
                assert!(
                    set.joints.contains(&(p as u16)),
                    "tier {t}: {j} without its parent"
                );
            }
        }
        // The rest fill, measured independently, within the bound.
        let fill = rest_fill_error(asset, scale, &set.joints);
        assert!(
            (fill - set.fill_error_m).abs() <= 1e-4 + set.fill_error_m * 1e-3,
            "tier {t}: measured {fill}, built {}",
            set.fill_error_m
        );
        assert!(
            fill <= set.bound_m,
            "tier {t}: fill {fill} over {}",
            set.bound_m
        );
        if t > 0 {
            assert!(fill <= set.bound_m * FILL_SHARE + 1e-5, "tier {t}");
            assert!(
                set.display_error_m + 0.001 <= set.bound_m + 1e-5,
                "tier {t}"
            );
            let finer = &lod.sets[t - 1];
            assert!(set.bound_m > finer.bound_m, "bounds grow with the tier");
            assert!(
                set.joints.iter().all(|j| finer.joints.contains(j)),
                "tier {t} keeps only joints tier {} keeps",
                t - 1
            );
            assert!(set.rate_divisor >= finer.rate_divisor);
        }
        eprintln!(
            "{} tier {t}: bound {:.4} m, {} of {n} joints, fill {:.4} m, divisor {}, shown {:.4} m",
            asset.name,
            set.bound_m,
            set.joints.len(),
            fill,
            set.rate_divisor,
            set.display_error_m
        );
    }
    assert!(
        lod.sets[TIER_COUNT - 1].joints.len() < n,
        "the coarsest tier drops something"
    );
    lod
}

#[test]
fn the_fox_drops_more_joints_as_the_bound_grows_within_each_bound() {
    let fox = load("assets/Fox.glb", 1.0);
    let lod = check(&fox, 0.01);
    assert!(lod.radius_m > 0.3 && lod.radius_m < 3.0, "{}", lod.radius_m);
}

#[test]
fn a_humanoid_drops_fingers_and_toes_first() {
    let human = load("tests/assets/bvh/cmu_10_01_soccer_kick_daz.bvh", 0.01);
    let lod = check(&human, 1.0);
    assert!(lod.radius_m > 0.5 && lod.radius_m < 2.0, "{}", lod.radius_m);
    let names = human.skeleton.names();
    let kept = |t: usize, name: &str| {
        let j = human.skeleton.find(name).unwrap();
        lod.sets[t].joints.contains(&(j as u16))
    };
    // Tier 1 drops the fingers, the eyes and the toe tips; keeps the limbs and the head.
    for n in names {
        let finger = ["Thumb", "Index", "Mid", "Ring", "Pinky"]
            .iter()
            .any(|f| n.contains(f));
        if finger || n.contains("Eye") || n.ends_with("Foot_EndSite") {
            assert!(!kept(1, n), "tier 1 keeps {n}");
        }
    }
    for t in 0..TIER_COUNT {
        for n in [
            "hip", "abdomen", "chest", "lThigh", "rThigh", "lShin", "rShin",
        ] {
            assert!(kept(t, n), "tier {t} drops {n}");
        }
    }
    for n in [
        "head", "lForeArm", "rForeArm", "lHand", "rHand", "lFoot", "rFoot",
    ] {
        assert!(kept(1, n), "tier 1 drops {n}");
    }
}

#[test]
fn an_asset_may_name_its_own_sets() {
    let fox = load("assets/Fox.glb", 1.0);
    let table = TierTable::standard();
    let root_name = fox.skeleton.names()[fox.skeleton.parent(1).unwrap_or(0)].clone();
    let lod = JointLodBuilder::new(&fox.skeleton, &fox.clips)
        .scale(0.01)
        .lod_set(rigstream_view::Tier::COARSEST, vec![root_name])
        .build(&table)
        .unwrap();
    let set = &lod.sets[TIER_COUNT - 1];
    assert!(set.joints.len() <= 2);
    let fill = rest_fill_error(&fox, 0.01, &set.joints);
    assert!((fill - set.fill_error_m).abs() <= 1e-4 + fill * 1e-3);
}
