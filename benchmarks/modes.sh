#!/usr/bin/env bash
# The paper's multi-modality study (Table III) in simulation: every method's CPU state config trained on
# Transfer Cube demonstrations in two behaviour modes (transfer_cube_modes: the right arm picks and hands
# over to the left, or the left to the right, half and half by default), evaluated on the same 50
# evaluation seeds; the table gives, per method, the share of rollouts in each mode (the first gripper to
# touch the cube) and the success within each mode.
#
# Usage: bash benchmarks/modes.sh [run-name] [methods...]   (default "modes", all five; seed 0)
#        MODE_RATIO=0.7 bash benchmarks/modes.sh modes70    (another share of the first mode)
# A rerun skips what is done. Table: runs/transfer_cube_modes/<run-name>.md
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
NAME=${1:-modes}
shift || true
METHODS=${*:-bikc_plus bikc cp dp act}
RATIO=${MODE_RATIO:-0.5}
export MUJOCO_GL=${MUJOCO_GL:-egl}

runs=()
for m in $METHODS; do
  start=$(date +%s)
  $PY tools/fit.py --config "configs/state/$m.yaml" task=transfer_cube_modes "task.mode_ratio=$RATIO" seed=0 \
    "run.name=${NAME}_s0" 2>&1 | tr '\r' '\n' | grep -E "INFO bikc: (record|label|evaluate):|^\||error" || true
  echo "$(date +%H:%M:%S) == $m: $(( $(date +%s) - start )) s wall"
  runs+=("runs/transfer_cube_modes/$m/${NAME}_s0")
done
$PY tools/compare.py "${runs[@]}" --out "runs/transfer_cube_modes/$NAME"
