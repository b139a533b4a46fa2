#!/usr/bin/env bash
# The baselines' training budgets (DP, BiKC, ACT; training seed 0), chosen on the tuning seeds like every other
# setting of the state configs. The candidates are fixed up front, each within the state configs' budget of
# about 30 minutes of training a model on 2 cores: the config's own steps, the steps BiKC+'s and CP's generators
# get on the task (20000 on Transfer Cube, 30000 on Insertion), and for DP, whose MLP trains about 3x faster
# than BiKC+'s generator, twice those; ACT's transformer trains about 10x slower, so it gets twice its 6000.
# A second round, fixed after the first and before its runs: where the first round chose its largest candidate
# (the tuning curve still rising), that budget doubled once more if it stays within the 30 minutes (DP 80000 on
# Transfer, 120000 on Insertion; BiKC 60000 on Insertion; ACT's 24000 would take about an hour, so not).
#   bash benchmarks/baseline_budgets.sh fit        # the b<k>_s0 runs that are missing (k: thousands of steps),
#                                                  # each fit's evaluation on 300 tuning rollouts
#   bash benchmarks/baseline_budgets.sh evaluate TASK METHOD=STEPS ...   # once, on the 50 evaluation seeds
#   bash benchmarks/baseline_budgets.sh summary    # the tables of what is done, with each method's choice
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
export MUJOCO_GL=${MUJOCO_GL:-egl}
# task method: candidate steps (the config's first)
CANDIDATES="transfer_cube:dp:20000,40000,80000 insertion:dp:20000,30000,60000,120000 insertion:bikc:20000,30000,60000 insertion:act:6000,12000"
run_dir() { echo "runs/$1/$2/b$(( $3 / 1000 ))_s0"; }

case "${1:-}" in
  fit)
    for entry in $CANDIDATES; do
      IFS=: read -r task m steps <<< "$entry"
      first=${steps%%,*}
      for n in ${steps//,/ }; do
        d=$(run_dir "$task" "$m" "$n")
        if [ -f "$d/results.json" ]; then echo "skip $d (done)"; continue; fi
        twin=$(run_dir "$task" "$m" "$first")
        if [ "$m" = bikc ] && [ "$n" != "$first" ] && [ -f "$twin/stages.json" ] && [ ! -e "$d" ]; then
          # the same seed's keypose predictor, trained identically: copied instead of trained again (its stage key matches)
          mkdir -p "$d" && cp -r "$twin/keypose_predictor" "$twin/label.json" "$d/"
          $PY -c "import json,sys; d=json.load(open(sys.argv[1])); json.dump({'fit_keypose': d['fit_keypose']}, open(sys.argv[2], 'w'), indent=2)" \
            "$twin/stages.json" "$d/stages.json"
        fi
        $PY tools/fit.py --config "configs/state/$m.yaml" "task=$task" seed=0 "run.name=$(basename "$d")" \
          "trajectory.max_steps=$n" evaluate.seed_set=tuning evaluate.episodes=300 evaluate.videos=0
      done
    done ;;
  evaluate)
    task=$2; shift 2
    for pair in "$@"; do
      m=${pair%%=*}; n=${pair#*=}
      d=$(run_dir "$task" "$m" "$n"); out="$d/evals/evaluation50"
      if [ -f "$out/results.json" ]; then echo "skip $out (done)"; continue; fi
      $PY tools/eval.py --run "$d" --out "$out" --label "$m, $n steps" evaluate.seed_set=evaluation \
        evaluate.episodes=50 evaluate.videos=0
    done ;;
  summary)
    CANDIDATES="$CANDIDATES" $PY - <<'PY'
import json
import os
from pathlib import Path
from bikc.results import read_results

def cell(res):
    if res is None:
        return "–"
    a = res["aggregate"]
    lo, hi = a["overall_ci95"]
    drops = (a.get("drop_rate") or {}).get("mean")
    return (f"{100 * a['overall']['mean']:.1f} ({100 * lo:.0f}–{100 * hi:.0f})"
            + (f", drops {100 * drops:.1f}%" if drops is not None else ""))

for entry in os.environ["CANDIDATES"].split():
    task, m, steps = entry.split(":")
    rows = []
    for n in map(int, steps.split(",")):
        run = Path(f"runs/{task}/{m}/b{n // 1000}_s0")
        tuning, evaluation = read_results(run), read_results(run / "evals" / "evaluation50")
        stamps = run / "stages.json"
        seconds = json.loads(stamps.read_text()).get("fit_trajectory", {}).get("seconds") if stamps.exists() else None
        rows.append((n, tuning, evaluation, seconds))
    print(f"\n{task}, {m} (training seed 0): tuning seeds, 300 rollouts; evaluation seeds, 50\n")
    print("| steps | tuning: final stage % (95% CI) | evaluation | generator fit (min) |\n|---|---|---|---|")
    for n, t, e, s in rows:
        print(f"| {n} | {cell(t)} | {cell(e)} | {'–' if s is None else f'{s / 60:.1f}'} |")
    done = [(n, t) for n, t, _, _ in rows if t is not None]
    if len(done) == len(rows):  # the highest tuning rate; ties: the smaller budget
        best = max(done, key=lambda r: (r[1]["aggregate"]["overall"]["mean"], -r[0]))[0]
        print(f"\nchosen on the tuning seeds: {best} steps")
PY
    ;;
  *) echo "usage: $0 fit | evaluate TASK METHOD=STEPS ... | summary" >&2; exit 2 ;;
esac
