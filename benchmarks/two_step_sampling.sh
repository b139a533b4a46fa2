#!/usr/bin/env bash
# Insertion: one-step against two-step consistency sampling for BiKC+ and CP over three training seeds.
# The candidates are fixed up front: one step (the paper's), or two steps re-noised to one of the two
# trained levels 0.0851 / 0.3183 of the state configs' 11-level grid (the keypose predictor stays
# one-step). Each method's sampling is chosen on 300 tuning rollouts per training seed; only the chosen
# one is then rolled out on the evaluation seeds (then, labelled, the others); one step's is the fit's own.
#   bash benchmarks/two_step_sampling.sh fit     # trains the ms_s<seed> runs that are missing
#   bash benchmarks/two_step_sampling.sh tune    # 300 tuning rollouts per run and candidate
#   bash benchmarks/two_step_sampling.sh evaluate bikc_plus=<level|1> cp=<level|1>
#   bash benchmarks/two_step_sampling.sh summary  # the tables of what is done, with the choice each method makes
set -euo pipefail
cd "$(dirname "$0")/.."
SEEDS=${SEEDS:-"0 1 2"}
LEVELS="0.0851 0.3183"
run_dir() { echo "runs/insertion/$1/ms_s$2"; }
candidate_args() {  # $1: 1 or a level
  if [ "$1" = 1 ]; then echo ""; else echo "--sampling sample_sigmas=[$1]"; fi
}
candidate_name() { if [ "$1" = 1 ]; then echo 1step; else echo "2step_$1"; fi; }

case "${1:-}" in
  fit)
    for seed in $SEEDS; do for m in bikc_plus cp; do
      d=$(run_dir "$m" "$seed")
      if [ -f "$d/results.json" ]; then echo "skip $d (done)"; continue; fi
      python tools/fit.py --config "configs/state/$m.yaml" task=insertion seed="$seed" run.name="ms_s$seed"
    done; done ;;
  tune)
    for seed in $SEEDS; do for m in bikc_plus cp; do for c in 1 $LEVELS; do
      d=$(run_dir "$m" "$seed"); out="$d/evals/tuning300_$(candidate_name "$c")"
      if [ -f "$out/results.json" ]; then echo "skip $out (done)"; continue; fi
      # shellcheck disable=SC2046
      python tools/eval.py --run "$d" --out "$out" --label "$m, $(candidate_name "$c"), tuning 300" \
        $(candidate_args "$c") evaluate.seed_set=tuning evaluate.episodes=300 evaluate.videos=0
    done; done; done ;;
  evaluate)
    shift
    for pair in "$@"; do
      m=${pair%%=*}; c=${pair#*=}
      for seed in $SEEDS; do
        d=$(run_dir "$m" "$seed"); out="$d/evals/evaluation50_$(candidate_name "$c")"
        if [ -f "$out/results.json" ]; then echo "skip $out (done)"; continue; fi
        # shellcheck disable=SC2046
        python tools/eval.py --run "$d" --out "$out" --label "$m, $(candidate_name "$c")" \
          $(candidate_args "$c") evaluate.seed_set=evaluation evaluate.episodes=50 evaluate.videos=0
      done
    done ;;
  summary)
    SEEDS="$SEEDS" LEVELS="$LEVELS" python - <<'PY'
import os
from pathlib import Path
from bikc.results import difference_interval, paired_difference_interval, read_results, seed_mean

seeds = os.environ["SEEDS"].split()
cands = ["1step"] + [f"2step_{lvl}" for lvl in os.environ["LEVELS"].split()]
methods = ("bikc_plus", "cp")

def load(m, seed, name):
    run = Path(f"runs/insertion/{m}/ms_s{seed}")
    res = read_results(run / "evals" / name)
    if res is None and name == "evaluation50_1step":  # the fit's own evaluation: the same seeds and sampling
        res = read_results(run)
    return res

def pooled(rs):  # the training seeds' rollouts pooled, as compare.py's seed-mean rows pool them
    return seed_mean([{"results": r} for r in rs], "")["results"]["aggregate"]

def difference(rb, rc):
    a, b = pooled(rb), pooled(rc)
    lo, hi = difference_interval(a["successes"], a["rollouts"], b["successes"], b["rollouts"])
    pr = paired_difference_interval(rb, rc)
    return (f"{100 * (a['successes'] / a['rollouts'] - b['successes'] / b['rollouts']):+.1f} "
            f"(Newcombe {100 * lo:+.1f} to {100 * hi:+.1f}" + (f"; paired {100 * pr[0]:+.1f} to {100 * pr[1]:+.1f})" if pr else ")"))

best = {}
for split, prefix in (("tuning seeds, 300 rollouts a training seed", "tuning300"), ("evaluation seeds, 50 a training seed", "evaluation50")):
    print(f"\n{split} (insert %, training seeds {' / '.join(seeds)}; pooled with Wilson 95%)\n")
    print("| sampling | BiKC+ | CP | BiKC+ minus CP |\n|---|---|---|---|")
    res = {(m, c): [load(m, s, f"{prefix}_{c}") for s in seeds] for m in methods for c in cands}
    done = {k: rs for k, rs in res.items() if all(r is not None for r in rs)}
    for c in cands:
        cells = []
        for m in methods:
            if (m, c) not in done:
                cells.append("–"); continue
            a = pooled(done[m, c]); lo, hi = a["overall_ci95"]
            cells.append(" / ".join(f"{100 * r['aggregate']['overall']['mean']:.1f}" for r in done[m, c])
                         + f" (**{100 * a['successes'] / a['rollouts']:.1f}**, {100 * lo:.0f}–{100 * hi:.0f})")
        d = difference(done["bikc_plus", c], done["cp", c]) if all((m, c) in done for m in methods) else "–"
        print(f"| {c} | {cells[0]} | {cells[1]} | {d} |")
    if prefix == "tuning300":
        for m in methods:
            if all((m, c) in done for c in cands):
                best[m] = max(cands, key=lambda c: pooled(done[m, c])["successes"])  # ties: the earlier (one step first)
        print("\nchosen on the tuning seeds: " + (", ".join(f"{m} {c}" for m, c in best.items()) or "(not all done)"))
if len(best) == 2:
    rb = [load("bikc_plus", s, f"evaluation50_{best['bikc_plus']}") for s in seeds]
    rc = [load("cp", s, f"evaluation50_{best['cp']}") for s in seeds]
    if all(r is not None for r in rb + rc):
        a, b = pooled(rb), pooled(rc)
        print(f"\neach at its choice, evaluation seeds: BiKC+ {100 * a['successes'] / a['rollouts']:.1f} ({best['bikc_plus']}), "
              f"CP {100 * b['successes'] / b['rollouts']:.1f} ({best['cp']}): {difference(rb, rc)}")
PY
    ;;
  *) echo "usage: $0 fit | tune | evaluate METHOD=<1|level> ... | summary" >&2; exit 2 ;;
esac
