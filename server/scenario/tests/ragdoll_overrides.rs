//! Ragdoll overrides, inline or in a file: every field is checked before the ragdoll is
//! built (finite, positive masses and radii, joint limits in order and within a turn, lists
//! and tables capped), and a refusal names the field, and the file when there is one.

use std::path::{Path, PathBuf};

use rigstream_scenario::Scenario;

/// The ACCAD walker with `ragdoll = { … }` inline.
fn walker(overrides: &str) -> String {
    format!(
        "[[asset]]\nname = \"accad\"\nfile = \"bvh/accad_male2_B3_walk.bvh\"\nunit_scale = 0.01\nragdoll = {{ {overrides} }}\n\n[[character]]\nname = \"hero\"\nasset = \"accad\"\n"
    )
}

fn assets() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/assets/inline.toml")
}

/// Why the walker with `overrides` is refused.
fn refused(overrides: &str) -> String {
    match Scenario::from_str(&walker(overrides), &assets(), 1) {
        Ok(_) => panic!("accepted: {overrides}"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn good_overrides_still_build() {
    let text = walker(
        "mass_kg = 80.0, radius_m = { Hips = 0.12 }, soft_limits = [8.0, 0.7], \
         joints = { LeftLeg = { kind = \"revolute\", limits_deg = [-5.0, 135.0] } }",
    );
    Scenario::from_str(&text, &assets(), 1).unwrap();
}

#[test]
fn every_override_field_is_checked_and_named() {
    let cases = [
        ("mass_kg = -5.0", "mass_kg"),
        ("mass_kg = 1e9", "mass_kg"),
        ("mass_kg = nan", "mass_kg"),
        ("radius_m = { Hips = 0.0 }", "radius_m.Hips"),
        ("radius_m = { Hips = 50.0 }", "radius_m.Hips"),
        (
            "joints = { LeftLeg = { kind = \"revolute\", limits_deg = [90.0, 10.0] } }",
            "joints.LeftLeg.limits_deg",
        ),
        (
            "joints = { LeftLeg = { kind = \"revolute\", limits_deg = [-400.0, 10.0] } }",
            "joints.LeftLeg.limits_deg",
        ),
        (
            "joints = { Neck = { kind = \"spherical\", twist_deg = [40.0, -40.0], swing_deg = 35.0 } }",
            "joints.Neck.twist_deg",
        ),
        (
            "joints = { Neck = { kind = \"spherical\", twist_deg = [-40.0, 40.0], swing_deg = inf } }",
            "joints.Neck.swing_deg",
        ),
        (
            "joints = { Neck = { kind = \"spherical\", twist_deg = [-40.0, 40.0], swing_deg = -1.0 } }",
            "joints.Neck.swing_deg",
        ),
        ("soft_limits = [0.0, 0.7]", "soft_limits"),
        ("soft_limits = [8.0, -1.0]", "soft_limits"),
    ];
    for (overrides, field) in cases {
        let e = refused(overrides);
        assert!(e.contains(field), "{overrides}: {e}");
        assert!(
            e.contains("inline.toml:"),
            "{overrides}: names the scenario, {e}"
        );
    }
}

#[test]
fn override_lists_and_tables_are_capped() {
    let many: Vec<String> = (0..2000).map(|i| format!("\"J{i}\"")).collect();
    let e = refused(&format!("merge = [{}]", many.join(", ")));
    assert!(e.contains("merge") && e.contains("at most"), "{e}");
    let long = "x".repeat(1000);
    let e = refused(&format!("split = [\"{long}\"]"));
    assert!(e.contains("split") && e.contains("at most"), "{e}");
}

#[test]
fn a_bad_field_in_an_override_file_names_the_file_and_the_field() {
    let dir = std::env::temp_dir().join(format!("rigstream-overrides-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(
        dir.join("bad.toml"),
        "mass_kg = 75.0\n[joints.LeftLeg]\nkind = \"revolute\"\nlimits_deg = [135.0, -5.0]\n",
    )
    .unwrap();
    let text = format!(
        "[[asset]]\nname = \"accad\"\nfile = \"{}\"\nunit_scale = 0.01\nragdoll_file = \"bad.toml\"\n\n[[character]]\nname = \"hero\"\nasset = \"accad\"\n",
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../tests/assets/bvh/accad_male2_B3_walk.bvh")
            .display()
    );
    let e = match Scenario::from_str(&text, &dir.join("scene.toml"), 1) {
        Ok(_) => panic!("accepted"),
        Err(e) => e.to_string(),
    };
    assert!(
        e.contains("bad.toml") && e.contains("joints.LeftLeg.limits_deg"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
