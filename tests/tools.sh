#!/usr/bin/env bash
# Installs the pinned servers and tools the tests and the deploy checks run, each a Go
# module built with `go install` into ~/.cache/rigstream-tools/bin (override with
# RIGSTREAM_TOOLS). Idempotent: a tool whose pinned version is there already is kept.
#
#   nats-server   the message bus of the cluster tests (server/cli/tests/cluster.rs)
#   helm          lints and renders deploy/helm (deploy/check.sh)
#   kubeconform   validates the rendered manifests against vendored schemas
#   toxiproxy-server  adds latency between tiers in the partition test
#
#   bash tests/tools.sh            # prints the bin directory on its last line
set -euo pipefail
bin="${RIGSTREAM_TOOLS:-$HOME/.cache/rigstream-tools}/bin"
mkdir -p "$bin"
export GOBIN="$bin" GOFLAGS="${GOFLAGS:-} -trimpath"

# tool  module@version  [the name `go install` gives the binary, when not the tool's]
install() {
  local tool=$1 module=$2 version=${2##*@} built=${3:-$1}
  local stamp="$bin/.$tool.version"
  if [ -x "$bin/$tool" ] && [ "$(cat "$stamp" 2>/dev/null)" = "$version" ]; then
    return
  fi
  echo "installing $tool $version (go install $module)" >&2
  go install "$module"
  [ "$built" = "$tool" ] || mv "$bin/$built" "$bin/$tool"
  echo "$version" > "$stamp"
}

install nats-server github.com/nats-io/nats-server/v2@v2.15.3
install helm helm.sh/helm/v4/cmd/helm@v4.3.2
install kubeconform github.com/yannh/kubeconform/cmd/kubeconform@v0.8.0
install toxiproxy-server github.com/Shopify/toxiproxy/v2/cmd/server@v2.11.0 server
echo "$bin"
