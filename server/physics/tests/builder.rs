//! The builder on real rigs: which bodies, how big, how heavy.

mod common;

use rigstream_physics::{JointLimits, Role};

#[test]
fn humanoid_rigs_get_the_expected_bodies() {
    for (file, scale) in common::RIGS {
        let (asset, def) = common::rig(file, scale);
        let names: Vec<String> = def
            .bodies
            .iter()
            .map(|b| {
                format!(
                    "{}:{:?}{}",
                    b.name,
                    b.role,
                    if b.from_mesh { "*" } else { "" }
                )
            })
            .collect();
        eprintln!(
            "{file}: size {:.2} humanoid {} bodies {}: {}",
            def.size,
            def.humanoid,
            def.bodies.len(),
            names.join(" ")
        );
        for b in &def.bodies {
            eprintln!(
                "   {:<28} r {:.3} hh {:.3} mass {:6.2} {:?}",
                b.name, b.radius, b.half_height, b.mass, b.limits
            );
        }
        let total: f32 = def.bodies.iter().map(|b| b.mass).sum();
        assert!(total > 0.0 && total.is_finite());
        assert!(
            def.humanoid,
            "{file}: the humanoid profile should recognise it"
        );
        // One pelvis, one chest, one head, two of every limb part.
        let count = |r: Role| def.bodies.iter().filter(|b| b.role == r).count();
        assert_eq!(count(Role::Pelvis), 1, "{file}");
        assert_eq!(count(Role::Head), 1, "{file}");
        for r in [Role::UpperArm, Role::Forearm, Role::Thigh, Role::Shin] {
            assert_eq!(count(r), 2, "{file}: {r:?}");
        }
        // Knees and elbows are hinges; every non-root body has a joint.
        for b in &def.bodies[1..] {
            assert!(!matches!(b.limits, JointLimits::Free), "{file}: {}", b.name);
            if matches!(b.role, Role::Shin | Role::Forearm) {
                assert!(matches!(b.limits, JointLimits::Revolute { .. }));
            }
        }
        // Every skeleton joint at or below the pelvis belongs to a body.
        let pelvis = def.bodies[0].lead as usize;
        for j in 0..asset.skeleton.joint_count() {
            if asset.skeleton.is_in_subtree(j, pelvis) {
                assert!(def.body_of_joint[j].is_some(), "{file}: joint {j}");
            }
        }
    }
}

#[test]
fn small_bones_merge_into_their_parents() {
    let (asset, def) = common::rig("bvh/cmu_02_01_walk.bvh", 0.0564);
    let body = |name: &str| {
        let j = asset.skeleton.find(name).unwrap();
        def.bodies[def.body_of_joint[j].unwrap() as usize]
            .name
            .clone()
    };
    assert_eq!(body("LeftHandIndex1"), "LeftHand");
    assert_eq!(body("LThumb"), "LeftHand");
    assert_eq!(body("LeftToeBase"), "LeftFoot");
    assert_eq!(
        body("LHipJoint"),
        "Hips",
        "the hip bone at the branching joins the pelvis"
    );
    assert_eq!(
        body("LeftShoulder"),
        body("Spine1"),
        "the clavicle joins the chest"
    );
    assert_eq!(body("Head"), body("Neck"));
}

#[test]
fn overrides_merge_split_and_limit() {
    let asset = rigstream_assets::import_file(
        &common::assets().join("bvh/accad_male2_B3_walk.bvh"),
        0.01,
        &Default::default(),
    )
    .unwrap();
    let input = rigstream_physics::RigInput {
        candidates: asset.body_candidates(),
        points: vec![],
        motion: vec![],
    };
    let plain = rigstream_physics::RagdollDef::build(
        &asset.skeleton,
        &asset.neutral_pose(),
        &input,
        &Default::default(),
    )
    .unwrap();
    let o: rigstream_physics::Overrides = toml_like();
    let def =
        rigstream_physics::RagdollDef::build(&asset.skeleton, &asset.neutral_pose(), &input, &o)
            .unwrap();
    assert_eq!(def.bodies.len(), plain.bodies.len() - 2 + 2);
    assert!(
        def.bodies
            .iter()
            .all(|b| b.name != "LeftHand" && b.name != "RightHand")
    );
    assert!(def.bodies.iter().any(|b| b.name == "LeftToeBase"));
    let knee = def.bodies.iter().find(|b| b.name == "LeftLeg").unwrap();
    assert_eq!(
        knee.limits,
        JointLimits::Revolute {
            limits_deg: [0.0, 120.0]
        }
    );
    let total: f32 = def.bodies.iter().map(|b| b.mass).sum();
    assert!((total - 80.0).abs() < 0.01);
    let bad = rigstream_physics::Overrides {
        merge: vec!["NoSuchJoint".into()],
        ..Default::default()
    };
    let e =
        rigstream_physics::RagdollDef::build(&asset.skeleton, &asset.neutral_pose(), &input, &bad)
            .unwrap_err();
    assert!(e.to_string().contains("NoSuchJoint"), "{e}");
}

fn toml_like() -> rigstream_physics::Overrides {
    serde_json::from_str(
        r#"{"mass_kg": 80, "merge": ["LeftHand", "RightHand"], "split": ["LeftToeBase", "RightToeBase"],
            "joints": {"LeftLeg": {"kind": "revolute", "limits_deg": [0, 120]}}}"#,
    )
    .unwrap()
}
