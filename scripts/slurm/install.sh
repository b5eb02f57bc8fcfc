#!/usr/bin/env bash
# Installs a one-node Slurm (Debian's slurm-wlm, munge) on this machine, idempotently. Needs root.
set -euo pipefail
if command -v slurmctld >/dev/null && command -v slurmd >/dev/null && command -v munged >/dev/null; then
  echo "slurm-install: slurm-wlm and munge already installed"
  exit 0
fi
export DEBIAN_FRONTEND=noninteractive
apt-get update -q
apt-get install -y -q --no-install-recommends slurm-wlm munge
