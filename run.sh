#!/usr/bin/env bash
# Runs rigstream: the service with its bundled demo scene (Fox cycling Survey → Walk → Run,
# CesiumMan and RiggedFigure walking, the morphing cube). Prints where to connect and a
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
target_dir=$(cargo metadata --format-version 1 --no-deps | python3 -c 'import json,sys; print(json.load(sys.stdin)["target_directory"])')
bin="$target_dir/release/rigstream"
echo "rigstream: starting the service (Ctrl-C stops it gracefully)"
echo "  try: curl -H \"Authorization: Bearer \$(cat \${RIGSTREAM_DATA_DIR:-data}/admin-token)\" http://127.0.0.1:8080/v1/scenes"
exec "$bin" serve --assets-dir assets "$@"
