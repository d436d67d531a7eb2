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
    assert_eq!(lines.len(), 4, "{lines:?}");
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
    // The last line is what a plain run prints; the tick-4 line is where a 4-tick run ends.
    assert_eq!(lines[3], hash(&["--ticks", "6"])[0]);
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
