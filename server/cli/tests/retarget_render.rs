//! The CMU walk retargeted onto CesiumMan and drawn with its mesh: his head's height over
//! his lowest foot, as a share of his rest pose's, follows the source's own share within
//! 3 points (the stride and the knees lower both alike); and from the side, in flat white on
//! black by a camera 60 m away (nearly orthographic, 3 m of view over the image's height),
//! his feet stay within 10 cm of the rest pose's lowest point and the stride is wider than
//! standing. Images go to target/render-artifacts/. Needs a GPU (CI has lavapipe).

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

use rigstream_anim::glam::{Affine3A, Vec3};
use rigstream_anim::{Skeleton, Transform};
use rigstream_assets::{Limits, import_file};
use rigstream_mocap::{Take, retarget};
use rigstream_render::{
    AssetHandle, Backend, Camera, Frame, Gpu, Image, Renderer, Shading, instance_from_pose,
};

const W: u32 = 256;
const H: u32 = 512;
const VIEW_M: f32 = 3.0;
const DISTANCE_M: f32 = 60.0;

/// The lit rows' top and bottom, in metres above the view's bottom edge.
fn extent_m(img: &Image) -> (f32, f32) {
    let lit = |y: u32| (0..img.width).any(|x| img.rgba[((y * img.width + x) * 4) as usize] > 127);
    let rows: Vec<u32> = (0..img.height).filter(|&y| lit(y)).collect();
    let m = |row: u32| (img.height - row) as f32 * VIEW_M / img.height as f32;
    (
        m(*rows.last().unwrap_or(&0)),
        m(*rows.first().unwrap_or(&0)),
    )
}

fn lit_columns(img: &Image) -> usize {
    (0..img.width)
        .filter(|&x| (0..img.height).any(|y| img.rgba[((y * img.width + x) * 4) as usize] > 127))
        .count()
}

/// `head`'s height over the lower of `feet` in `pose`, as a share of the same at rest.
fn height_share(sk: &Skeleton, pose: &[Transform], head: &str, feet: [&str; 2]) -> f32 {
    let tall = |p: &[Transform]| {
        let mut m = vec![Affine3A::IDENTITY; sk.joint_count()];
        rigstream_anim::local_to_model(sk, p, &Affine3A::IDENTITY, &mut m).unwrap();
        let y = |n: &str| m[sk.find(n).unwrap()].translation.y;
        y(head) - y(feet[0]).min(y(feet[1]))
    };
    tall(pose) / tall(sk.rest_pose())
}

/// `pose` drawn flat white on black from the side (+x), 60 m away, saved as `name`.png.
fn side_view(
    renderer: &Renderer,
    h: AssetHandle,
    sk: &Skeleton,
    pose: &[Transform],
    name: &str,
) -> Image {
    let inst =
        instance_from_pose(h, sk, pose, Affine3A::IDENTITY, &sk.default_morph_weights()).unwrap();
    let hips = inst.joints[sk.find("Skeleton_torso_joint_1").unwrap()].translation;
    let centre = Vec3::new(hips.x, VIEW_M * 0.5 - 0.2, hips.z);
    let fov = (2.0 * (VIEW_M * 0.5 / DISTANCE_M).atan()).to_degrees();
    // He walks along the BVH's own forward axis (z); the camera looks across it.
    let camera = Camera {
        position: centre + Vec3::new(DISTANCE_M, 0.0, 0.0),
        target: centre,
        fov_y_deg: fov,
    };
    let mut f = Frame::new(W, H, camera, std::slice::from_ref(&inst));
    f.shading = Shading::Flat;
    f.msaa = false;
    f.background = [0.0, 0.0, 0.0, 1.0];
    let img = renderer.render(&f).unwrap();
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../target/render-artifacts");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(
        dir.join(format!("{name}.png")),
        img.encode(rigstream_render::Encoding::Png).unwrap(),
    )
    .unwrap();
    img
}

#[test]
fn the_cmu_walk_on_cesium_man_keeps_his_height_and_his_feet_on_the_ground() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let man = import_file(&root.join("assets/CesiumMan.glb"), 1.0, &Limits::default()).unwrap();
    let walk = import_file(
        &root.join("assets/cmu_02_01_walk.bvh"),
        0.056444,
        &Limits::default(),
    )
    .unwrap();
    let take = Take::from_clip(&walk.skeleton, &walk.clips[0], 60.0).unwrap();
    let none = BTreeMap::new();
    let (on_man, _) = retarget(&take, &man.skeleton, &none, &none).unwrap();
    let gpu = Gpu::new(Backend::from_env().unwrap())
        .unwrap_or_else(|e| panic!("{e} — this test needs a GPU; ./test.sh installs lavapipe"));
    let mut renderer = Renderer::new(Arc::new(gpu)).unwrap();
    let h = renderer.upload(&man).unwrap();
    let draw = |pose: &[rigstream_anim::Transform], name: &str| {
        side_view(&renderer, h, &man.skeleton, pose, name)
    };
    let rest = draw(man.skeleton.rest_pose(), "retarget_rest");
    let (rest_bottom, rest_top) = extent_m(&rest);
    let mut widest = 0;
    for t in [30, 60, 90] {
        let img = draw(&on_man.frames[t], &format!("retarget_walk_{t}"));
        let (bottom, top) = extent_m(&img);
        eprintln!(
            "frame {t}: {bottom:.3}..{top:.3} m (rest {rest_bottom:.3}..{rest_top:.3}), {} lit columns (rest {})",
            lit_columns(&img),
            lit_columns(&rest)
        );
        let src_share = height_share(
            &walk.skeleton,
            &take.frames[t],
            "Head",
            ["LeftFoot", "RightFoot"],
        );
        let man_share = height_share(
            &man.skeleton,
            &on_man.frames[t],
            "Skeleton_neck_joint_2",
            ["leg_joint_L_3", "leg_joint_R_3"],
        );
        eprintln!(
            "frame {t}: head over feet {:.1} % of rest, the source's {:.1} %",
            man_share * 100.0,
            src_share * 100.0
        );
        assert!(
            (man_share - src_share).abs() <= 0.03,
            "frame {t}: {man_share} of rest against the source's {src_share}"
        );
        assert!(
            (bottom - rest_bottom).abs() <= 0.1,
            "frame {t}: feet at {bottom} m, rest {rest_bottom} m"
        );
        widest = widest.max(lit_columns(&img));
    }
    assert!(
        widest > lit_columns(&rest) + 10,
        "seen from the side, a stride is wider than standing"
    );
}
