#!/usr/bin/env bash
# The large-scale table of docs/REPRODUCTION.md §4: four sizes, the shipped learned pair with the
# paper's sensing and with the outside-goal sensing option, P2P + local driving rule, and the local
# Voronoi rule on the outside-goal sensing (local information only). JSON per run into out/large/.
# Usage: scripts/large_scale_table.sh [EPISODES_10H100T] (default 100; the larger sizes run fewer).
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
  $V "${common[@]}" --json "out/large/${tag}_learned.json"
  $V "${common[@]}" --sensing outside-goal --json "out/large/${tag}_learned_outside-goal.json"
  $V "${common[@]}" --driver heuristic --selector p2p --json "out/large/${tag}_p2p.json"
  $V "${common[@]}" --selector local-voronoi --sensing outside-goal --json "out/large/${tag}_local-voronoi.json"
done
