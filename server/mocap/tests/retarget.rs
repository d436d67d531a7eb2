//! Retargeting the shared BVH takes (CMU Motionbuilder, 3ds Max and Daz flavours, ACCAD)
//! onto the glTF sample humanoids CesiumMan and RiggedFigure and onto a synthetic Mixamo rig
//! in an A-pose; a skeleton that cannot be mapped; the round trip of retarget, filter and
//! BVH export.

use std::collections::BTreeMap;
use std::path::Path;

use rigstream_anim::glam::{Quat, Vec3};
use rigstream_anim::{NO_PARENT, Skeleton, Transform};
use rigstream_assets::{Asset, Limits, import_file};
use rigstream_mocap::{BoneMap, MocapError, Take, retarget};

fn asset(rel: &str, unit: f32) -> Asset {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    import_file(&root.join(rel), unit, &Limits::default()).unwrap_or_else(|e| panic!("{rel}: {e}"))
}

const TAKES: [(&str, f32); 5] = [
    ("assets/cmu_02_01_walk.bvh", 0.056444),
    (
        "tests/assets/bvh/cmu_131_01_start_walk_stop_max.bvh",
        0.056444,
    ),
    ("tests/assets/bvh/cmu_10_01_soccer_kick_daz.bvh", 0.056444),
    ("assets/accad_male2_B3_walk.bvh", 0.01),
    ("assets/accad_male2_C3_run.bvh", 0.01),
];

fn take(rel: &str, unit: f32) -> Take {
    let a = asset(rel, unit);
    let mut t = Take::from_clip(&a.skeleton, &a.clips[0], 60.0).unwrap();
    t.frames.truncate(240);
    t
}

#[test]
fn every_take_maps_onto_both_sample_humanoids_with_bone_directions_within_5_degrees() {
    let none = BTreeMap::new();
    for target in ["assets/CesiumMan.glb", "assets/RiggedFigure.glb"] {
        let tgt = asset(target, 1.0).skeleton;
        for (rel, unit) in TAKES {
            let src = take(rel, unit);
            let (out, f) = retarget(&src, &tgt, &none, &none)
                .unwrap_or_else(|e| panic!("{rel} → {target}: {e}"));
            eprintln!(
                "{rel} → {target}: {} bones, direction error max {:.3}°, legs ×{:.3}",
                f.bones, f.direction_max_deg, f.scale
            );
            assert_eq!(out.frame_count(), src.frame_count());
            assert!(f.bones >= 15, "{} bones mapped", f.bones);
            assert!(
                f.direction_max_deg <= 5.0,
                "{rel} → {target}: {}°",
                f.direction_max_deg
            );
        }
    }
}

/// A Mixamo-named rig (`mixamorig:` names) in an A-pose: arms 45° down from the T-pose.
fn mixamo_a_pose() -> Skeleton {
    let mut names = Vec::new();
    let mut parents = Vec::new();
    let mut rest = Vec::new();
    let mut add = |name: &str, parent: u16, t: [f32; 3], r: Quat| {
        names.push(format!("mixamorig:{name}"));
        parents.push(parent);
        rest.push(Transform {
            translation: Vec3::from(t),
            rotation: r,
            scale: Vec3::ONE,
        });
        (names.len() - 1) as u16
    };
    let id = Quat::IDENTITY;
    let hips = add("Hips", NO_PARENT, [0.0, 1.0, 0.0], id);
    let spine = add("Spine", hips, [0.0, 0.1, 0.0], id);
    let spine1 = add("Spine1", spine, [0.0, 0.12, 0.0], id);
    let spine2 = add("Spine2", spine1, [0.0, 0.12, 0.0], id);
    let neck = add("Neck", spine2, [0.0, 0.15, 0.0], id);
    add("Head", neck, [0.0, 0.1, 0.0], id);
    for (side, x) in [("Left", 1.0f32), ("Right", -1.0)] {
        let down = Quat::from_rotation_z(-x * std::f32::consts::FRAC_PI_4);
        let sh = add(&format!("{side}Shoulder"), spine2, [x * 0.05, 0.1, 0.0], id);
        let arm = add(&format!("{side}Arm"), sh, [x * 0.1, 0.0, 0.0], down);
        let fore = add(&format!("{side}ForeArm"), arm, [x * 0.28, 0.0, 0.0], id);
        add(&format!("{side}Hand"), fore, [x * 0.25, 0.0, 0.0], id);
        let up = add(&format!("{side}UpLeg"), hips, [x * 0.09, -0.05, 0.0], id);
        let leg = add(&format!("{side}Leg"), up, [0.0, -0.42, 0.0], id);
        let foot = add(&format!("{side}Foot"), leg, [0.0, -0.42, 0.0], id);
        add(&format!("{side}ToeBase"), foot, [0.0, -0.05, 0.12], id);
    }
    Skeleton::new(names, parents, rest).unwrap()
}

#[test]
fn a_mixamo_rig_in_an_a_pose_is_driven_by_a_t_pose_take() {
    let rig = mixamo_a_pose();
    let map = BoneMap::new(&rig, &BTreeMap::new()).unwrap();
    assert_eq!(map.get("LeftUpperArm"), rig.find("mixamorig:LeftArm"));
    assert_eq!(map.get("Chest"), rig.find("mixamorig:Spine2"));
    assert_eq!(map.get("LeftShoulder"), rig.find("mixamorig:LeftShoulder"));
    let src = take("assets/cmu_02_01_walk.bvh", 0.056444);
    let (_, f) = retarget(&src, &rig, &BTreeMap::new(), &BTreeMap::new()).unwrap();
    eprintln!(
        "CMU walk → Mixamo A-pose rig: {} bones, direction error max {:.3}°",
        f.bones, f.direction_max_deg
    );
    assert!(f.direction_max_deg <= 5.0);
}

