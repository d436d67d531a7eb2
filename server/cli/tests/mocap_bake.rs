//! `POST /v1/mocap/bake` on a real server over a real socket: the CMU walk retargeted onto
//! CesiumMan and filtered is stored as a new BVH asset, by the hash of its bytes (baked
//! again, the same asset); the asset's bytes import with the baked frame count and its
//! clip plays in a scene; a bad filter parameter is a 400 naming it, an unmappable target a
//! 400 listing the bones it lacks, and neither stores anything.

mod common;

use common::{Server, data_dir};
use rigstream_assets::{Limits, import_bvh};
use serde_json::{Value, json};

fn hash_of(s: &Server, token: &str, name: &str) -> String {
    let v = s.get_ok("/v1/assets", token);
    v["assets"]
        .as_array()
        .unwrap()
        .iter()
        .find(|a| a["name"] == name)
        .unwrap_or_else(|| panic!("no asset {name}: {v}"))["hash"]
        .as_str()
        .unwrap()
        .to_owned()
}

#[test]
fn a_take_baked_onto_cesium_man_is_a_content_addressed_asset_a_scene_can_play() {
    let s = Server::start(&data_dir("mocap-bake"), &["--no-demo"]);
    let t = s.admin.clone();
    let walk = hash_of(&s, &t, "cmu_02_01_walk.bvh");
    let man = hash_of(&s, &t, "CesiumMan.glb");
    let recipe = recipe_of(&walk, &man);
    let baked = s.post_ok("/v1/mocap/bake", &t, recipe.clone());
    assert_eq!(baked["frames"], 121);
    assert!(
        baked["retarget"]["directionMaxDeg"].as_f64().unwrap() <= 5.0,
        "{baked}"
    );
    let lock = &baked["filters"][1]["figures"][1];
    assert!(
        lock["after"].as_f64().unwrap() < 0.1,
        "sliding after the lock: {lock}"
    );
    let hash = baked["asset"]["hash"].as_str().unwrap().to_owned();
    assert_ne!(hash, walk);
    assert_eq!(
        s.post_ok("/v1/mocap/bake", &t, recipe)["asset"]["hash"],
        hash.as_str(),
        "the same recipe, the same asset"
    );
    // Its bytes are a BVH of the target skeleton.
    let (status, bytes) = s.http_raw("GET", &format!("/v1/assets/{hash}"), Some(&t), None, &[]);
    assert_eq!(status, 200);
    let back = import_bvh("baked.bvh", &bytes, 1.0, &Limits::default()).unwrap();
    assert!(
        back.skeleton.find("leg_joint_L_3").is_some(),
        "CesiumMan's joints"
    );
    assert_eq!(back.clips[0].rotations()[0].times().len(), 121);
    // A scene plays it, by its content hash.
    let name = baked["asset"]["name"].as_str().unwrap();
    let scene = s.create_scene(&t, &format!("[[asset]]\nname = \"baked\"\nfile = \"{hash}\"\n\n[[character]]\nname = \"man\"\nasset = \"baked\"\nclip = \"0\"\n"));
    s.pause(&t, &scene, true);
    let first = s.state(&t, &scene);
    s.step(&t, &scene, 30);
    let later = s.state(&t, &scene);
    assert_eq!(
        later["characters"].as_array().unwrap().len(),
        1,
        "{name}: {later}"
    );
    assert!(first["characters"][0]["local"].is_array(), "{first}");
    assert_ne!(
        first["characters"][0]["local"], later["characters"][0]["local"],
        "the baked clip plays"
    );
    // As glTF: CesiumMan's own file with the take as one more animation, his mesh and all;
    // a scene plays him with it.
    let mut glb = recipe_of(&walk, &man);
    glb["format"] = json!("glb");
    let baked = s.post_ok("/v1/mocap/bake", &t, glb);
    assert!(
        baked["asset"]["clips"]
            .as_array()
            .unwrap()
            .iter()
            .any(|c| c == "baked"),
        "{baked}"
    );
    let hash = baked["asset"]["hash"].as_str().unwrap();
    let scene = s.create_scene(&t, &format!("[[asset]]\nname = \"man\"\nfile = \"{hash}\"\n\n[[character]]\nname = \"man\"\nasset = \"man\"\nclip = \"baked\"\n"));
    s.pause(&t, &scene, true);
    s.step(&t, &scene, 10);
    assert_eq!(
        s.state(&t, &scene)["characters"].as_array().unwrap().len(),
        1
    );
    s.stop();
}

/// The CMU walk onto CesiumMan, Butterworth, foot lock, trimmed to 0.5–2.5 s.
fn recipe_of(walk: &str, man: &str) -> Value {
    json!({
        "take": walk,
        "onto": man,
        "rateHz": 60,
        "stack": {"filters": [{"kind": "butterworth", "cutoff_hz": 8}, {"kind": "foot_lock"}, {"kind": "trim", "start_s": 0.5, "end_s": 2.5}]},
    })
}

#[test]
fn bad_parameters_and_unmappable_targets_are_400s_that_say_what_to_fix() {
    let s = Server::start(&data_dir("mocap-bake-bad"), &["--no-demo"]);
    let t = s.admin.clone();
    let walk = hash_of(&s, &t, "cmu_02_01_walk.bvh");
    let fox = hash_of(&s, &t, "Fox.glb");
    let before = s.get_ok("/v1/assets", &t)["assets"]
        .as_array()
        .unwrap()
        .len();
    let post = |body: Value| {
        s.http(
            "POST",
            "/v1/mocap/bake",
            Some(&t),
            Some(body.to_string().as_bytes()),
        )
    };
    let (code, v) = post(
        json!({"take": walk, "stack": {"filters": [{"kind": "butterworth", "cutoff_hz": 90}]}}),
    );
    assert_eq!(code, 400);
    assert!(v.to_string().contains("filters[0].cutoff_hz = 90"), "{v}");
    let (code, v) = post(json!({"take": walk, "onto": fox}));
    assert_eq!(code, 400);
    assert!(
        v.to_string().contains("LeftHand") && v.to_string().contains("bone map"),
        "{v}"
    );
    let (code, v) = post(json!({"take": walk, "stack": {"filters": [{"kind": "blur"}]}}));
    assert_eq!(code, 400, "{v}");
    let (code, _) = post(json!({"take": "0".repeat(64)}));
    assert_eq!(code, 404);
    assert_eq!(
        s.get_ok("/v1/assets", &t)["assets"]
            .as_array()
            .unwrap()
            .len(),
        before,
        "nothing stored"
    );
    s.stop();
}
