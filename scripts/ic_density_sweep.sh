#!/usr/bin/env bash
# Issue 14: how the 10h100t result depends on the initial disc's radius (target density), for
# the paper authors' own pair, the shipped pair (paper's rule, and the own-outside-goal sensing +
# switch-margin option), P2P + local rule and the local Voronoi rule. One thread, seed 0.
#   scripts/ic_density_sweep.sh EPISODES AUTHORS_DIR OUT_DIR
set -euo pipefail
cd "$(dirname "$0")/.."
eps=${1:-20}; authors=${2:-../shared/reference/authors-policies}; out=${3:-out/ic-density}
mkdir -p "$out"
v=target/release/examples/validate
for r in 20 30 40 50 60; do
  common=(--scenario 10h100t --ic-radius "$r" --episodes "$eps" --threads 1 --seed 0)
  [ -d "$authors" ] && $v "${common[@]}" --selector "$authors/hlc_dqn.safetensors" \
      --driver "$authors/llc_dqn.safetensors" --json "$out/r${r}_authors_pair.json" | tail -1
  $v "${common[@]}" --json "$out/r${r}_shipped.json" | tail -1
  $v "${common[@]}" --sensing own-outside-goal --switch-margin 0.9 --json "$out/r${r}_shipped_own_margin0.9.json" | tail -1
  $v "${common[@]}" --driver heuristic --selector p2p --json "$out/r${r}_p2p_rule.json" | tail -1
  $v "${common[@]}" --selector local-voronoi --sensing own-outside-goal --json "$out/r${r}_local_voronoi_own.json" | tail -1
done
