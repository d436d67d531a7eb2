//! GPU compute skinning and morphing read back and compared with the CPU reference of
//! `rigstream-anim`: LBS and DQS with 4 and 8 influences, and morph targets, within 1e-5.

mod common;

use rigstream_anim::glam::{Affine3A, Quat, Vec3};
use rigstream_anim::{
    DualQuat, Influences, MeshPrimitive, MorphTarget, Skin, apply_morph_targets, dual_quat_palette,
    local_to_model, skin_dual_quat, skin_linear, skinning_palette,
};
use rigstream_assets::Asset;
use rigstream_render::{ComputeSkinner, Skinning};

use common::{asset, gpu};

/// Positions within 1e-5 (scene units, metres for these assets); unit normals within 1e-5.
const TOL: f32 = 1e-5;

fn worst(a: &[Vec3], b: &[Vec3]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (*x - *y).abs().max_element())
        .fold(0.0, f32::max)
}

fn posed(a: &Asset, t: f32) -> Vec<Affine3A> {
    let sk = &a.skeleton;
    let mut local = sk.rest_pose().to_vec();
    let mut morph = sk.default_morph_weights();
    if let Some(c) = a.clips.first() {
        let mut cursor = rigstream_anim::SamplingCursor::new(c);
        rigstream_anim::sample_clip(c, sk, t, &mut cursor, &mut local, &mut morph).unwrap();
    }
    let mut world = vec![Affine3A::IDENTITY; sk.joint_count()];
    local_to_model(sk, &local, &Affine3A::IDENTITY, &mut world).unwrap();
    world
}

fn check_mesh(
    skinner: &ComputeSkinner,
    prim: &MeshPrimitive,
    skin: &Skin,
    world: &[Affine3A],
    what: &str,
) {
    let n = prim.vertex_count();
    let inf = prim.influences.as_ref().unwrap();
    let normals = prim.normals.clone().unwrap_or_else(|| vec![Vec3::ZERO; n]);
    let mut pal = vec![Affine3A::IDENTITY; skin.joints.len()];
    skinning_palette(skin, world, &mut pal).unwrap();
    let mut dq = vec![DualQuat::IDENTITY; skin.joints.len()];
    dual_quat_palette(skin, world, &mut dq).unwrap();
    let job = skinner.prepare(prim, None).unwrap();
    for method in [Skinning::Linear, Skinning::DualQuaternion] {
        let (mut p, mut nn) = (vec![Vec3::ZERO; n], vec![Vec3::ZERO; n]);
        match method {
            Skinning::Linear => {
                skin_linear(inf, &pal, &prim.positions, &normals, &mut p, &mut nn).unwrap()
            }
            Skinning::DualQuaternion => {
                skin_dual_quat(inf, &dq, &prim.positions, &normals, &mut p, &mut nn).unwrap()
            }
        }
        skinner.dispatch(&job, method, &pal, &dq).unwrap();
        let gpu = skinner.read(&job).unwrap();
        let (ep, en) = (worst(&gpu.positions, &p), worst(&gpu.normals, &nn));
        eprintln!(
            "{what} {method:?}: {n} vertices, worst position {ep:.2e}, worst normal {en:.2e}"
        );
        assert!(
            ep <= TOL,
            "{what} {method:?}: GPU positions differ from the CPU by {ep:e}"
        );
        assert!(
            en <= TOL,
            "{what} {method:?}: GPU normals differ from the CPU by {en:e}"
        );
        // The check can fail: a palette off by 1 mm moves the result past the tolerance.
        let mut moved = pal.clone();
        moved[0].translation.x += 1e-3;
        if inf
            .joints()
            .iter()
            .zip(inf.weights())
            .any(|(j, w)| *j == 0 && *w > 0.1)
            && method == Skinning::Linear
        {
            skinner.dispatch(&job, method, &moved, &dq).unwrap();
            assert!(worst(&skinner.read(&job).unwrap().positions, &p) > TOL);
        }
    }
}

#[test]
fn compute_skinning_matches_the_cpu_on_real_characters() {
    let skinner = ComputeSkinner::new(gpu()).unwrap();
    for (file, t) in [
        ("gltf/CesiumMan.glb", 0.7),
        ("gltf/RiggedFigure.glb", 0.4),
        ("gltf/RiggedSimple.glb", 1.0),
    ] {
        let a = asset(file);
        let world = posed(&a, t);
        let mut checked = 0;
        for m in &a.meshes {
            if let Some(s) = m.skin {
                check_mesh(&skinner, &m.primitive, &a.skins[s], &world, file);
                checked += 1;
            }
        }
        assert!(checked > 0, "{file} has no skinned mesh");
    }
}

