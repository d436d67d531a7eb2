#!/usr/bin/env bash
# The cluster's load figures of docs/benchmarks.md ("Beyond one machine"): the same crowd and
# subscribers through `rigstream serve` alone, and through an edge of a cluster (a throwaway
# PostgreSQL, one nats-server, 2 sims, 2 edges, all on this machine), one after the other.
#
#   REL=~/.cache/rigstream-release/release bash docs/cluster/figures.sh [characters] [subscribers]
#
#   SPREAD=1 REL=… bash docs/cluster/figures.sh 2000 200   # two scenes, one per edge, at once
#
# Needs release builds of rigstream and rigstream-loadgen in $REL, PostgreSQL's server
# binaries and nats-server (tests/tools.sh). JSON summaries go to docs/load/cluster/.
set -euo pipefail
cd "$(dirname "$0")/../.."
rel=${REL:?set REL to the directory of the release binaries}
n=${1:-1000}
m=${2:-100}
out=docs/load/cluster
mkdir -p "$out"
nats_bin=${RIGSTREAM_NATS_SERVER:-$HOME/.cache/rigstream-tools/bin/nats-server}
pg_bin=$(dirname "$(ls /usr/lib/postgresql/*/bin/initdb | sort -V | tail -1)")
work=$(mktemp -d)
chmod 755 "$work"
pids=()
cleanup() {
  for p in "${pids[@]}"; do kill -9 "$p" 2>/dev/null || true; done
  [ -d "$work/pg" ] && $as_pg "$pg_bin/pg_ctl" -D "$work/pg/data" -m immediate stop >/dev/null 2>&1 || true
  rm -rf "$work"
}
trap cleanup EXIT
free_port() { python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])'; }

# PostgreSQL refuses root: its directory belongs to `postgres` then.
as_pg=""
mkdir -p "$work/pg"
if [ "$(id -u)" = 0 ]; then chown postgres: "$work/pg"; as_pg="runuser -u postgres --"; fi
pg_port=$(free_port)
$as_pg "$pg_bin/initdb" -D "$work/pg/data" -A trust -U postgres -E UTF8 --locale=C --no-sync >/dev/null
$as_pg "$pg_bin/pg_ctl" -D "$work/pg/data" -o "-p $pg_port -k $work/pg -c listen_addresses=127.0.0.1 -F -c max_connections=200" -l "$work/pg/log" -w start >/dev/null
store="host=127.0.0.1 port=$pg_port user=postgres dbname=postgres"

nats_port=$(free_port)
"$nats_bin" -a 127.0.0.1 -p "$nats_port" >/dev/null 2>&1 &
pids+=($!)
sleep 0.5
nats="nats://127.0.0.1:$nats_port"

# Starts `rigstream <role>` as <name> in this shell (so the exit trap can stop it) and waits
# for its listening line; `addr <name>` prints its "http grpc".
start() {
  local role=$1 name=$2
  mkdir -p "$work/$name"
  [ -f "$work/token" ] && cp "$work/token" "$work/$name/admin-token"
  RIGSTREAM_LOG=warn "$rel/rigstream" "$role" --http 127.0.0.1:0 --grpc 127.0.0.1:0 \
    --data-dir "$work/$name" --assets-dir assets --no-demo --store-url "$store" --nats "$nats" \
    > "$work/$name.out" 2> "$work/$name.log" &
  pids+=($!)
  for _ in $(seq 100); do [ -s "$work/$name.out" ] && break; sleep 0.1; done
  [ -f "$work/token" ] || cp "$work/$name/admin-token" "$work/token"
}
addr() {
  python3 -c 'import json,sys; l=json.loads(open(sys.argv[1]).readline()); print(l["http"], l["grpc"])' "$work/$1.out"
}
start sim sim-1
start sim sim-2
start edge edge-1
start edge edge-2
read -r s1_http _ < <(addr sim-1)
read -r s2_http _ < <(addr sim-2)
read -r e1_http e1_grpc < <(addr edge-1)
read -r e2_http e2_grpc < <(addr edge-2)
token=$(cat "$work/token")
scenes_on() { curl -s "http://$1/metrics" | awk '$1 == "rigstream_scenes" { print $2 }'; }

if [ "${SPREAD:-0}" = 1 ]; then
  # Two scenes of n/2 characters, each with m/2 subscribers on its own edge, at once; the
  # sims take the scenes as they come (the counts below say where they went).
  echo "== spread: 2 x $((n / 2)) characters x $((m / 2)) subscribers, one load generator per edge"
  "$rel/rigstream-loadgen" --http "$e1_http" --grpc "$e1_grpc" --token "$token" \
    --characters $((n / 2)) --subscribers $((m / 2)) --seconds 10 --warmup 3 --out "$out/spread-1-$n-$m.json" &
  a=$!
  "$rel/rigstream-loadgen" --http "$e2_http" --grpc "$e2_grpc" --token "$token" \
    --characters $((n / 2)) --subscribers $((m / 2)) --seconds 10 --warmup 3 --out "$out/spread-2-$n-$m.json" &
  b=$!
  sleep 8
  echo "scenes per sim during the run: sim-1 $(scenes_on "$s1_http"), sim-2 $(scenes_on "$s2_http")"
  wait $a $b
  exit 0
fi

echo "== serve alone: $n characters x $m subscribers"
"$rel/rigstream-loadgen" --serve "$rel/rigstream" --characters "$n" --subscribers "$m" \
  --seconds 10 --warmup 3 --out "$out/serve-$n-$m.json"
echo "== through an edge of the cluster (2 sims, 2 edges, 1 nats-server, PostgreSQL)"
"$rel/rigstream-loadgen" --http "$e1_http" --grpc "$e1_grpc" --token "$token" \
  --characters "$n" --subscribers "$m" --seconds 10 --warmup 3 --out "$out/edge-$n-$m.json"
