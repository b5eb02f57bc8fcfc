#!/bin/bash
# The multiscale network's tables (docs/REPRODUCTION.md §4, "The multiscale network"), every row in
# one run on the 2 cores: at 2h5t (1000 episodes, seeds 0-2 and robust seed 0) with the paper's
# sensing and order and with its 10 x 100 options, beside the shipped cooperative and large-scale
# networks, the local Voronoi rule, Voronoi + the local driving rule and the authors' selection
# network with our driver; at 10h100t (100 episodes, seed 0) beside large-scale and P2P + rule.
# Usage: scripts/multiscale_table.sh [NETWORK (default: the shipped multiscale)] [OUT (default: out/multiscale)]
set -euo pipefail
NET=${1:-multiscale}
OUT=${2:-out/multiscale}
mkdir -p "$OUT"
cargo build --release --example validate -q
V=./target/release/examples/validate
A=../shared/reference/authors-policies/hlc_dqn.safetensors
OPT="--sensing own-outside-goal --target-order farthest-first"
run() { local name=$1; shift; echo -n "$name: "; $V "$@" --threads 2 --json "$OUT/$name.json" | tail -1; }
for s in 0 1 2 robust; do
  seed=$s; rob=""; [ "$s" = robust ] && { seed=0; rob=--robust; }
  run "2h5t-multiscale-paper-$s" --scenario 2h5t --selector "$NET" --episodes 1000 --seed $seed $rob
  run "2h5t-multiscale-options-$s" --scenario 2h5t --selector "$NET" $OPT --episodes 1000 --seed $seed $rob
  run "2h5t-cooperative-$s" --scenario 2h5t --selector learned --episodes 1000 --seed $seed $rob
  run "2h5t-large-scale-$s" --scenario 2h5t --selector large-scale --episodes 1000 --seed $seed $rob
  [ "$s" = robust ] && continue
  run "2h5t-local-voronoi-$s" --scenario 2h5t --selector local-voronoi --episodes 1000 --seed $seed
  run "2h5t-voronoi-rule-$s" --scenario 2h5t --selector voronoi --driver heuristic --episodes 1000 --seed $seed
  if [ -f "$A" ]; then
    run "2h5t-authors-selection-$s" --scenario 2h5t --selector "$A" --episodes 1000 --seed $seed
  fi
done
run 10h100t-multiscale --scenario 10h100t --selector "$NET" $OPT --episodes 100 --seed 0
run 10h100t-large-scale --scenario 10h100t --selector large-scale --episodes 100 --seed 0
run 10h100t-p2p-rule --scenario 10h100t --selector p2p --driver heuristic --episodes 100 --seed 0
