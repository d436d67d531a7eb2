#!/usr/bin/env bash
# Runs rigstream: the service with its bundled demo scene (Fox cycling Survey → Walk → Run,
# CesiumMan and RiggedFigure walking, the morphing cube) and the browser viewer at /viewer/. Prints where to connect and a
# development token. Data (SQLite journal, stored assets) lives in ./data unless
# RIGSTREAM_DATA_DIR or --data-dir says otherwise; extra flags go to `rigstream serve`.
#
#   ./run.sh                      # HTTP on 127.0.0.1:8080, gRPC on 127.0.0.1:50051
#   ./run.sh --http 0.0.0.0:8080  # see `rigstream serve --help` and docs/service.md
set -euo pipefail
cd "$(dirname "$0")"
if ! command -v cargo >/dev/null; then
  echo "rigstream needs Rust (cargo); install it with rustup first" >&2
  exit 1
fi
cargo build --release --quiet -p rigstream-cli
# The browser viewer served at /viewer/ (three.js, built with vite).
if command -v npm >/dev/null; then
  (cd clients/web && { [ -x node_modules/.bin/vite ] && [ -d node_modules/three ] || npm ci --no-audit --no-fund --loglevel=error; } && npm run --silent build:viewer >/dev/null)
else
  echo "rigstream: npm not found; the viewer at /viewer/ will say it is not built" >&2
fi
target_dir=$(cargo metadata --format-version 1 --no-deps | python3 -c 'import json,sys; print(json.load(sys.stdin)["target_directory"])')
bin="$target_dir/release/rigstream"
# `serve` prints its real addresses, the viewer link and where the admin token is.
echo "rigstream: starting the service (Ctrl-C stops it gracefully)"
exec "$bin" serve --assets-dir assets "$@"
