#!/usr/bin/env bash
# The paper's generalization studies (Tables IV and V) in simulation: every method's trained state run
# re-evaluated under the evaluation-only task variants (bikc/envs/variants.py) on the same evaluation
# seeds, then one table per task with the unchanged task beside each variant.
#
# Usage: bash benchmarks/generalization.sh [run-name-of-bikc_plus/bikc] [run-name-of-the-others]
#        (default: sweep2_s0 sweep_s0, the README's headline runs of seed 0)
#
# The state configs read joint and object poses, never pixels, so of the variants only those that change
# what they read or the physics they act in apply: size (smaller objects, resting lower) and distractors
# (objects in the way that the state does not show). colour changes only images (image configs).
# VARIANTS_LIST overrides the list; a rerun skips what is done. Tables: runs/<task>/generalization.md
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
HIER=${1:-sweep2_s0}
FLAT=${2:-sweep_s0}
TASKS=${TASKS:-transfer_cube insertion}
LIST=${VARIANTS_LIST:-size distractors}
export MUJOCO_GL=${MUJOCO_GL:-egl}
source benchmarks/variants.sh

for task in $TASKS; do
  runs=()
  for m in bikc_plus bikc cp dp act; do
    name=$FLAT
    case $m in bikc_plus|bikc) name=$HIER ;; esac
    run=runs/$task/$m/$name
    [ -f "$run/results.json" ] || { echo "skip $run (not evaluated)"; continue; }
    runs+=("$run")
    eval_variants "$run" "$m" $LIST
    for v in $LIST; do runs+=("$run/evals/variant_$v"); done
  done
  $PY tools/compare.py "${runs[@]}" --out "runs/$task/generalization" > /dev/null
  echo "runs/$task/generalization.md"
done
