#!/usr/bin/env bash
# Regenerates the protobuf and gRPC modules of the package (src/rigstream/v1/) from
# proto/rigstream/v1/*.proto with grpcio-tools (no system protoc). The test suite checks that
# the committed modules match what this produces.
#
#   clients/python/generate.sh [OUT_DIR]   (default: clients/python/src)
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
out="${1:-$here/src}"
python="${PYTHON:-python3}"
"$python" -m grpc_tools.protoc -I "$here/../../proto" \
  --python_out="$out" --pyi_out="$out" --grpc_python_out="$out" \
  "$here"/../../proto/rigstream/v1/*.proto
touch "$out/rigstream/v1/__init__.py"
