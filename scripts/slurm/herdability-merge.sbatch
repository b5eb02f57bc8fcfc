#!/usr/bin/env bash
# Merges the shards of a herdability sweep (submitted by scripts/slurm/submit.sh with
# --dependency=afterok on the array): writes herdability.json/.csv, min_herders.csv and the figures.
#SBATCH --job-name=herdability-merge
#SBATCH --cpus-per-task=1
#SBATCH --output=slurm-herdability-merge-%j.out
set -euo pipefail
: "${HERD_OUT:?set HERD_OUT}"
: "${HERD_SHARDS:?set HERD_SHARDS (the number of shards)}"
BIN=${HERD_BIN:-target/release/examples/herdability}
shards=()
for k in $(seq 1 "$HERD_SHARDS"); do shards+=("$HERD_OUT/shard-$k-of-$HERD_SHARDS.json"); done
exec "$BIN" --merge "${shards[@]}" --out "$HERD_OUT"
