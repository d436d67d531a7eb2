//! Renders of the shared glTF characters on the real GPU (lavapipe in CI): LBS, DQS, lit and
//! toon shading against golden images, many characters per frame, morph targets, and bad
//! requests answered with typed errors.

mod common;

use rigstream_anim::glam::{Affine3A, Vec3};
use rigstream_render::{
    Camera, Frame, Instance, RenderError, Renderer, Shading, Skinning, pose_instance,
};

use common::{asset, check_golden, covered, gpu};

const BG: [f32; 4] = [0.18, 0.2, 0.24, 1.0];

fn srgb(bg: [f32; 4]) -> [u8; 3] {
    let f = |c: f32| {
        let s = if c <= 0.0031308 {
            c * 12.92
        } else {
            1.055 * c.powf(1.0 / 2.4) - 0.055
        };
        (s * 255.0).round() as u8
    };
    [f(bg[0]), f(bg[1]), f(bg[2])]
}

fn one(file: &str, clip: Option<usize>, t: f32) -> (Renderer, Vec<Instance>) {
    let a = asset(file);
    let mut r = Renderer::new(gpu()).unwrap();
    let h = r.upload(&a).unwrap();
    let inst = pose_instance(&a, h, clip, t, Affine3A::IDENTITY).unwrap();
    (r, vec![inst])
}

fn framed(r: &Renderer, instances: &[Instance]) -> Camera {
    let (c, radius) = r.bounds(instances).unwrap();
    Camera::framing(c, radius)
}

#[test]
fn cesium_man_lit_lbs_matches_its_golden() {
    let (r, inst) = one("gltf/CesiumMan.glb", Some(0), 0.5);
    let frame = Frame::new(256, 256, framed(&r, &inst), &inst);
    let img = r.render(&frame).unwrap();
    assert!(
        covered(&img, srgb(BG)) > 2000,
        "CesiumMan covers too few pixels"
    );
    check_golden("cesium_man_lit_lbs", &img);
}

#[test]
fn rigged_figure_dqs_differs_from_lbs_and_matches_its_golden() {
    let (r, inst) = one("gltf/RiggedFigure.glb", Some(0), 0.6);
    let mut frame = Frame::new(256, 256, framed(&r, &inst), &inst);
    let lbs = r.render(&frame).unwrap();
    frame.skinning = Skinning::DualQuaternion;
    let dqs = r.render(&frame).unwrap();
    let d = rigstream_render::diff(&lbs, &dqs).unwrap();
    assert!(d.mean > 0.0, "DQS must move some pixels against LBS");
    check_golden("rigged_figure_lit_dqs", &dqs);
}

#[test]
fn fox_toon_with_outlines_matches_its_golden() {
    let (r, inst) = one("gltf/Fox.glb", Some(1), 0.3);
    let mut frame = Frame::new(256, 256, framed(&r, &inst), &inst);
    frame.shading = Shading::Toon;
    frame.outline = false;
    let plain = r.render(&frame).unwrap();
    frame.outline = true;
    let outlined = r.render(&frame).unwrap();
    assert!(
        covered(&outlined, srgb(BG)) > covered(&plain, srgb(BG)),
        "outlines must widen the silhouette"
    );
    check_golden("fox_toon_outline", &outlined);
}

#[test]
fn morph_weights_change_the_morph_cube() {
    let a = asset("gltf/AnimatedMorphCube.glb");
    let mut r = Renderer::new(gpu()).unwrap();
    let h = r.upload(&a).unwrap();
    let mut inst = pose_instance(&a, h, None, 0.0, Affine3A::IDENTITY).unwrap();
    assert!(!inst.morph_weights.is_empty());
    inst.morph_weights.fill(0.0);
    let camera = framed(&r, std::slice::from_ref(&inst));
    let rest = r
        .render(&Frame::new(128, 128, camera, std::slice::from_ref(&inst)))
        .unwrap();
    inst.morph_weights.fill(1.0);
    let morphed = r
        .render(&Frame::new(128, 128, camera, std::slice::from_ref(&inst)))
        .unwrap();
    let d = rigstream_render::diff(&rest, &morphed).unwrap();
    assert!(
        d.mean > 1.0,
        "full morph weights must change the image (mean {})",
        d.mean
    );
    check_golden("morph_cube_full", &morphed);
}

#[test]
fn a_hundred_characters_in_one_frame() {
    let a = asset("gltf/CesiumMan.glb");
    let mut r = Renderer::new(gpu()).unwrap();
    let h = r.upload(&a).unwrap();
    let mut many = Vec::new();
    for i in 0..100 {
        let place =
            Affine3A::from_translation(Vec3::new((i % 10) as f32 - 4.5, 0.0, -((i / 10) as f32)));
        many.push(pose_instance(&a, h, Some(0), i as f32 * 0.02, place).unwrap());
    }
    let camera = Camera {
        position: Vec3::new(0.0, 6.0, 8.0),
        target: Vec3::new(0.0, 0.0, -4.5),
        fov_y_deg: 50.0,
    };
    let img = r.render(&Frame::new(256, 256, camera, &many)).unwrap();
    let ten = r
        .render(&Frame::new(256, 256, camera, &many[..10]))
        .unwrap();
    assert!(
        covered(&img, srgb(BG)) > covered(&ten, srgb(BG)) * 2,
        "100 characters must cover more than the first row"
    );
    check_golden("cesium_man_crowd_100", &img);
}

