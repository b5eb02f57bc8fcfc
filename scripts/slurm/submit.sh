#!/usr/bin/env bash
# Submits a herdability sweep to Slurm: an array of N shards, then a merge job after all of them.
#
#   scripts/slurm/submit.sh N OUT_DIR [herdability flags...]
#
# Prints the two job ids ("array <id>" and "merge <id>"). Run from the repository root, after
# `cargo build --release --example herdability`.
set -euo pipefail
N=${1:?usage: submit.sh N OUT_DIR [flags...]}
OUT=${2:?usage: submit.sh N OUT_DIR [flags...]}
shift 2
mkdir -p "$OUT"
array=$(sbatch --parsable --array="1-$N" --chdir="$PWD" --output="$OUT/slurm-%A_%a.out" \
  --export=ALL,HERD_OUT="$OUT",HERD_ARGS="$*" scripts/slurm/herdability.sbatch)
merge=$(sbatch --parsable --dependency="afterok:$array" --chdir="$PWD" --output="$OUT/slurm-merge-%j.out" \
  --export=ALL,HERD_OUT="$OUT",HERD_SHARDS="$N" scripts/slurm/herdability-merge.sbatch)
echo "array $array"
echo "merge $merge"
