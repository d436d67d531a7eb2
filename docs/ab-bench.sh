#!/usr/bin/env bash
# Compares two builds of `rigstream` on the codec and crowd benchmarks, alternating them
# round by round in one run (so machine noise hits both alike), and prints each figure's
# median per build and the ratio AFTER / BEFORE.
#
#   docs/ab-bench.sh BEFORE_BIN AFTER_BIN [ROUNDS]     (default 5 rounds)
#
# Figures: `codec bench` encode ns per character (one chain and 16 batched) and decode ns
# on the CMU walk (exact and preview, 60 Hz); `bench crowd --count 10000` layered and
# single-clip tick p50/p99. Run from the repository root; release builds.
set -euo pipefail
before=$1 after=$2 rounds=${3:-5}
walk=tests/assets/bvh/cmu_02_01_walk.bvh
out=$(mktemp -d)
run() { # bin label round
  local bin=$1 label=$2 r=$3
  for p in exact preview; do
    "$bin" codec bench "$walk" --unit-scale 0.0564 --hz 60 --profile "$p" --json \
      >"$out/$label.codec-$p.$r.json"
  done
  "$bin" bench crowd --count 10000 --seconds 3 --json >"$out/$label.crowd.$r.json"
}
for r in $(seq "$rounds"); do
  run "$before" before "$r"
  run "$after" after "$r"
done
python3 - "$out" "$rounds" <<'PY'
import json, statistics, sys
out, rounds = sys.argv[1], int(sys.argv[2])
def load(label, name):
    return [json.load(open(f"{out}/{label}.{name}.{r}.json")) for r in range(1, rounds + 1)]
rows = []
for p in ("exact", "preview"):
    for key in ("encode_ns_per_character", "encode_batch16_ns_per_character", "decode_ns_per_character"):
        rows.append((f"codec {p} {key}", [j[key] for j in load("before", f"codec-{p}")],
                     [j[key] for j in load("after", f"codec-{p}")]))
for case in ("layered", "single_clip"):
    for key in ("tick_p50_ms", "tick_p99_ms"):
        rows.append((f"crowd 10000 {case} {key}", [j[case][key] for j in load("before", "crowd")],
                     [j[case][key] for j in load("after", "crowd")]))
print(f"| figure ({rounds} alternating rounds, medians) | before | after | after / before |")
print("|---|---|---|---|")
for name, b, a in rows:
    mb, ma = statistics.median(b), statistics.median(a)
    print(f"| {name} | {mb:.4g} | {ma:.4g} | {ma / mb:.3f} |")
PY
