#!/usr/bin/env bash
# The validation Table with the simulator engines side by side (docs/PERFORMANCE.md, issue 19):
# the same rows, seeds and episodes with `--engine exact` (the reference, the default),
# `--engine fast` (vectorised logistic kernel, not bit-identical) and `--engine batch` (the
# structure-of-arrays engine with its own normal sampler: another sample of the same law). JSON per
# run into out/engines/, then a Markdown table on stdout, one column per engine.
# Usage: [ENGINES="exact fast batch"] scripts/engine_table.sh [EPISODES] [THREADS]
#   (default 1000 episodes, 10h100t rows a tenth; 1 thread; ENGINES picks the engines to run, and
#   the table shows every engine whose JSON for the row is in out/engines/ — exact is
#   deterministic, so an earlier exact run of the same command is the same column)
set -euo pipefail
cd "$(dirname "$0")/.."
e=${1:-1000}
threads=${2:-1}
e10=$(( e / 10 > 0 ? e / 10 : 1 ))
cargo build --release --example validate
V=target/release/examples/validate
mkdir -p out/engines
# tag | episodes | validate arguments
rows=(
  "1h1t_learned|$e|--scenario 1h1t"
  "1h5t_learned|$e|--scenario 1h5t"
  "2h5t_learned|$e|--scenario 2h5t"
  "2h5t_learned_robust|$e|--scenario 2h5t --robust"
  "2h5t_p2p_rule|$e|--scenario 2h5t --driver heuristic --selector p2p"
  "10h100t_p2p_rule|$e10|--scenario 10h100t --driver heuristic --selector p2p"
  "10h100t_learned_own_sticky|$e10|--scenario 10h100t --sensing own-outside-goal --sticky"
)
for row in "${rows[@]}"; do
  IFS='|' read -r tag eps argv <<<"$row"
  for engine in ${ENGINES:-exact fast batch}; do
    # shellcheck disable=SC2086
    $V $argv --episodes "$eps" --seed 0 --threads "$threads" --engine "$engine" \
      --json "out/engines/${tag}_${engine}.json" >/dev/null
  done
done
python3 - "${rows[@]}" <<'PY'
import json, os, sys
engines = ("exact", "fast", "batch")
print("| row | episodes | " + " | ".join(f"{k}: success, τ*, CM, wall s" for k in engines) + " |")
print("|---|---:|" + "---|" * len(engines))
def fmt(d):
    tau = "–" if d["settling_time_mean"] is None else f'{d["settling_time_mean"]:.0f} ± {d["settling_time_std"]:.0f}'
    cm = "–" if d.get("cm") is None else f'{d["cm"]:.3f}'
    return f'{100 * d["success_rate"]:.1f} %, {tau}, {cm}, {d["wall_s"]:.1f}'
for row in sys.argv[1:]:
    tag, eps, _ = row.split("|")
    cells = []
    for k in engines:
        path = f"out/engines/{tag}_{k}.json"
        cells.append(fmt(json.load(open(path))) if os.path.exists(path) else "not run")
    print(f"| {tag} | {eps} | " + " | ".join(cells) + " |")
PY