#[test]
fn compute_skinning_with_eight_influences_matches_the_cpu() {
    // A synthetic strip bound to 8 joints with weights that do not sum to 1 (renormalised
    // at import, as glTF files in the wild need).
    let n = 500;
    let joints = 8;
    let positions: Vec<Vec3> = (0..n)
        .map(|i| Vec3::new(i as f32 * 0.01, (i % 7) as f32 * 0.02, 0.1))
        .collect();
    let normals: Vec<Vec3> = (0..n)
        .map(|i| Vec3::new(0.0, (i as f32).sin(), (i as f32).cos()).normalize())
        .collect();
    let mut js = Vec::new();
    let mut ws = Vec::new();
    for v in 0..n {
        for k in 0..8 {
            js.push(((v + k) % joints) as u16);
            ws.push(((v * 3 + k * 5) % 11) as f32 * 0.07 + 0.01);
        }
    }
    let inf = Influences::new(8, js, ws, n, joints).unwrap();
    let prim = MeshPrimitive {
        positions,
        normals: Some(normals),
        influences: Some(inf),
        ..Default::default()
    };
    let skin = Skin {
        name: None,
        joints: (0..joints as u16).collect(),
        inverse_bind: vec![rigstream_anim::glam::Mat4::IDENTITY; joints],
    };
    let world: Vec<Affine3A> = (0..joints)
        .map(|j| {
            Affine3A::from_rotation_translation(
                Quat::from_euler(
                    rigstream_anim::glam::EulerRot::XYZ,
                    j as f32 * 0.3,
                    j as f32 * -0.2,
                    0.5,
                ),
                Vec3::new(j as f32 * 0.1, 0.2, -0.3),
            )
        })
        .collect();
    check_mesh(
        &ComputeSkinner::new(gpu()).unwrap(),
        &prim,
        &skin,
        &world,
        "8 influences",
    );
}

#[test]
fn compute_morphing_matches_the_cpu_with_only_active_targets() {
    let skinner = ComputeSkinner::new(gpu()).unwrap();
    let a = asset("gltf/AnimatedMorphCube.glb");
    let prim = &a.meshes[0].primitive;
    let k = prim.morph_targets.len();
    assert!(k >= 2);
    for weights in [
        vec![0.0; k],
        vec![1.0; k],
        (0..k)
            .map(|i| if i == 0 { 0.6 } else { 0.0 })
            .collect::<Vec<_>>(),
    ] {
        let n = prim.vertex_count();
        let (mut p, mut nn, mut tt) = (
            vec![Vec3::ZERO; n],
            vec![Vec3::ZERO; n],
            vec![Default::default(); if prim.tangents.is_some() { n } else { 0 }],
        );
        apply_morph_targets(prim, &weights, &mut p, &mut nn, &mut tt).unwrap();
        let nn: Vec<Vec3> = nn.iter().map(|v| v.normalize_or_zero()).collect();
        let g = skinner.morph(prim, &weights).unwrap();
        let (ep, en) = (worst(&g.positions, &p), worst(&g.normals, &nn));
        eprintln!("morph {weights:?}: worst position {ep:.2e}, normal {en:.2e}");
        assert!(ep <= TOL && en <= TOL, "morph {weights:?}: {ep:e} / {en:e}");
    }
    // Many targets: 64 synthetic targets, 3 of them on.
    let n = 300;
    let mut m = MeshPrimitive {
        positions: (0..n).map(|i| Vec3::splat(i as f32 * 0.001)).collect(),
        normals: Some(vec![Vec3::Y; n]),
        ..Default::default()
    };
    for t in 0..64 {
        m.morph_targets.push(MorphTarget {
            positions: Some(
                (0..n)
                    .map(|i| Vec3::new(t as f32 * 0.01, i as f32 * 1e-4, -0.02))
                    .collect(),
            ),
            ..Default::default()
        });
    }
    let mut w = vec![0.0; 64];
    (w[3], w[40], w[63]) = (0.25, -0.5, 1.0);
    let (mut p, mut nn) = (vec![Vec3::ZERO; n], vec![Vec3::ZERO; n]);
    apply_morph_targets(&m, &w, &mut p, &mut nn, &mut []).unwrap();
    let g = skinner.morph(&m, &w).unwrap();
    assert!(worst(&g.positions, &p) <= TOL);
    assert!(
        skinner.morph(&m, &w[..10]).is_err(),
        "a weight count other than the target count is refused"
    );
}
