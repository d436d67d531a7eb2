#!/usr/bin/env bash
# Runs every rigstream test: formatting and lints (Rust, Python, TypeScript), Rust unit and
# integration tests (the wgpu ones on lavapipe), the three.js and BVH reference comparisons,
# the Python and TypeScript clients, and the viewer end to end in headless chromium. Installs what it needs first (idempotent), so a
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

step "system packages (lavapipe: the GPU of the wgpu tests; chromium: the browser test; PostgreSQL: the shared store's tests)"
have_pg() { compgen -G '/usr/lib/postgresql/*/bin/initdb' >/dev/null && id postgres >/dev/null 2>&1; }
# nftables: the partition test's packet loss inside its network namespace.
if { [ ! -e /usr/share/vulkan/icd.d/lvp_icd.x86_64.json ] && [ ! -e /usr/share/vulkan/icd.d/lvp_icd.aarch64.json ]; } || [ ! -x /usr/bin/chromium ] || ! have_pg || ! command -v nft >/dev/null || ! command -v ip >/dev/null; then
  sudo_=""; [ "$(id -u)" = 0 ] || sudo_="sudo"
  $sudo_ apt-get update -qq
  # The tests start throwaway PostgreSQL clusters of their own; the package's own cluster is
  # not needed, so none is created.
  $sudo_ mkdir -p /etc/postgresql-common/createcluster.d
  echo 'create_main_cluster = false' | $sudo_ tee /etc/postgresql-common/createcluster.d/rigstream.conf >/dev/null
  DEBIAN_FRONTEND=noninteractive $sudo_ apt-get install -y -qq --no-install-recommends mesa-vulkan-drivers libvulkan1 chromium postgresql nftables iproute2
fi
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-$(mktemp -d)}"
chmod 700 "$XDG_RUNTIME_DIR"

step "python environment (.venv)"
if [ ! -x .venv/bin/python ]; then python3 -m venv .venv; fi
if ! .venv/bin/python -c 'import numpy, pytest, bvh, hypothesis, grpc, grpc_tools, websockets, wgpu, yaml, jsonschema, rigstream.client' 2>/dev/null || [ ! -x .venv/bin/ruff ]; then
  .venv/bin/python -m pip install --quiet --disable-pip-version-check -r tests/requirements.txt
fi

step "node packages (tests/threejs, clients/web)"
if [ ! -d tests/threejs/node_modules/three ]; then
  (cd tests/threejs && npm ci --no-audit --no-fund --loglevel=error)
fi
if [ ! -x clients/web/node_modules/.bin/vitest ] || [ ! -d clients/web/node_modules/three ]; then
  (cd clients/web && npm ci --no-audit --no-fund --loglevel=error)
fi

step "pinned tools (nats-server, helm, kubeconform, toxiproxy: go install, cached)"
tools_bin=$(bash tests/tools.sh | tail -1)
export RIGSTREAM_NATS_SERVER="$tools_bin/nats-server"

step "cargo fmt --check"
cargo fmt --all -- --check

step "ruff (Python lint and format)"
.venv/bin/ruff check clients/python tests
.venv/bin/ruff format --check clients/python tests

step "tsc --noEmit (TypeScript)"
(cd clients/web && npx tsc -p . --noEmit)

step "cargo clippy -D warnings"
cargo clippy --workspace --all-targets --quiet -- -D warnings

step "cargo deny (licences, bans, sources: deny.toml; advisories cannot be fetched here)"
if ! cargo deny --version >/dev/null 2>&1; then
  cargo install --locked cargo-deny --version 0.20.2
fi
cargo deny check --hide-inclusion-graph licenses bans sources

step "licences of the Python and npm packages (allowed: deny.toml's list)"
.venv/bin/python tests/license_check.py

step "SBOM (deploy/sbom.cdx.json current with Cargo.lock)"
.venv/bin/python tests/sbom.py --check

step "deploy/ (helm lint, kubeconform -strict on vendored schemas, compose schema, Dockerfile)"
bash deploy/check.sh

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

step "Python client (decoder vectors; a real server: control, both transports, CPU vs wgpu skinning)"
.venv/bin/python -m pytest -q clients/python/tests

step "TypeScript client (vitest: decoder vectors, wire messages, pose maths)"
(cd clients/web && npm test --silent)

step "browser end to end (real server, the viewer in headless chromium; screenshots in target/e2e-artifacts)"
(cd clients/web && npm run --silent build:viewer && RIGSTREAM_BIN="$RIGSTREAM_BIN" npm run --silent test:e2e)

echo
echo "all rigstream tests passed"
