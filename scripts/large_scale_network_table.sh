#!/usr/bin/env bash
# Issue 14's table of docs/REPRODUCTION.md §4: the shipped large-scale network (imitation of the
# local Voronoi rule; own-outside-goal sensing, farthest-first order: options, not the paper's),
# the local Voronoi rule it imitates (same sensing, the shipped driver) and P2P with the local
# driving rule (global information), at four sizes, seed 0, in one run. JSON into out/large/.
# Usage: scripts/large_scale_network_table.sh [EPISODES_10H100T] (default 100; larger sizes fewer).
# SKIP_EXISTING=1 skips a row whose JSON is already there (to run the rows on several cores).
set -euo pipefail
cd "$(dirname "$0")/.."
e10=${1:-100}
cargo build --release --example validate
V=target/release/examples/validate
mkdir -p out/large
# size: herders targets disc-radius horizon episodes
sizes=(
  "10 100 60 20000 $e10"
  "20 200 85 20000 $(( e10 / 5 > 0 ? e10 / 5 : 1 ))"
  "50 500 135 20000 $(( e10 / 10 > 0 ? e10 / 10 : 1 ))"
  "100 10000 190 40000 2"
)
for size in "${sizes[@]}"; do
  read -r n m r h e <<<"$size"
  tag="${n}h${m}t"
  common=(--scenario 10h100t --herders "$n" --targets "$m" --ic-radius "$r" --horizon "$h" --episodes "$e" --seed 0)
  row() { # json, flags...
    local json=$1; shift
    if [[ "${SKIP_EXISTING:-0}" == 1 && -f "$json" ]]; then echo "skip $json"; return; fi
    $V "${common[@]}" "$@" --json "$json"
  }
  row "out/large/${tag}_large-scale.json" --selector large-scale
  row "out/large/${tag}_local-voronoi_own.json" --selector local-voronoi --sensing own-outside-goal
  row "out/large/${tag}_p2p.json" --driver heuristic --selector p2p
done
