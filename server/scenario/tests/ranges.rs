//! Every number a scenario holds is checked where it is written: finite and within its
//! documented range (`docs/scenarios.md`, "Ranges"), the error naming the key with its
//! line and column.

use std::path::Path;

use rigstream_scenario::{Scenario, ScenarioError};

/// A Fox (file scale 0.01) that the cases add keys to.
const FOX: &str = "[[asset]]\nname = \"fox\"\nfile = \"../../assets/Fox.glb\"\nscale = 0.01\n\n[[character]]\nname = \"a\"\nasset = \"fox\"\nclip = \"Walk\"\n";

fn load(text: &str) -> Result<Scenario, ScenarioError> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/scenarios/case.toml");
    Scenario::from_str(text, &path, 1)
}

/// The 1-based line and column where `needle` (its last occurrence) starts in `text`.
fn position(text: &str, needle: &str) -> (usize, usize) {
    let at = text
        .rfind(needle)
        .unwrap_or_else(|| panic!("{needle:?} in {text}"));
    let before = &text[..at];
    let line = before.matches('\n').count() + 1;
    let column = at - before.rfind('\n').map_or(0, |i| i + 1) + 1;
    (line, column)
}

/// Why `text` is refused.
fn refusal(text: &str) -> ScenarioError {
    match load(text) {
        Ok(_) => panic!("accepted:\n{text}"),
        Err(e) => e,
    }
}

/// `text` is refused at `value` (the last place it occurs) with a message naming `key`.
fn refused_at(text: &str, value: &str, key: &str) {
    let e = refusal(text);
    let ScenarioError::Invalid {
        line,
        column,
        message,
        ..
    } = &e
    else {
        panic!("{e}");
    };
    assert_eq!((*line, *column), position(text, value), "{e}\n{text}");
    assert!(message.contains(key), "the message names `{key}`: {e}");
}

#[test]
fn positions_beyond_ten_kilometres_are_refused_naming_the_key() {
    refused_at(
        &FOX.replace("clip = \"Walk\"\n", "position = [20000.0, 0.0, 0.0]\n"),
        "[20000.0",
        "position",
    );
    refused_at(
        &format!(
            "{FOX}\n[[timeline]]\nat = 1.0\ncharacter = \"a\"\ndo = \"place\"\nposition = [0.0, 0.0, -1e5]\n"
        ),
        "[0.0, 0.0, -1e5]",
        "position",
    );
    refused_at(
        &format!(
            "{FOX}\n[[camera]]\nt = 0.0\nposition = [0.0, 1e7, 0.0]\ntarget = [0.0, 0.0, 0.0]\n"
        ),
        "[0.0, 1e7, 0.0]",
        "position",
    );
    refused_at(
        &format!(
            "{FOX}\n[[collider]]\nkind = \"sphere\"\ncenter = [0.0, 0.0, 3e4]\nradius = 1.0\n"
        ),
        "[0.0, 0.0, 3e4]",
        "center",
    );
}

#[test]
fn a_vector_has_exactly_three_numbers() {
    for v in ["[1.0, 2.0, 3.0, 4.0]", "[1.0, 2.0]"] {
        let text = FOX.replace("clip = \"Walk\"\n", &format!("position = {v}\n"));
        let e = refusal(&text);
        let ScenarioError::Invalid { line, .. } = e else {
            panic!("{e}")
        };
        assert_eq!(line, position(&text, v).0, "{v}");
    }
}

#[test]
fn scales_must_be_above_zero_and_at_most_a_thousand() {
    for bad in ["0.0", "-1.0", "5000.0"] {
        refused_at(
            &FOX.replace("scale = 0.01", &format!("scale = {bad}")),
            bad,
            "scale",
        );
        refused_at(
            &FOX.replace("scale = 0.01", &format!("scale = 0.01\nunit_scale = {bad}")),
            bad,
            "unit_scale",
        );
    }
}

