#!/usr/bin/env bash
# Rust simulator vs the vectorised NumPy restatement (benches/numpy_step.py), run back to back on
# the same machine: 256 episodes of (n, m) = (2, 5) stepped at once, the paper's validation layout
# (everyone radius-uniform in the disc of radius L/2). Prints the throughputs and the ratio, for the
# exact engine, the fast one (shepherd_sim::Engine::Fast) and the structure-of-arrays batch engine
# (shepherd_sim::batch::BatchSimulator, its own vectorised normal sampler), measured in the same run.
#
#   benches/numpy_compare.sh            # makes /tmp/np-venv with numpy if no NUMPY_PYTHON is given
#   NUMPY_PYTHON=python3 benches/numpy_compare.sh
set -euo pipefail
cd "$(dirname "$0")/.."
py="${NUMPY_PYTHON:-/tmp/np-venv/bin/python}"
if ! "$py" -c 'import numpy' 2>/dev/null; then
    python3 -m venv /tmp/np-venv && /tmp/np-venv/bin/pip install -q numpy
    py=/tmp/np-venv/bin/python
fi
echo "== NumPy ($("$py" -c 'import numpy; print(numpy.__version__)'))"
np_line=$("$py" benches/numpy_step.py --episodes 256 --n 2 --m 5 --steps 2000 --repeats 5)
echo "$np_line"
np_ts=$(echo "$np_line" | sed -E 's/.* ([0-9.e+]+) target-steps\/s.*/\1/')
echo "== Rust (shepherd-sim step_batch, 1 thread, exact, fast and batch engines back to back)"
rust_table=$(cargo run --release -q -p shepherd-sim --example throughput 3 step_batch)
# columns: | case | engine | layout | steps/s wall | target-steps/s wall | steps/s CPU | target-steps/s CPU |
for engine in exact fast batch; do
    rust_line=$(echo "$rust_table" | grep 'step_batch 256' | grep "| $engine |" | grep spread)
    echo "$rust_line"
    rust_ts=$(echo "$rust_line" | awk -F'|' '{gsub(/ /, "", $6); print $6}')
    rust_cpu=$(echo "$rust_line" | awk -F'|' '{gsub(/ /, "", $8); print $8}')
    python3 -c "
np_ts, r, c = float('$np_ts'), float('$rust_ts'), float('$rust_cpu')
print(f'$engine: target-steps/s: NumPy {np_ts:.3e}, Rust {r:.3e} wall ({c:.3e} on-CPU)')
print(f'$engine: ratio Rust/NumPy: {r / np_ts:.1f}x wall, {c / np_ts:.1f}x on-CPU')
"
done
