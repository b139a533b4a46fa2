# Sourced by generalization.sh and generalization_image.sh: eval_variants RUN LABEL VARIANT... evaluates the
# trained run folder RUN again under each evaluation-only variant (task.variant=[VARIANT]) on the run's own
# evaluation seeds, into RUN/evals/variant_<VARIANT>, labelled "LABEL, VARIANT"; what is done is skipped.
eval_variants() {
  local run=$1 label=$2 v out
  shift 2
  for v in "$@"; do
    out=$run/evals/variant_$v
    [ -f "$out/results.json" ] && continue
    $PY tools/eval.py --run "$run" --label "$label, $v" --out "$out" "task.variant=[$v]" evaluate.videos=0 2>&1 \
      | grep -E "^\||error" || true
  done
}
