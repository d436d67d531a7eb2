#!/usr/bin/env bash
# The mocap goals of docs/mocap.md, measured on the shared walk takes retargeted onto
# CesiumMan and RiggedFigure: bone directions against the source, plant coverage, foot
# sliding and the knee's peak speed offline and live, and jitter above 6 Hz with the change
# below it. Prints one JSON line per take, target and mode.
# Usage: BIN=target/release/rigstream bash docs/mocap/figures.sh
set -euo pipefail
cd "$(dirname "$0")/../.."
BIN=${BIN:-target/debug/rigstream}
stack=$(mktemp)
trap 'rm -f "$stack"' EXIT
echo '{"filters": [{"kind": "butterworth", "cutoff_hz": 10, "order": 4}, {"kind": "foot_lock"}], "report_cutoff_hz": 6}' >"$stack"
for take in "assets/cmu_02_01_walk.bvh 0.056444" "assets/accad_male2_B3_walk.bvh 0.01"; do
  set -- $take
  for target in assets/CesiumMan.glb assets/RiggedFigure.glb; do
    for mode in offline live; do
      flag=()
      [ "$mode" = live ] && flag=(--live)
      "$BIN" mocap clean "$1" --unit-scale "$2" --onto "$target" --stack "$stack" "${flag[@]}" |
        .venv/bin/python -c '
import json, sys
d = json.load(sys.stdin)
f = {r["filter"]: {x["name"]: (x["before"], x["after"]) for x in r["figures"]} for r in d["filters"]}
bw, lock = f["butterworth"], f["foot_lock"]
energy = next(v for k, v in bw.items() if k.startswith("angular acceleration"))
below = next(v for k, v in bw.items() if k.startswith("largest rotation change"))
print(json.dumps({
  "take": d["input"], "onto": d["retarget"]["onto"], "mode": d["mode"],
  "direction_max_deg": round(d["retarget"]["direction_max_deg"], 3),
  "plants_share": round(lock["frames with a foot planted (share of the take)"][1], 3),
  "sliding_cm_s": [round(x, 4) for x in lock["ankle sliding during plants, mean (cm/s)"]],
  "knee_peak_deg_s": [round(x, 1) for x in lock["knee peak angular speed (degrees/s)"]],
  "jitter_energy_ratio": round(energy[0] / energy[1], 1), "below_cutoff_change_deg": round(below[1], 3)}))'
    done
  done
done
