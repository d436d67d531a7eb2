//! Scenario TOML as `POST /v1/scenes` and `RunScenario` take it: parsed, every name resolved
//! and every value checked, with the Fox standing in for each asset file.

use std::path::Path;

use rigstream_scenario::Scenario;

use crate::fixture::resolve_fox;

/// The largest scenario text fuzzed: the service's request body limit (1 MiB); the
/// scenario crate's own cap is larger.
const MAX_TEXT_BYTES: usize = 1 << 20;

/// `data` as a scenario file: a world at tick 0 or a `ScenarioError`. Ragdoll files are not
/// read (the text cannot name one that exists), and one worker thread builds the world.
pub fn scenario(data: &[u8]) {
    if data.len() > MAX_TEXT_BYTES {
        return;
    }
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let _ = Scenario::from_str_with(text, Path::new("fuzz.toml"), 1, &resolve_fox);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The target reaches the world build: a seed from `examples/` loads in full.
    #[test]
    fn the_fox_crowd_seed_loads_with_the_fox_for_its_file() {
        let text = include_str!("../corpus/scenario/fox_crowd.toml");
        let s = Scenario::from_str_with(text, Path::new("fuzz.toml"), 1, &resolve_fox).unwrap();
        assert_eq!(s.world.characters().len(), 50);
    }
}
