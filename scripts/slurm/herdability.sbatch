#!/usr/bin/env bash
# One shard of a herdability sweep per task of a Slurm job array.
#
#   sbatch --array=1-4 --export=ALL,HERD_OUT=out/herd,HERD_ARGS="--episodes 50" scripts/slurm/herdability.sbatch
#
# Task K of an array 1-N runs `herdability --shard K/N`; every task writes
# $HERD_OUT/shard-K-of-N.json (and its finished units in $HERD_OUT/units/, so a requeued task
# resumes). scripts/slurm/submit.sh submits the array and a merge job that depends on it.
#SBATCH --job-name=herdability
#SBATCH --cpus-per-task=1
#SBATCH --output=slurm-herdability-%A_%a.out
set -euo pipefail
: "${HERD_OUT:?set HERD_OUT (the output directory shared by all shards)}"
BIN=${HERD_BIN:-target/release/examples/herdability}
K=${SLURM_ARRAY_TASK_ID:?run as a job array (sbatch --array=1-N)}
N=${SLURM_ARRAY_TASK_COUNT:?run as a job array (sbatch --array=1-N)}
# HERD_ARGS is split on spaces on purpose (a list of flags).
# shellcheck disable=SC2086
exec "$BIN" ${HERD_ARGS:-} --shard "$K/$N" --out "$HERD_OUT" --threads "${SLURM_CPUS_PER_TASK:-1}" --no-figures
