#!/usr/bin/env bash
# The viewer-budget goal runs (docs/load-testing.md, "Viewers with cameras"): 10 viewers
# with cameras in a 10,000-Fox crowd, with 2 Mbit/s views and with the fixed options at the
# same bandwidth, from the checkout (the replay reads assets/). REL: the release binaries.
set -uo pipefail
cd "$(git -C "$(dirname "$0")" rev-parse --show-toplevel)"
REL=${REL:-target/release}
out=${OUT:-docs/load/views}; mkdir -p "$out"
common=(--serve "$REL/rigstream" --characters 10000 --subscribers 10 --seconds 10 --warmup 3 --decode-fraction 0.5)
run() { name=$1; shift; echo "== $name $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)"; "$REL/rigstream-loadgen" "${common[@]}" "$@" --out "$out/$name.json" | tail -2; }
run views --view-budget 250000
run fixed-preview-60hz --cameras --interest-kind sphere --interest 130 --rate 1 --profile preview
run fixed-preview-10hz --cameras --interest-kind sphere --interest 520 --rate 6 --profile preview
