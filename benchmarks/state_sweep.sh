#!/usr/bin/env bash
# Train and evaluate every method's CPU state config on both simulated tasks, then print the tables.
# Usage: bash benchmarks/state_sweep.sh [run-name] [methods...]   (default: all five, run name "sweep")
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
NAME=${1:-sweep}
shift || true
METHODS=${*:-bikc_plus bikc cp dp act}
for task in transfer_cube insertion; do
  for m in $METHODS; do
    start=$(date +%s)
    $PY tools/fit.py --config "configs/state/$m.yaml" "task=$task" "run.name=$NAME" 2>&1 | tr '\r' '\n' | grep -E "INFO bikc:|^\||error" || true
    echo "== $task $m: $(( $(date +%s) - start )) s wall"
  done
  $PY tools/compare.py runs/$task/* --run-name "$NAME" --evals --out "runs/$task/comparison_$NAME"
done
