//! `rigstream scenario hash` as a user runs it: the real binary on an example scenario.

use std::process::Command;

fn hash(args: &[&str]) -> Vec<String> {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");
    let out = Command::new(env!("CARGO_BIN_EXE_rigstream"))
        .args([
            "scenario",
            "hash",
            "examples/scenarios/fox_crowd.toml",
            "--threads",
            "1",
        ])
        .args(args)
        .current_dir(root)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(str::to_owned)
        .collect()
}

#[test]
fn every_n_ticks_prints_the_digest_so_far_which_a_shorter_run_ends_on() {
    let lines = hash(&["--ticks", "6", "--every", "2"]);
    assert_eq!(lines.len(), 5, "{lines:?}");
    let per_tick: Vec<(&str, &str)> = lines[..3]
        .iter()
        .map(|l| l.split_once(' ').unwrap())
        .collect();
    assert_eq!(
        per_tick.iter().map(|(t, _)| *t).collect::<Vec<_>>(),
        ["2", "4", "6"]
    );
    assert_ne!(
        per_tick[0].1, per_tick[1].1,
        "the digest moves with the ticks"
    );
    // The last two lines are what a plain run prints (the chain, then the pose digest of the
    // last tick); the tick-4 line is where a 4-tick run ends.
    assert_eq!(lines[3..], hash(&["--ticks", "6"]));
    assert!(lines[4].ends_with("  poses at tick 6"), "{}", lines[4]);
    assert_eq!(
        hash(&["--ticks", "4"])[0],
        format!("{}  4 ticks", per_tick[1].1)
    );
}

#[test]
fn every_zero_is_refused() {
    let out = Command::new(env!("CARGO_BIN_EXE_rigstream"))
        .args(["scenario", "hash", "x.toml", "--every", "0"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--every"));
}

/// `scenario diff A B` on the real binary: its status and the line it prints.
fn diff(a: &std::path::Path, b: &std::path::Path, args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_rigstream"))
        .args(["scenario", "diff"])
        .args([a, b])
        .args(args)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout).trim().to_owned();
    (out.status.success(), text)
}

#[test]
fn scenario_diff_names_the_first_tick_and_character_where_two_runs_part() {
    let root = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."));
    let example = root.join("examples/scenarios/fox_crowd.toml");
    // One run on one thread, one on two: the same run.
    let (same, text) = diff(
        &example,
        &example,
        &["--ticks", "150", "--threads-a", "1", "--threads-b", "2"],
    );
    assert!(same, "{text}");
    assert!(text.starts_with("no divergence in 150 ticks"), "{text}");
    // The gait blend space starts half a second later in the copy.
    let dir = std::env::temp_dir().join(format!("rigstream-diff-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let fox = root.join("assets/Fox.glb");
    let text = std::fs::read_to_string(&example)
        .unwrap()
        .replace("../../assets/Fox.glb", fox.to_str().unwrap())
        .replace(
            "at = 2.0\ncharacter = \"fox\"\ndo = \"play_space\"",
            "at = 2.5\ncharacter = \"fox\"\ndo = \"play_space\"",
        );
    let later = dir.join("later.toml");
    std::fs::write(&later, text).unwrap();
    let (same, line) = diff(&example, &later, &["--ticks", "150"]);
    assert!(!same, "the runs part: {line}");
    let tick: u64 = line
        .strip_prefix("tick ")
        .and_then(|r| r.split(':').next())
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| panic!("`{line}` names a tick"));
    assert!(
        (120..=122).contains(&tick),
        "{line}: the play_space was due at 2.0 s"
    );
    assert!(line.contains("character 0 `fox"), "{line}");
    assert!(line.contains("controller"), "{line}");
}
