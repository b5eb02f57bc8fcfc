#!/bin/bash
# Does cooperation emerge from the paper's rewards? The paper recipe's cooperative stage
# (training::recipe::paper's flags: RMSprop, MSE, hard copy every 1000 gradient steps, linear ε
# per gradient step, no shaping, no averaging, its last network) with the shipped driving network
# as driver, over several training seeds and both readings of the paper's ε decay ("1e-5": per
# gradient step, the recipe's reading; 5e-7: the rate in the authors' agent code), each network
# validated like the Table (2h5t, 1000 episodes, seeds 0-2 and robust seed 0).
# docs/REPRODUCTION.md §3, "Cooperation over training seeds". Two runs at a time (one per core).
# The recipe itself takes one gradient step per decision since session 27 (--train-freq 2 at 2h5t);
# this script keeps the earlier reading, one per herder transition: EXTRA="--train-freq 2" is the recipe now.
# Usage: scripts/paper_coop_seeds.sh [SEEDS (default "0 1 2 3 4")] [OUT (default runs/paper-coop-seeds)]
# Environment: DECAYS (default "1e-5 5e-7") the ε decays to run; EXTRA (default empty) more
# train_cooperative flags, one reading of the paper at a time, e.g.
#   DECAYS=1e-5 EXTRA="--ic-radii 100" scripts/paper_coop_seeds.sh "0 1" runs/paper-coop-ic100
set -euo pipefail
SEEDS=${1:-0 1 2 3 4}
OUT=${2:-runs/paper-coop-seeds}
DECAYS=${DECAYS:-1e-5 5e-7}
EXTRA=${EXTRA:-}
mkdir -p "$OUT"
cargo build --release --example train_cooperative --example validate -q
T=./target/release/examples/train_cooperative
V=./target/release/examples/validate
PAPER="--herders 2 --driver crates/shepherd-policy/pretrained/driving.safetensors --optimizer rmsprop \
  --loss mse --replay-sampling without-replacement --target-update-unit gradient-steps \
  --target-update-interval 1000 --exploration-schedule linear --exploration-clock gradient-steps \
  --eval-every 0 --episodes 10000"
jobs=()
for decay in $DECAYS; do
  for s in $SEEDS; do
    jobs+=("$decay $s")
  done
done
train() {
  local decay=$1 s=$2 dir="$OUT/decay$1-seed$2"
  rm -rf "$dir"
  $T --seed "$s" $PAPER $EXTRA --exploration-decay "$decay" --out "$dir" > "$dir.log" 2>&1
}
pending=()
for job in "${jobs[@]}"; do
  set -- $job
  [ -f "$OUT/decay$1-seed$2/cooperative.safetensors" ] || pending+=("$job")
done
lane() { # every other pending run, from $1
  for ((i = $1; i < ${#pending[@]}; i += 2)); do train ${pending[i]}; done
}
lane 0 &
lane 1 &
wait
echo "decay,train_seed,network,validation,success,tau_star,cm" > "$OUT/table.csv"
for job in "${jobs[@]}"; do
  set -- $job
  dir="$OUT/decay$1-seed$2"
  # The run's result, and beside it the last network when the result is another one.
  nets=cooperative
  if [ -n "$(python3 -c "import json,sys; j=json.load(open(sys.argv[1])); print('' if j['selected']=='last network' else 1)" "$dir/run.json")" ]; then
    nets="cooperative cooperative-last"
  fi
  for net in $nets; do
    for v in 0 1 2 robust; do
      seed=$v; rob=""; [ "$v" = robust ] && { seed=0; rob=--robust; }
      j="$dir/validate-$v.json"; [ "$net" = cooperative ] || j="$dir/validate-$net-$v.json"
      $V --scenario 2h5t --selector "$dir/$net.safetensors" --episodes 1000 --seed $seed $rob \
        --threads 2 --json "$j" > /dev/null
      python3 -c "import json,sys; j=json.load(open(sys.argv[1])); print(','.join(map(str,[sys.argv[2],sys.argv[3],sys.argv[5],sys.argv[4],j['success_rate'],j['settling_time_mean'],j['cm']])))" \
        "$j" "$1" "$2" "$v" "$net" >> "$OUT/table.csv"
    done
  done
done
column -s, -t "$OUT/table.csv"
