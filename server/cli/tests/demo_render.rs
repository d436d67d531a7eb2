//! The demo scene (`assets/demo.toml`) as `rigstream render` draws it, measured: every
//! character rendered alone in flat white on black from the side, by a camera 60 m away
//! with a 3 m tall view, so the rows of its silhouette give its height in metres (a
//! near-orthographic view: the character's own depth of about a metre changes the scale by
//! under 1 %, where projecting the skinned mesh's box would measure the mesh, not what is
//! drawn). The Fox must be fox-sized (0.4–1.0 m) and the humanoids human-sized (1.4–2.0 m),
//! and the scene drawn from its camera must show the ground.
//!
//! Needs a GPU (CI has lavapipe), as the render tests do.

use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

use rigstream_anim::glam::Vec3;
use rigstream_assets::{Limits, import_file};
use rigstream_render::{
    AssetHandle, Backend, Camera, Frame, Gpu, Ground, Image, Instance, Renderer, Shading,
    instance_from_pose,
};
use rigstream_scenario::{Runner, Scenario};

/// The image of every measurement: 3 m of height over `H` rows.
const W: u32 = 256;
const H: u32 = 512;
const VIEW_M: f32 = 3.0;
const DISTANCE_M: f32 = 60.0;

struct Demo {
    runner: Runner,
    renderer: Renderer,
    handles: HashMap<String, AssetHandle>,
}

/// The demo at `t` seconds with every asset uploaded scaled as the scenario says.
fn demo(t: f32) -> Demo {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/demo.toml");
    let scenario = Scenario::load_with_threads(&path, 1).unwrap();
    let gpu = Gpu::new(Backend::from_env().unwrap()).unwrap_or_else(|e| {
        panic!("{e} — this test needs a GPU; install mesa-vulkan-drivers (./test.sh does)")
    });
    let mut renderer = Renderer::new(Arc::new(gpu)).unwrap();
    let mut handles = HashMap::new();
    for (name, file) in &scenario.asset_files {
        let a = import_file(&path.parent().unwrap().join(file), 1.0, &Limits::default()).unwrap();
        let placed = scenario.asset_transforms[name].apply(a).unwrap();
        handles.insert(name.clone(), renderer.upload(&placed).unwrap());
    }
    let mut runner = Runner::new(scenario);
    let ticks = (t * runner.scenario.world.tick_hz() as f32).round() as u64;
    for _ in 0..ticks {
        runner.step();
    }
    Demo {
        runner,
        renderer,
        handles,
    }
}

impl Demo {
    /// Each character by its scenario name, as an instance, with its world position.
    fn characters(&self) -> Vec<(String, Instance, Vec3)> {
        let s = &self.runner.scenario;
        s.world
            .characters()
            .iter()
            .map(|c| {
                let h = self.handles[&c.asset.name];
                let inst = instance_from_pose(
                    h,
                    &c.asset.skeleton,
                    &c.pose,
                    c.world.to_affine(),
                    &c.morph,
                )
                .unwrap();
                (s.names[c.id as usize].clone(), inst, c.world.translation)
            })
            .collect()
    }

    fn render(&self, camera: Camera, instances: &[Instance], shading: Shading) -> Image {
        let (w, h) = if shading == Shading::Flat {
            (W, H)
        } else {
            (640, 480)
        };
        let mut f = Frame::new(w, h, camera, instances);
        f.shading = shading;
        f.msaa = false;
        f.background = [0.0, 0.0, 0.0, 1.0];
        self.renderer.render(&f).unwrap()
    }
}

/// Rows from the silhouette's top to its bottom, in metres at the character's depth.
fn height_m(img: &Image) -> f32 {
    let lit = |y: u32| (0..img.width).any(|x| img.rgba[((y * img.width + x) * 4) as usize] > 127);
    let rows: Vec<u32> = (0..img.height).filter(|&y| lit(y)).collect();
    match (rows.first(), rows.last()) {
        (Some(top), Some(bottom)) => (bottom - top + 1) as f32 * VIEW_M / img.height as f32,
        _ => 0.0,
    }
}

#[test]
fn the_demo_characters_are_their_real_sizes_and_stand_on_a_visible_ground() {
    let demo = demo(2.0);
    let characters = demo.characters();
    let fov = (2.0 * (VIEW_M * 0.5 / DISTANCE_M).atan()).to_degrees();
    let mut measured = Vec::new();
    for (name, inst, at) in &characters {
        let centre = Vec3::new(at.x, VIEW_M * 0.5 - 0.2, at.z);
        let camera = Camera {
            position: centre + Vec3::new(DISTANCE_M, 0.0, 0.0),
            target: centre,
            fov_y_deg: fov,
        };
        let img = demo.render(camera, std::slice::from_ref(inst), Shading::Flat);
        let png = img.encode(rigstream_render::Encoding::Png).unwrap();
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../target/render-artifacts");
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join(format!("demo_height_{name}.png")), png).unwrap();
        let h = height_m(&img);
        eprintln!("{name}: {h:.3} m tall");
        measured.push((name.clone(), h));
    }
    let height = |n: &str| measured.iter().find(|(m, _)| m == n).unwrap().1;
    for fox in ["fox", "fox_player"] {
        assert!((0.4..=1.0).contains(&height(fox)), "{fox}: {measured:?}");
    }
    for human in ["cesium_man", "figure"] {
        assert!(
            (1.4..=2.0).contains(&height(human)),
            "{human}: {measured:?}"
        );
    }
    // The ground: drawn from the scenario's camera, the lower third of the frame is floor
    // where without it the background shows.
    let (p, t, fov) = demo.runner.scenario.camera_at(2.0).unwrap();
    let camera = Camera {
        position: Vec3::from(p),
        target: Vec3::from(t),
        fov_y_deg: fov,
    };
    let mut all: Vec<Instance> = characters.into_iter().map(|(_, i, _)| i).collect();
    let bare = demo.render(camera, &all, Shading::Lit);
    let mut renderer = demo.renderer;
    let g = renderer.upload(&Ground::covering(6.0).asset()).unwrap();
    all.push(Ground::instance(g, 0.0));
    let mut f = Frame::new(640, 480, camera, &all);
    f.msaa = false;
    f.background = [0.0, 0.0, 0.0, 1.0];
    let floor = renderer.render(&f).unwrap();
    let lower = |img: &Image| -> Vec<u8> { img.rgba[(img.rgba.len() * 2 / 3)..].to_vec() };
    let (a, b) = (lower(&bare), lower(&floor));
    let changed = a
        .chunks_exact(4)
        .zip(b.chunks_exact(4))
        .filter(|(x, y)| (0..3).any(|i| x[i].abs_diff(y[i]) > 16))
        .count();
    let share = changed as f32 / (a.len() / 4) as f32;
    eprintln!(
        "the ground covers {:.0} % of the lower third",
        share * 100.0
    );
    assert!(share > 0.6, "the ground must fill the lower third: {share}");
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../target/render-artifacts");
    std::fs::write(
        dir.join("demo_ground.png"),
        floor.encode(rigstream_render::Encoding::Png).unwrap(),
    )
    .unwrap();
}
