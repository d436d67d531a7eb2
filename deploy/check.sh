#!/usr/bin/env bash
# Validates everything under deploy/ offline (./test.sh runs it):
#   1. the Helm chart: `helm lint`, and `helm template | kubeconform -strict` against the
#      schemas vendored in deploy/schemas (deploy/schemas/vendor.py writes them);
#   2. the compose file against the Compose specification's JSON schema (no compose plugin
#      here, so not `docker compose config`);
#   3. the Dockerfile: a multi-stage build whose last stage runs as a non-root user and
#      carries the built viewer.
# Images are not built: these machines have no container engine (deploy/README.md).
#
#   bash deploy/check.sh   (needs the tools of tests/tools.sh and .venv)
set -euo pipefail
cd "$(dirname "$0")/.."
bin="${RIGSTREAM_TOOLS:-$HOME/.cache/rigstream-tools}/bin"
chart=deploy/helm/rigstream
values=(--set store.url="host=postgres user=rigstream dbname=rigstream" --set nats.url=nats://nats:4222)

echo "helm lint"
"$bin/helm" lint --strict "$chart" "${values[@]}"

echo "helm template | kubeconform -strict"
rendered=$(mktemp --suffix .yaml)
trap 'rm -f "$rendered"' EXIT
"$bin/helm" template rs "$chart" "${values[@]}" > "$rendered"
# Every kind must have a vendored schema: a missing one fails instead of being skipped.
summary=$("$bin/kubeconform" -strict -summary -output text \
  -schema-location 'deploy/schemas/{{ .ResourceKind }}{{ .KindSuffix }}.json' "$rendered")
echo "$summary"
# Secret, Service, Deployment, HPA, Fleet: all five checked, none skipped.
echo "$summary" | grep -q "Valid: 5, Invalid: 0, Errors: 0, Skipped: 0" || {
  echo "kubeconform did not validate the chart's five objects" >&2
  exit 1
}
# The chart refuses to render without a store.
if "$bin/helm" template rs "$chart" >/dev/null 2>&1; then
  echo "the chart rendered without store.url or store.existingSecret" >&2
  exit 1
fi

echo "compose file against the Compose specification"
.venv/bin/python - <<'PY'
import json, sys, yaml, jsonschema
schema = json.load(open("deploy/schemas/compose-spec.json"))
doc = yaml.safe_load(open("deploy/compose.yaml"))
validator = jsonschema.validators.validator_for(schema)(schema)
errors = sorted(validator.iter_errors(doc), key=lambda e: list(e.path))
for e in errors:
    print(f"deploy/compose.yaml: {'/'.join(map(str, e.path))}: {e.message}", file=sys.stderr)
want = {"nats", "postgres", "sim-1", "sim-2", "edge-1", "edge-2", "prometheus"}
missing = want - set(doc["services"])
if missing:
    print(f"deploy/compose.yaml lacks {sorted(missing)}", file=sys.stderr)
sys.exit(1 if errors or missing else 0)
PY
echo "compose file valid"

echo "Grafana dashboard reads only exported metrics"
.venv/bin/python - <<'PY'
import json, re, sys
dash = json.load(open("deploy/grafana/rigstream.json"))
src = open("server/service/src/metrics.rs").read()
exported = set(re.findall(r'^\s+"([a-z_]+)", "', src, re.M))
bad = []
for p in dash["panels"]:
    for t in p["targets"]:
        for m in re.findall(r"rigstream_([a-z_]+)", t["expr"]):
            base = re.sub(r"_(total|bucket|sum|count)$", "", m)
            if base not in exported:
                bad.append(f"{p['title']}: rigstream_{m}")
for b in bad:
    print(f"deploy/grafana/rigstream.json reads a metric the service does not export: {b}", file=sys.stderr)
sys.exit(1 if bad or not dash["panels"] else 0)
PY

echo "Dockerfile"
.venv/bin/python - <<'PY'
import re, sys
text = open("deploy/Dockerfile").read()
stages = re.split(r"(?m)^FROM ", text)[1:]
last = stages[-1]
problems = []
if len(stages) < 3:
    problems.append("expected the server, viewer and runtime stages")
user = re.findall(r"(?m)^USER\s+(\S+)", last)
if not user or user[-1].split(":")[0] in ("0", "root"):
    problems.append("the runtime stage must end as a non-root USER")
if "dist/www" not in last:
    problems.append("the runtime stage must carry the built viewer")
for p in problems:
    print(f"deploy/Dockerfile: {p}", file=sys.stderr)
sys.exit(1 if problems else 0)
PY
echo "Dockerfile checks pass"