#[test]
fn bad_requests_are_typed_errors() {
    let (r, inst) = one("gltf/CesiumMan.glb", Some(0), 0.0);
    let cam = framed(&r, &inst);
    let mut frame = Frame::new(0, 64, cam, &inst);
    assert!(matches!(r.render(&frame), Err(RenderError::BadRequest(m)) if m.contains("size")));
    frame.width = 100_000;
    assert!(matches!(r.render(&frame), Err(RenderError::BadRequest(_))));
    let mut short = inst.clone();
    short[0].joints.pop();
    assert!(
        matches!(r.render(&Frame::new(64, 64, cam, &short)), Err(RenderError::BadRequest(m)) if m.contains("joint"))
    );
    let mut stranger = inst.clone();
    stranger[0].asset = rigstream_render::AssetHandle(7);
    assert_eq!(
        r.render(&Frame::new(64, 64, cam, &stranger)).unwrap_err(),
        RenderError::UnknownAsset(7)
    );
    let mut nan = inst.clone();
    nan[0].joints[0].translation.x = f32::NAN;
    assert!(r.render(&Frame::new(64, 64, cam, &nan)).is_err());
    // The renderer still works after refusing.
    assert!(r.render(&Frame::new(64, 64, cam, &inst)).is_ok());
}

#[test]
fn without_msaa_the_silhouette_is_the_same_with_harder_edges() {
    let (r, inst) = one("gltf/CesiumMan.glb", Some(0), 0.5);
    let mut frame = Frame::new(256, 256, framed(&r, &inst), &inst);
    let smooth = r.render(&frame).unwrap();
    frame.msaa = false;
    let hard = r.render(&frame).unwrap();
    let (a, b) = (covered(&smooth, srgb(BG)), covered(&hard, srgb(BG)));
    assert!(
        a.abs_diff(b) * 20 < a,
        "coverage {a} with MSAA vs {b} without"
    );
    assert_ne!(smooth, hard, "multisampling must soften some edge pixels");
}

/// A BVH take has no mesh: the renderer draws its skeleton as bones, so every joint's
/// projected position is covered (its diamond), and what is drawn stays near the skeleton.
#[test]
fn a_bvh_take_without_a_mesh_is_drawn_as_its_bones() {
    let (r, inst) = one("bvh/cmu_02_01_walk.bvh", Some(0), 0.5);
    let camera = framed(&r, &inst);
    let (w, h) = (320u32, 320u32);
    let mut frame = Frame::new(w, h, camera, &inst);
    frame.shading = Shading::Flat;
    frame.background = [0.0, 0.0, 0.0, 1.0];
    frame.msaa = false;
    let img = r.render(&frame).unwrap();
    std::fs::write(
        common::artifacts().join("bvh_bones_flat.png"),
        img.encode(rigstream_render::Encoding::Png).unwrap(),
    )
    .unwrap();
    let view_proj = camera.view_proj(w as f32 / h as f32);
    let lit = |x: u32, y: u32| img.pixel(x, y)[0] > 127;
    let mut hits = 0;
    let (mut lo, mut hi) = ([f32::MAX; 2], [f32::MIN; 2]);
    for m in &inst[0].joints {
        let ndc = view_proj.project_point3(Vec3::from(m.translation));
        let (px, py) = (
            (ndc.x + 1.0) * 0.5 * w as f32,
            (1.0 - ndc.y) * 0.5 * h as f32,
        );
        lo = [lo[0].min(px), lo[1].min(py)];
        hi = [hi[0].max(px), hi[1].max(py)];
        let (x, y) = (px.floor() as u32, py.floor() as u32);
        assert!(x < w && y < h, "joint off the framed image at ({px}, {py})");
        // The joint's pixel or one of its neighbours (a diamond a few pixels across).
        let near = (x.saturating_sub(1)..=(x + 1).min(w - 1))
            .flat_map(|x| (y.saturating_sub(1)..=(y + 1).min(h - 1)).map(move |y| (x, y)))
            .any(|(x, y)| lit(x, y));
        hits += near as usize;
    }
    let joints = inst[0].joints.len();
    assert_eq!(hits, joints, "{hits} of {joints} joints drawn");
    // Nothing outside the joints' screen box grown by 10 %: bones, not a blob.
    let pad = 0.1 * (hi[0] - lo[0]).max(hi[1] - lo[1]);
    let mut outside = 0;
    for y in 0..h {
        for x in 0..w {
            let (fx, fy) = (x as f32 + 0.5, y as f32 + 0.5);
            let inside =
                fx >= lo[0] - pad && fx <= hi[0] + pad && fy >= lo[1] - pad && fy <= hi[1] + pad;
            if !inside && lit(x, y) {
                outside += 1;
            }
        }
    }
    assert_eq!(outside, 0, "{outside} pixels drawn away from the skeleton");
    // Bones are thin: they cover a small share of the skeleton's box.
    let area = (hi[0] - lo[0]) * (hi[1] - lo[1]);
    let covered = covered(&img, [0, 0, 0]) as f32;
    assert!(
        covered > 0.02 * area && covered < 0.5 * area,
        "{covered} pixels over a box of {area}"
    );
}