#[test]
fn fades_and_durations_are_zero_to_an_hour() {
    for bad in ["-0.5", "4000.0"] {
        refused_at(
            &format!(
                "{FOX}\n[[timeline]]\nat = 1.0\ncharacter = \"a\"\ndo = \"crossfade\"\nclip = \"Run\"\nduration = {bad}\n"
            ),
            bad,
            "duration",
        );
    }
    refused_at(&format!("duration_s = -3.0\n{FOX}"), "-3.0", "duration_s");
}

#[test]
fn a_timeline_value_is_checked_against_its_command_range() {
    let cases = [
        ("speed", "500.0", ""),
        ("seek", "-1.0", ""),
        ("weight", "1.5", ""),
        ("morph", "50.0", "target = \"0\"\n"),
    ];
    // The morphing cube for `morph` (the Fox has no morph targets).
    let cube = "[[asset]]\nname = \"cube\"\nfile = \"../../assets/AnimatedMorphCube.glb\"\n\n[[character]]\nname = \"a\"\nasset = \"cube\"\n";
    for (op, bad, extra) in cases {
        let base = if op == "morph" { cube } else { FOX };
        let text = format!(
            "{base}\n[[timeline]]\nat = 1.0\ncharacter = \"a\"\ndo = \"{op}\"\n{extra}value = {bad}\n"
        );
        let e = refusal(&text);
        let ScenarioError::Invalid { line, message, .. } = &e else {
            panic!("{e}")
        };
        assert!(message.contains("value"), "{e}");
        assert!(
            *line == position(&text, bad).0 || *line == position(&text, op).0,
            "{e}"
        );
    }
}

#[test]
fn a_crowd_area_is_positive_and_its_speeds_within_the_command_range() {
    let crowd = |keys: &str| {
        format!(
            "{FOX}\n[[crowd]]\nname = \"c\"\nasset = \"fox\"\ncount = 3\nclips = [\"Walk\"]\n{keys}\n"
        )
    };
    refused_at(&crowd("area = [0.0, 10.0]"), "[0.0, 10.0]", "area");
    refused_at(&crowd("area = [-5.0, 10.0]"), "[-5.0, 10.0]", "area");
    refused_at(&crowd("area = [10.0, 1e6]"), "[10.0, 1e6]", "area");
    refused_at(&crowd("speed = [0.5, 300.0]"), "[0.5, 300.0]", "speed");
    refused_at(
        &crowd("count = 200000").replace("count = 3\n", ""),
        "200000",
        "count",
    );
}

#[test]
fn a_heading_may_be_any_finite_number() {
    let text = FOX.replace("clip = \"Walk\"\n", "yaw_deg = 1e30\n");
    assert!(load(&text).is_ok());
    refused_at(
        &FOX.replace("clip = \"Walk\"\n", "yaw_deg = nan\n"),
        "nan",
        "yaw_deg",
    );
}

#[test]
fn colliders_cameras_and_physics_keep_their_ranges() {
    refused_at(
        &format!("{FOX}\n[[collider]]\nkind = \"sphere\"\nradius = -1.0\n"),
        "-1.0",
        "radius",
    );
    refused_at(
        &format!("{FOX}\n[[collider]]\nkind = \"box\"\nhalf_extents = [1.0, 0.0, 1.0]\n"),
        "[1.0, 0.0, 1.0]",
        "half_extents",
    );
    refused_at(
        &format!(
            "{FOX}\n[[camera]]\nt = 0.0\nposition = [0.0, 1.0, 5.0]\ntarget = [0.0, 0.0, 0.0]\nfov_deg = 0.0\n"
        ),
        "0.0\n",
        "fov_deg",
    );
    refused_at(
        &format!("[physics]\ngravity = [0.0, -1e5, 0.0]\n\n{FOX}"),
        "[0.0, -1e5, 0.0]",
        "gravity",
    );
}
