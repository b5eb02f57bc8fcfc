#!/usr/bin/env bash
# Brings up a one-node Slurm cluster on this machine (Debian's slurm-wlm + munge), submits a
# herdability sweep as a 4-shard job array with a dependent merge job, and checks that the merged
# charts equal an unsharded run of the same grid (byte for byte, wall times aside). Needs root.
#
#   scripts/slurm/one-node-cluster.sh [herdability flags...]     # default: --quick
#
# Leaves the daemons running (scripts/slurm/one-node-cluster.sh --stop stops them).
set -euo pipefail
cd "$(dirname "$0")/../.."
if [[ "${1:-}" == "--stop" ]]; then
  pkill -x slurmd || true; pkill -x slurmctld || true; pkill -x munged || true
  echo "one-node-cluster: stopped"; exit 0
fi
FLAGS=("$@"); [[ ${#FLAGS[@]} -eq 0 ]] && FLAGS=(--quick)
SHARDS=4
OUT=${OUT:-out/slurm-herdability}
t0=$(date +%s)

scripts/slurm/install.sh
cargo build --release --example herdability -q
BIN=target/release/examples/herdability

# munge: one key, one daemon.
if [[ ! -s /etc/munge/munge.key ]]; then
  if command -v mungekey >/dev/null; then mungekey --create --force; else /usr/sbin/create-munge-key -f; fi
fi
chown -R munge:munge /etc/munge /var/lib/munge /var/log/munge 2>/dev/null || true
mkdir -p /run/munge && chown munge:munge /run/munge
pgrep -x munged >/dev/null || runuser -u munge -- /usr/sbin/munged --force
munge -n | unmunge >/dev/null && echo "one-node-cluster: munge works"

# slurm.conf for this host: all its CPUs in one partition, no cgroups (works in containers).
HOST=$(hostname -s)
CPUS=$(nproc)
MEM=$(( $(awk '/MemTotal/ {print $2}' /proc/meminfo) / 1024 - 1024 ))
mkdir -p /etc/slurm /var/spool/slurmctld /var/spool/slurmd /var/log/slurm
cat > /etc/slurm/slurm.conf <<CONF
ClusterName=shepherd
SlurmctldHost=$HOST
AuthType=auth/munge
SlurmUser=root
SlurmdUser=root
StateSaveLocation=/var/spool/slurmctld
SlurmdSpoolDir=/var/spool/slurmd
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/backfill
ReturnToService=2
SlurmctldLogFile=/var/log/slurm/slurmctld.log
SlurmdLogFile=/var/log/slurm/slurmd.log
NodeName=$HOST CPUs=$CPUS RealMemory=$MEM State=UNKNOWN
PartitionName=main Nodes=$HOST Default=YES MaxTime=INFINITE State=UP
CONF
pgrep -x slurmctld >/dev/null || slurmctld
pgrep -x slurmd >/dev/null || slurmd
for _ in $(seq 1 30); do
  sinfo -h -o '%T' 2>/dev/null | grep -qE 'idle|mixed|alloc' && break
  sleep 1
done
sinfo
scontrol update nodename="$HOST" state=resume 2>/dev/null || true

rm -rf "$OUT" "$OUT-whole"
ids=$(scripts/slurm/submit.sh "$SHARDS" "$OUT" "${FLAGS[@]}")
echo "$ids"
merge_id=$(awk '/^merge/ {print $2}' <<<"$ids")
squeue
while squeue -h -j "$merge_id" 2>/dev/null | grep -q .; do sleep 2; done
state=$(sacct -n -X -j "$merge_id" -o State 2>/dev/null | head -1 | tr -d ' ' || true)
echo "one-node-cluster: merge job $merge_id finished ${state:+($state)}"
test -s "$OUT/herdability.json" || { echo "one-node-cluster: no merged result; see $OUT/slurm-*.out" >&2; exit 1; }

# The same grid unsharded, here, and the comparison (wall times zeroed).
"$BIN" "${FLAGS[@]}" --out "$OUT-whole" --no-figures >/dev/null
strip='import json,sys
c=json.load(open(sys.argv[1]))
for cell in c["cells"]: cell["wall_s"]=0
print(json.dumps(c, sort_keys=True))'
if cmp -s <(python3 -c "$strip" "$OUT/herdability.json") <(python3 -c "$strip" "$OUT-whole/herdability.json"); then
  echo "one-node-cluster: merged $SHARDS-shard result == unsharded result (wall times aside)"
else
  echo "one-node-cluster: MISMATCH between $OUT/herdability.json and $OUT-whole/herdability.json" >&2; exit 1
fi
cat "$OUT/min_herders.csv"
echo "one-node-cluster: done in $(( $(date +%s) - t0 )) s"