#[test]
fn a_skeleton_without_feet_is_refused_with_the_bones_it_lacks_and_an_override_maps_it() {
    let rig = mixamo_a_pose();
    let renamed: Vec<String> = rig
        .names()
        .iter()
        .map(|n| n.replace("Foot", "Paw"))
        .collect();
    let pawed = Skeleton::new(renamed, rig.parents().to_vec(), rig.rest_pose().to_vec()).unwrap();
    let err = BoneMap::new(&pawed, &BTreeMap::new()).unwrap_err();
    let text = err.to_string();
    assert!(
        matches!(&err, MocapError::Unmappable { missing, .. } if missing.contains(&"LeftFoot".to_string()) && missing.contains(&"RightLowerLeg".to_string())),
        "{text}"
    );
    assert!(
        text.contains("bone map"),
        "the hint names the override: {text}"
    );
    let overrides: BTreeMap<String, String> = [
        ("LeftFoot", "mixamorig:LeftPaw"),
        ("RightFoot", "mixamorig:RightPaw"),
    ]
    .into_iter()
    .map(|(a, b)| (a.to_string(), b.to_string()))
    .collect();
    let map = BoneMap::new(&pawed, &overrides).unwrap();
    assert_eq!(map.get("LeftLowerLeg"), pawed.find("mixamorig:LeftLeg"));
    // Two humanoid bones on one joint would leave one of them undriven: refused.
    let twice: BTreeMap<String, String> =
        [("Neck".to_string(), "mixamorig:Head".to_string())].into();
    let text = BoneMap::new(&rig, &twice).unwrap_err().to_string();
    assert!(
        text.contains("`Head` and `Neck`") || text.contains("`Neck` and `Head`"),
        "{text}"
    );
    let bad: BTreeMap<String, String> = [("LeftFoot".to_string(), "nothing".to_string())].into();
    assert!(
        BoneMap::new(&pawed, &bad)
            .unwrap_err()
            .to_string()
            .contains("nothing")
    );
}

#[test]
fn retarget_filter_export_and_reimport_give_the_same_poses() {
    use rigstream_assets::{BvhExport, export_bvh, import_bvh};
    use rigstream_mocap::{FilterSpec, FilterStack, Mode};
    let man = asset("assets/CesiumMan.glb", 1.0);
    let src = take("assets/accad_male2_B3_walk.bvh", 0.01);
    let none = BTreeMap::new();
    let (on_man, _) = retarget(&src, &man.skeleton, &none, &none).unwrap();
    let stack = FilterStack {
        filters: vec![
            FilterSpec::Butterworth {
                cutoff_hz: 8.0,
                order: 2,
                joints: vec![],
                chains: vec![],
            },
            serde_json::from_str(
                r#"{"kind": "foot_lock", "feet": ["leg_joint_L_3", "leg_joint_R_3"]}"#,
            )
            .unwrap(),
        ],
        report_cutoff_hz: None,
    };
    let (clean, reports) = stack.apply(&on_man, Mode::Offline).unwrap();
    let lock = &reports[1].figures;
    eprintln!(
        "ACCAD walk on CesiumMan: plants {:.1} %, sliding {:.3} → {:.4} cm/s, knee {:.0} → {:.0} °/s",
        lock[0].after * 100.0,
        lock[1].before,
        lock[1].after,
        lock[2].before,
        lock[2].after
    );
    let text = export_bvh(&BvhExport {
        skeleton: &clean.skeleton,
        end_site: &man.end_site,
        frames: &clean.frames,
        frame_time: 1.0 / 60.0,
        unit_scale: 1.0,
    })
    .unwrap();
    let back = import_bvh("man.bvh", text.as_bytes(), 1.0, &Limits::default()).unwrap();
    let again = Take::from_clip(&back.skeleton, &back.clips[0], 60.0).unwrap();
    assert_eq!(again.frame_count(), clean.frame_count());
    let world = |sk: &Skeleton, p: &[Transform]| {
        let mut m = vec![rigstream_anim::glam::Affine3A::IDENTITY; sk.joint_count()];
        rigstream_anim::local_to_model(sk, p, &rigstream_anim::glam::Affine3A::IDENTITY, &mut m)
            .unwrap();
        m.iter()
            .map(|a| Vec3::from(a.translation))
            .collect::<Vec<_>>()
    };
    let rest = world(&man.skeleton, man.skeleton.rest_pose());
    let height = rest.iter().map(|p| p.y).fold(f32::MIN, f32::max)
        - rest.iter().map(|p| p.y).fold(f32::MAX, f32::min);
    let mut worst = 0.0f32;
    for (a, b) in clean.frames.iter().zip(&again.frames) {
        let (x, y) = (world(&clean.skeleton, a), world(&back.skeleton, b));
        for (j, p) in x.iter().enumerate() {
            let k = back.skeleton.find(&clean.skeleton.names()[j]).unwrap();
            worst = worst.max(p.distance(y[k]));
        }
    }
    eprintln!(
        "retarget → filter → BVH → re-import: worst joint {worst:.2e} m of a {height:.3} m skeleton"
    );
    assert!(worst <= 1e-4 * height, "{worst} m");
}
