#!/usr/bin/env bash
# Runs rigstream's main job on the bundled demo assets. Until the service exists this is the
# asset debugger: it inspects the bundled Fox and poses it mid-walk.
#
#   ./run.sh
set -euo pipefail
cd "$(dirname "$0")"
if ! command -v cargo >/dev/null; then
  echo "rigstream needs Rust (cargo); install it with rustup first" >&2
  exit 1
fi
cargo build --release --quiet -p rigstream-cli
target_dir=$(cargo metadata --format-version 1 --no-deps | python3 -c 'import json,sys; print(json.load(sys.stdin)["target_directory"])')
bin="$target_dir/release/rigstream"
"$bin" asset inspect assets/Fox.glb
"$bin" asset pose assets/Fox.glb --clip Walk --time 0.35
"$bin" asset inspect assets/cmu_02_01_walk.bvh --unit-scale 0.0564
echo
echo "scenario (walk → run, jab overlay, limp), headless:"
"$bin" scenario run examples/scenarios/walk_run_jab.toml
echo
echo "pose stream of the CMU walk (preview profile, 60 Hz):"
"$bin" codec bench assets/cmu_02_01_walk.bvh --unit-scale 0.0564 --hz 60 --profile preview
echo
echo "JSON for scripts: $bin asset pose assets/Fox.glb --clip Walk --time 0.35 --json"
