//! Shared helpers: real assets from `tests/assets`, poses in world space.
#![allow(dead_code)]

use std::path::PathBuf;

use rigstream_anim::glam::{Affine3A, Vec3};
use rigstream_anim::{Skeleton, Transform, local_to_model};
use rigstream_assets::{Asset, Limits, import_file};
use rigstream_physics::{Overrides, RagdollDef, RigInput};

/// The repository's test assets.
pub fn assets() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/assets")
}

/// An asset and its ragdoll.
pub fn rig(file: &str, unit_scale: f32) -> (Asset, RagdollDef) {
    rig_with(file, unit_scale, &Overrides::default())
}

/// An asset and its ragdoll with overrides.
pub fn rig_with(file: &str, unit_scale: f32, overrides: &Overrides) -> (Asset, RagdollDef) {
    let asset = import_file(&assets().join(file), unit_scale, &Limits::default()).unwrap();
    let def = build(&asset, overrides);
    (asset, def)
}

/// The ragdoll of an asset, its limits fitted to the asset's clips.
pub fn build(asset: &Asset, overrides: &Overrides) -> RagdollDef {
    let input = RigInput {
        candidates: asset.body_candidates(),
        points: asset.rest_vertices(),
        motion: motion(asset),
    };
    RagdollDef::build(&asset.skeleton, &asset.neutral_pose(), &input, overrides).unwrap()
}

/// Poses sampled over the asset's clips.
pub fn motion(asset: &Asset) -> Vec<Vec<Transform>> {
    RigInput::sample_motion(&asset.skeleton, &asset.clips, 30)
}

/// World transforms of every joint.
pub fn world_joints(sk: &Skeleton, pose: &[Transform], world: &Transform) -> Vec<Affine3A> {
    let mut out = vec![Affine3A::IDENTITY; sk.joint_count()];
    local_to_model(sk, pose, &world.to_affine(), &mut out).unwrap();
    out
}

/// A world transform that puts the rig's lowest body joint `height` above y = 0.
pub fn lifted(sk: &Skeleton, pose: &[Transform], def: &RagdollDef, height: f32) -> Transform {
    let m = world_joints(sk, pose, &Transform::IDENTITY);
    let low = def
        .bodies
        .iter()
        .map(|b| m[b.lead as usize].translation.y)
        .fold(f32::INFINITY, f32::min);
    Transform {
        translation: Vec3::new(0.0, height - low, 0.0),
        ..Transform::IDENTITY
    }
}

/// The rigs every test runs on: BVH mocap (CMU Motionbuilder and 3dsMax flavours, ACCAD) and
/// skinned glTF characters.
pub const RIGS: [(&str, f32); 6] = [
    ("bvh/accad_male2_B3_walk.bvh", 0.01),
    ("bvh/cmu_02_01_walk.bvh", 0.0564),
    ("bvh/cmu_131_01_start_walk_stop_max.bvh", 0.0564),
    ("gltf/CesiumMan.glb", 1.0),
    ("gltf/RiggedFigure.glb", 1.0),
    ("gltf/Fox.glb", 1.0),
];
