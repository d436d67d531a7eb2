#!/usr/bin/env bash
# Prints the codec figures of docs/benchmarks.md ("Pose stream codec"): `rigstream codec
# bench` on every BVH in tests/assets at 30 and 60 Hz, both error-bounded profiles, as a
# markdown table per take and one of the means (unit scales from tests/assets/manifest.toml).
#
#   ./docs/codec-figures.sh              # builds the release CLI first
#   ./docs/codec-figures.sh --no-timing  # sizes and errors only (seconds, for tuning)
set -euo pipefail
timing="${1:-}"
case "$timing" in "" | --no-timing) ;; *) echo "usage: $0 [--no-timing]" >&2; exit 2 ;; esac
cd "$(dirname "$0")/.."
cargo build --release --quiet -p rigstream-cli
bin="$(cargo metadata --format-version 1 --no-deps | python3 -c 'import json,sys; print(json.load(sys.stdin)["target_directory"])')/release/rigstream"
python3 - "$bin" "$timing" <<'PY'
import json, re, subprocess, sys
bin, extra = sys.argv[1], [a for a in sys.argv[2:] if a]
files, cur = [], None
for line in open("tests/assets/manifest.toml"):
    m = re.match(r'\[files\."(bvh/[^"]+)"\]', line)
    if m:
        cur = m.group(1)
    m = re.match(r"unit_scale_m = ([0-9.]+)", line)
    if m and cur:
        files.append((cur, m.group(1)))
        cur = None
print("| file | Hz | profile | joints | B/joint avg | delta | keyframe | max err mm | p99 mm | refined | encode ns | batch16 ns | decode ns | 12-bit B/joint | 12-bit max mm | 12-bit ns |")
print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
summary = {}
for hz in ("30", "60"):
    for prof in ("exact", "preview"):
        for f, u in files:
            r = json.loads(subprocess.check_output([bin, "codec", "bench", "tests/assets/" + f,
                "--unit-scale", u, "--hz", hz, "--profile", prof, "--json", *extra]))
            b, e, base = r["bytes_per_joint"], r["error_m"], r["baseline_12bit"]
            ns = lambda v: "—" if v is None else f"{v:.0f}"
            summary.setdefault((hz, prof), []).append((b["average"], e["max"] / e["bound"], r["encode_ns_per_character"], base["encode_ns_per_character"], r["encode_batch16_ns_per_character"]))
            print(f"| {f[4:]} | {hz} | {prof} | {r['joints']} | {b['average']:.3f} | {b['delta']:.3f} | {b['keyframe_mid']:.2f} "
                  f"| {e['max']*1e3:.4f} | {e['p99']*1e3:.4f} | {r['refined_joint_frames']} | {ns(r['encode_ns_per_character'])} | {ns(r['encode_batch16_ns_per_character'])} "
                  f"| {ns(r['decode_ns_per_character'])} | {base['bytes_per_joint']:.3f} | {base['error_m']['max']*1e3:.3f} | {ns(base['encode_ns_per_character'])} |")
print()
print("| Hz | profile | mean B/joint | worst max err / bound | mean encode ns | mean batch16 ns | mean 12-bit ns | encode / 12-bit | batch16 / 12-bit |")
print("|---|---|---|---|---|---|---|---|---|")
for (hz, prof), rows in summary.items():
    n = len(rows)
    head = f"| {hz} | {prof} | {sum(r[0] for r in rows)/n:.3f} | {max(r[1] for r in rows):.3f} |"
    if rows[0][2] is None:
        print(head + " — | — | — | — | — |")
        continue
    enc = sum(r[2] for r in rows) / n
    base = sum(r[3] for r in rows) / n
    batch = sum(r[4] for r in rows) / n
    print(head + f" {enc:.0f} | {batch:.0f} | {base:.0f} | {enc/base:.2f} | {batch/base:.2f} |")
PY
