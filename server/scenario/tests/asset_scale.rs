//! An `[[asset]]`'s `scale` and `up_axis`: applied at import to the skeleton and clips
//! alike (the Fox at 0.01 stands about 0.75 m tall), and bad values refused at the value
//! with line and column.

use std::path::Path;

use rigstream_anim::glam::{Affine3A, Vec3};
use rigstream_anim::{Skeleton, local_to_model};
use rigstream_scenario::{Scenario, ScenarioError};

fn load_text(text: &str) -> Result<Scenario, ScenarioError> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/scenarios/inline.toml");
    Scenario::from_str(text, &path, 1)
}

fn fox(extra: &str) -> String {
    format!("[[asset]]\nname = \"fox\"\nfile = \"../../assets/Fox.glb\"\n{extra}")
}

/// Model-space joint positions at rest.
fn joints(sk: &Skeleton) -> Vec<Vec3> {
    let mut model = vec![Affine3A::IDENTITY; sk.joint_count()];
    local_to_model(sk, sk.rest_pose(), &Affine3A::IDENTITY, &mut model).unwrap();
    model.iter().map(|m| Vec3::from(m.translation)).collect()
}

#[test]
fn a_scaled_fox_has_every_joint_and_clip_key_scaled() {
    let plain = load_text(&fox("")).unwrap();
    let small = load_text(&fox("scale = 0.01\n")).unwrap();
    let (a, b) = (&plain.assets["fox"], &small.assets["fox"]);
    let (ja, jb) = (joints(&a.skeleton), joints(&b.skeleton));
    for (x, y) in ja.iter().zip(&jb) {
        assert!((*x * 0.01 - *y).length() < 1e-5, "{x} {y}");
    }
    let top = jb.iter().map(|p| p.y).fold(f32::MIN, f32::max);
    assert!(
        (0.4..1.0).contains(&top),
        "the Fox's highest joint at {top} m"
    );
    let key = |c: &rigstream_anim::Clip| c.translations()[0].values()[0];
    assert!((key(&a.clips[0]) * 0.01 - key(&b.clips[0])).length() < 1e-5);
}

#[test]
fn a_z_up_asset_is_turned_so_z_becomes_y() {
    let plain = load_text(&fox("")).unwrap();
    let turned = load_text(&fox("up_axis = \"z\"\n")).unwrap();
    let (ja, jb) = (
        joints(&plain.assets["fox"].skeleton),
        joints(&turned.assets["fox"].skeleton),
    );
    for (x, y) in ja.iter().zip(&jb) {
        let want = Vec3::new(x.x, x.z, -x.y);
        assert!((want - *y).length() < 1e-3, "{want} {y}");
    }
}

#[test]
fn bad_scales_and_axes_are_refused_at_the_value() {
    for (extra, col, needle) in [
        ("scale = 0.0\n", 9, "scale must be a finite number > 0"),
        ("scale = -2.0\n", 9, "scale must be a finite number > 0"),
        ("scale = nan\n", 9, "scale must be a finite number > 0"),
        ("scale = inf\n", 9, "scale must be a finite number > 0"),
        ("scale = 1e39\n", 9, "scale must be a finite number > 0"),
        ("up_axis = \"x\"\n", 11, "unknown up_axis `x`; use y or z"),
    ] {
        match load_text(&fox(extra)).expect_err(extra) {
            ScenarioError::Invalid {
                line,
                column,
                message,
                ..
            } => {
                assert_eq!((line, column), (4, col), "{extra} → {message}");
                assert!(message.contains(needle), "{message}");
            }
            other => panic!("expected a positioned error, got {other}"),
        }
    }
}
