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
import json, os
from pathlib import Path
from bikc.results import difference_interval, paired_difference_interval, wilson_interval

seeds = os.environ["SEEDS"].split()
cands = ["1step"] + [f"2step_{lvl}" for lvl in os.environ["LEVELS"].split()]
methods = ("bikc_plus", "cp")

def load(m, seed, name):
    f = Path(f"runs/insertion/{m}/ms_s{seed}/evals/{name}/results.json")
    if name == "evaluation50_1step" and not f.is_file():  # the fit's own evaluation: the same seeds and sampling
        f = f.parent.parent.parent / "results.json"
    return json.loads(f.read_text()) if f.is_file() else None

def pooled(rs):
    s = sum(r["aggregate"]["successes"] for r in rs)
    n = sum(r["aggregate"]["rollouts"] for r in rs)
    return s, n

best = {}
for split, prefix in (("tuning seeds, 300 rollouts a training seed", "tuning300"), ("evaluation seeds, 50 a training seed", "evaluation50")):
    print(f"\n{split} (insert %, training seeds {' / '.join(seeds)}; pooled with Wilson 95%)\n")
    print("| sampling | BiKC+ | CP | BiKC+ minus CP (Newcombe; paired by environment seed) |\n|---|---|---|---|")
    res = {(m, c): [load(m, s, f"{prefix}_{c}") for s in seeds] for m in methods for c in cands}
    for c in cands:
        cells = []
        for m in methods:
            rs = res[m, c]
            if any(r is None for r in rs):
                cells.append("–"); continue
            s, n = pooled(rs); lo, hi = wilson_interval(s, n)
            cells.append(" / ".join(f"{100 * r['aggregate']['overall']['mean']:.1f}" for r in rs)
                         + f" (**{100 * s / n:.1f}**, {100 * lo:.0f}–{100 * hi:.0f})")
        d = "–"
        if all(r is not None for m in methods for r in res[m, c]):
            (s1, n1), (s2, n2) = pooled(res["bikc_plus", c]), pooled(res["cp", c])
            lo, hi = difference_interval(s1, n1, s2, n2)
            pr = paired_difference_interval(res["bikc_plus", c], res["cp", c])
            d = f"{100 * (s1 / n1 - s2 / n2):+.1f} ({100 * lo:+.1f} to {100 * hi:+.1f}" + (
                f"; {100 * pr[0]:+.1f} to {100 * pr[1]:+.1f})" if pr else ")")
        print(f"| {c} | {cells[0]} | {cells[1]} | {d} |")
    if prefix == "tuning300":
        for m in methods:
            done = {c: pooled(res[m, c]) for c in cands if all(r is not None for r in res[m, c])}
            if len(done) == len(cands):
                best[m] = max(cands, key=lambda c: done[c][0])  # ties: the earlier (one step first)
        print("\nchosen on the tuning seeds: " + (", ".join(f"{m} {c}" for m, c in best.items()) or "(not all done)"))
if len(best) == 2:
    rb = [load("bikc_plus", s, f"evaluation50_{best['bikc_plus']}") for s in seeds]
    rc = [load("cp", s, f"evaluation50_{best['cp']}") for s in seeds]
    if all(r is not None for r in rb + rc):
        (s1, n1), (s2, n2) = pooled(rb), pooled(rc)
        lo, hi = difference_interval(s1, n1, s2, n2)
        pr = paired_difference_interval(rb, rc)
        print(f"\neach at its choice, evaluation seeds: BiKC+ {100 * s1 / n1:.1f} ({best['bikc_plus']}), CP {100 * s2 / n2:.1f} "
              f"({best['cp']}): {100 * (s1 / n1 - s2 / n2):+.1f} (Newcombe {100 * lo:+.1f} to {100 * hi:+.1f}"
              + (f"; paired {100 * pr[0]:+.1f} to {100 * pr[1]:+.1f})" if pr else ")"))
PY
    ;;
  *) echo "usage: $0 fit | tune | evaluate METHOD=<1|level> ... | summary" >&2; exit 2 ;;
esac
