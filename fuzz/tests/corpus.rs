//! Replays every file of every corpus (`fuzz/corpus/<target>/`) through its target on
//! stable Rust: a crash or hang the fuzzer once found stays a failing test until fixed.
//!
//!     cargo test -p rigstream-fuzz --test corpus

use std::path::Path;

use rigstream_fuzz::{INPUT_DEADLINE, TARGETS, replay_corpus};

#[test]
fn every_corpus_input_returns_without_a_panic() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("corpus");
    let mut failures = Vec::new();
    for (name, target) in TARGETS {
        let dir = root.join(name);
        let (ran, failed) = replay_corpus(&dir, *target, INPUT_DEADLINE)
            .unwrap_or_else(|e| panic!("cannot read {}: {e}", dir.display()));
        assert!(
            ran > 0,
            "{} holds no inputs: every target keeps seeds",
            dir.display()
        );
        println!("{name}: {ran} inputs, {} failed", failed.len());
        failures.extend(failed);
    }
    assert!(
        failures.is_empty(),
        "inputs that fail (fix the crate that panics; keep the input):\n{}",
        failures
            .iter()
            .map(ToString::to_string)
            .collect::<Vec<_>>()
            .join("\n")
    );
}
