#!/usr/bin/env bash
# Train and evaluate every method's CPU state config on both simulated tasks, then write the tables.
#
# Usage: bash benchmarks/state_sweep.sh [run-name] [methods...]   (default: all five, run name "sweep")
#
# BiKC+ and CP are trained with 3 seeds (0, 1, 2), the others with seed 0; every run is evaluated on the
# same 50 evaluation seeds (from 1e9, never a demonstration seed). Runs go to
# runs/<task>/<method>/<run-name>_s<seed>; the tables (cumulative per-stage success, overall with its
# 95% interval, latency, duration, wall minutes; a "mean of 3 seeds" row for BiKC+ and CP) to
# runs/<task>/comparison_<run-name>.md. After the paper's settings, labelled variants of the BiKC+ and
# CP runs are evaluated with tools/eval.py (VARIANTS=0 skips them): the paper's protocol of 3 blocks of 50
# evaluation seeds, deterministic sampling, BiKC+ re-predicting its keypose every chunk, BiKC+ with temporal
# ensembling of its chunks, and BiKC+ over eps 0.02 .. 0.3 (seed 0). A rerun skips what
# is done.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
NAME=${1:-sweep}
shift || true
METHODS=${*:-bikc_plus bikc cp dp act}
VARIANTS=${VARIANTS:-1}
TASKS=${TASKS:-transfer_cube insertion}
EPS_CURVE=${EPS_CURVE:-0.02 0.04 0.06 0.1 0.15 0.2 0.3}
export MUJOCO_GL=${MUJOCO_GL:-egl}

log() { echo "$(date +%H:%M:%S) $*"; }
variant() {  # variant RUN LABEL ARGS...: one labelled tools/eval.py evaluation of RUN, once
  local run=$1 label=$2; shift 2
  local out
  out="$run/evals/$(echo "$label" | tr -cs 'A-Za-z0-9.' '_')"
  if [ -f "$out/results.json" ]; then return; fi
  $PY tools/eval.py --run "$run" --label "$label" --out "$out" "$@" 2>&1 | grep -E "^\||error" || true
}

for task in $TASKS; do
  for m in $METHODS; do
    seeds="0"
    case $m in bikc_plus|cp) seeds="0 1 2" ;; esac
    for s in $seeds; do
      start=$(date +%s)
      $PY tools/fit.py --config "configs/state/$m.yaml" "task=$task" "seed=$s" "run.name=${NAME}_s$s" 2>&1 \
        | tr '\r' '\n' | grep -E "INFO bikc: (evaluate|label|trajectory|keypose_predictor):|^\||error" || true
      log "== $task $m seed $s: $(( $(date +%s) - start )) s wall"
    done
  done
  if [ "$VARIANTS" = 1 ]; then
    for s in 0 1 2; do
      cp_run=runs/$task/cp/${NAME}_s$s
      kp_run=runs/$task/bikc_plus/${NAME}_s$s
      [ -d "$cp_run" ] && variant "$cp_run" "cp, deterministic sampling" --sampling sample_temperature=0
      # the paper's protocol: 3 blocks of 50 evaluation seeds (the first block is the headline's 50), under a minute each
      [ -d "$cp_run" ] && variant "$cp_run" "cp, 3 blocks of 50 (paper's protocol)" evaluate.seeds=3
      [ -d "$kp_run" ] && variant "$kp_run" "bikc_plus, 3 blocks of 50 (paper's protocol)" evaluate.seeds=3
      if [ -d "$kp_run" ]; then
        variant "$kp_run" "bikc_plus, deterministic sampling" --sampling sample_temperature=0 --keypose-sampling sample_temperature=0
        variant "$kp_run" "bikc_plus, re-predict every chunk" evaluate.repredict=chunk
        variant "$kp_run" "bikc_plus, temporal ensembling" evaluate.execution=temporal_ensemble
      fi
    done
    kp_run=runs/$task/bikc_plus/${NAME}_s0
    if [ -d "$kp_run" ]; then
      variant "$kp_run" "bikc_plus, reach on the action, joint norm (paper's text)" evaluate.reach_on=action evaluate.coordination_norm=joint
      for e in $EPS_CURVE; do
        variant "$kp_run" "bikc_plus, eps $e" "evaluate.eps=$e"
      done
    fi
  fi
  $PY tools/compare.py runs/$task/* --run-name "${NAME}_s*" --against cp --out "runs/$task/comparison_$NAME"
  [ "$VARIANTS" = 1 ] && $PY tools/compare.py runs/$task/* --run-name "${NAME}_s*" --evals --against cp --out "runs/$task/comparison_${NAME}_variants" > /dev/null
done
if [ "$VARIANTS" = 1 ]; then
  for task in $TASKS; do
    [ -d "runs/$task/bikc_plus/${NAME}_s0/evals" ] && $PY benchmarks/eps_curve.py "runs/$task/bikc_plus/${NAME}_s0" || true
  done
fi
