#!/usr/bin/env bash
# The generalization studies (Tables IV and V) for an image policy on this CPU: BiKC+ in the small image
# config (configs/small/bikc_plus.yaml: the top camera at 72x96, a width-8 ResNet-18, no object poses)
# trained once per task, then evaluated on the same 50 evaluation seeds unchanged and under each
# evaluation-only variant (bikc/envs/variants.py): colour (other object colours), size (objects scaled by
# task.object_scale) and distractors (task.distractors objects on the table). About 35 minutes a task here (Insertion: 27.5 min training and evaluation, 6 min the variants).
#
# Usage: bash benchmarks/generalization_image.sh [run-name]   (default small_s0; a rerun skips what is done)
# Tables: runs/<task>/generalization_image.md
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
NAME=${1:-small_s0}
TASKS=${TASKS:-transfer_cube insertion}
LIST=${VARIANTS_LIST:-colour size distractors}
export MUJOCO_GL=${MUJOCO_GL:-egl}
source benchmarks/variants.sh

for task in $TASKS; do
  run=runs/$task/bikc_plus/$NAME
  [ -f "$run/results.json" ] || $PY tools/fit.py --config configs/small/bikc_plus.yaml "task=$task" "run.name=$NAME" 2>&1 \
    | grep -E "^\||error" || true
  [ -f "$run/results.json" ] || { echo "error: $run was not evaluated"; exit 1; }
  runs=("$run")
  eval_variants "$run" "bikc_plus small" $LIST
  for v in $LIST; do runs+=("$run/evals/variant_$v"); done
  $PY tools/compare.py "${runs[@]}" --out "runs/$task/generalization_image" > /dev/null
  echo "runs/$task/generalization_image.md"
done
