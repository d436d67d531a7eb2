#!/usr/bin/env bash
# A bounded fuzz run: every target (or those named) for a fixed number of runs from a fixed
# seed, starting from its corpus in fuzz/corpus/<target>/. The same command gives the same
# run, so a finding reproduces; a new finding never depends on the clock.
#
#   fuzz/run.sh                          # every target, RUNS inputs each
#   RUNS=20000 SEED=7 fuzz/run.sh scenario json_body
#
# Needs a nightly toolchain and cargo-fuzz (`cargo install cargo-fuzz --locked`), so it is
# not part of ./test.sh or .ci/run; ./test.sh replays every corpus input on stable instead
# (fuzz/tests/corpus.rs). Inputs that reach new coverage go to a scratch folder, not into
# the repository's corpus; a crash leaves its input in fuzz/artifacts/<target>/ and stops
# the run (exit 1). Add such an input to fuzz/corpus/<target>/ with the fix.
#
# RUNS (default 50000) inputs per target, SEED (default 1), SANITIZER (default none: the
# workspace forbids unsafe code, so AddressSanitizer would only watch dependencies, at twice
# the build time; SANITIZER=address for it), JOBS (default 1) build jobs. The build uses
# $CARGO_TARGET_DIR when set.
set -euo pipefail
cd "$(dirname "$0")/.."

runs=${RUNS:-50000}
seed=${SEED:-1}
sanitizer=${SANITIZER:-none}
jobs=${JOBS:-1}
all=(import_gltf import_bvh decode_stream scenario client_message grpc_request json_body)
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=("${all[@]}")

if ! cargo +nightly fuzz --version >/dev/null 2>&1; then
  echo "fuzz/run.sh needs nightly Rust and cargo-fuzz: rustup toolchain install nightly; cargo install cargo-fuzz --locked" >&2
  exit 64
fi

scratch=$(mktemp -d)
trap 'rm -rf "$scratch"' EXIT
export CARGO_BUILD_JOBS=$jobs
if [ $# -eq 0 ]; then
  cargo +nightly fuzz build --features libfuzzer -s "$sanitizer"
else
  for t in "${targets[@]}"; do cargo +nightly fuzz build --features libfuzzer -s "$sanitizer" "$t"; done
fi

for t in "${targets[@]}"; do
  mkdir -p "$scratch/$t"
  start=$(date +%s)
  status=0
  # The scratch folder first: libFuzzer writes new inputs into the first corpus folder.
  cargo +nightly fuzz run --features libfuzzer -s "$sanitizer" "$t" "$scratch/$t" "fuzz/corpus/$t" -- \
    -runs="$runs" -seed="$seed" -timeout=30 -rss_limit_mb=2048 -max_len=262144 \
    -print_final_stats=1 >"$scratch/$t.log" 2>&1 || status=$?
  grep -E '^(#[0-9]+ +DONE|stat::number_of_executed_units|stat::peak_rss_mb|SUMMARY)' "$scratch/$t.log" || true
  echo "$t: $runs runs from seed $seed in $(( $(date +%s) - start )) s (exit $status)"
  if [ "$status" != 0 ]; then
    tail -n 40 "$scratch/$t.log" >&2
    echo "$t: a finding; its input is in fuzz/artifacts/$t/" >&2
    exit 1
  fi
done
