#!/usr/bin/env bash
# Runs every rigstream test: formatting and lints, Rust unit and integration tests, the
# three.js and BVH reference comparisons. Installs what it needs first (idempotent), so a
# fresh Debian machine with Rust, Python and Node needs nothing else.
#
#   ./test.sh
set -euo pipefail
cd "$(dirname "$0")"
root=$(pwd)
step() { printf '\n== %s\n' "$*"; }

step "toolchain components"
if ! cargo fmt --version >/dev/null 2>&1 || ! cargo clippy --version >/dev/null 2>&1; then
  rustup component add rustfmt clippy
fi

step "python environment (.venv)"
if [ ! -x .venv/bin/python ]; then python3 -m venv .venv; fi
if ! .venv/bin/python -c 'import numpy, pytest, bvh' 2>/dev/null; then
  .venv/bin/python -m pip install --quiet --disable-pip-version-check -r tests/requirements.txt
fi

step "node packages (tests/threejs)"
if [ ! -d tests/threejs/node_modules/three ]; then
  (cd tests/threejs && npm ci --no-audit --no-fund --loglevel=error)
fi

step "cargo fmt --check"
cargo fmt --all -- --check

step "cargo clippy -D warnings"
cargo clippy --workspace --all-targets --quiet -- -D warnings

step "cargo test"
cargo test --workspace --all-targets
cargo test --workspace --doc --quiet

step "layout check (ARCHITECTURE.md names real paths)"
bash tests/check_architecture.sh

step "three.js reference comparison"
cargo build --quiet -p rigstream-cli
target_dir=$(cargo metadata --format-version 1 --no-deps | .venv/bin/python -c 'import json,sys; print(json.load(sys.stdin)["target_directory"])')
export RIGSTREAM_BIN="$target_dir/debug/rigstream"
node --test tests/threejs/

step "BVH reference comparison (pytest)"
.venv/bin/python -m pytest -q tests/bvh

echo
echo "all rigstream tests passed"
