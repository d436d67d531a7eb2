//! The asset that fuzzed requests and scenarios resolve against: the Fox of `assets/`, built
//! once through a scenario so that it has what a command can name (two layers, markers, a
//! blend space, an IK stage, morph-free skin and the ragdoll every scenario asset gets).

use std::path::Path;
use std::sync::{Arc, OnceLock};

use rigstream_assets::{Asset, BufferSource, Limits};
use rigstream_scenario::Scenario;
use rigstream_sim::CharacterAsset;

/// The Fox's bytes, built into the crate so no input depends on the working directory.
const FOX_GLB: &[u8] = include_bytes!("../../assets/Fox.glb");

/// The fixture's scenario: the Fox with every kind of name a command resolves.
const FIXTURE: &str = r#"
[[asset]]
name = "fox"
file = "Fox.glb"
scale = 0.01
layers = [{ name = "base" }, { name = "head", mask = ["b_Neck_04"] }]
markers = [{ clip = "Walk", name = "step", time = 0.2 }]
blend_spaces = [{ name = "gait", points = [{ clip = "Walk", at = [1.0] }, { clip = "Run", at = [3.0] }] }]
ik = [{ name = "look", kind = "look_at", joint = "b_Head_05", forward = [0.0, 1.0, 0.0], max_angle_deg = 45.0 }]

[[character]]
name = "fox"
asset = "fox"
clip = "Survey"
"#;

/// The imported Fox, as `resolve` hands it to a scenario.
pub(crate) fn fox_asset() -> &'static Asset {
    static FOX: OnceLock<Asset> = OnceLock::new();
    FOX.get_or_init(|| {
        rigstream_assets::import_gltf(
            "Fox.glb",
            FOX_GLB,
            BufferSource::EmbeddedOnly,
            &Limits::default(),
        )
        .expect("assets/Fox.glb imports")
    })
}

/// A scenario's asset resolver that gives the Fox for every file name.
pub(crate) fn resolve_fox(_file: &str, _unit_scale: f32) -> Result<Asset, String> {
    Ok(fox_asset().clone())
}

/// The Fox as a character asset, with the fixture's layers, markers, blend space, IK stage
/// and ragdoll.
pub(crate) fn fox_character() -> &'static Arc<CharacterAsset> {
    static FOX: OnceLock<Arc<CharacterAsset>> = OnceLock::new();
    FOX.get_or_init(|| {
        let scenario = Scenario::from_str_with(FIXTURE, Path::new("fixture.toml"), 1, &resolve_fox)
            .expect("the fixture scenario loads");
        scenario
            .world
            .character(0)
            .expect("the fixture has one character")
            .asset
            .clone()
    })
}
