#!/usr/bin/env python
"""Success against the reach threshold eps for one hierarchical run, from its tools/eval.py evaluations.

Usage: python benchmarks/eps_curve.py RUN [--seed-set evaluation|tuning] [--out PNG]
Reads every <RUN>/evals/*/results.json that changed nothing but evaluate.eps (and the run's own
results.json), and plots cumulative per-stage success against eps; prints the points as a Markdown table.
--seed-set tuning takes the evaluations made on the tuning seeds instead (any number of rollouts, the same
for every point), e.g. after
  for e in 0.02 0.04 0.06 0.1 0.15 0.2 0.3; do python tools/eval.py --run RUN --label "eps $e, tuning" \
      --out RUN/evals/tune_eps$e evaluate.eps=$e evaluate.seed_set=tuning evaluate.episodes=300; done
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("run", type=Path)
    p.add_argument("--seed-set", choices=("evaluation", "tuning"), default="evaluation",
                   help="which evaluations to plot (default: the evaluation seeds')")
    p.add_argument("--out", type=Path, help="PNG (default <run>/report/eps_curve.png)")
    args = p.parse_args()
    import yaml

    config = yaml.safe_load((args.run / "config.yaml").read_text())
    base = config["evaluate"]
    free = ("eps", "workers", "videos", "seed_set", "episodes")  # what may differ from the run's own evaluate section
    points: dict[float, dict] = {}
    own = args.run / "results.json"
    candidates = ([own] if own.is_file() else []) + sorted((args.run / "evals").glob("*/results.json"))
    for path in candidates:
        res = json.loads(path.read_text())
        ev = res.get("evaluate") or base
        same = all(ev.get(k) == v for k, v in base.items() if k not in free)
        if same and res.get("seed_set", "evaluation") == args.seed_set and not any(res.get("sampling", {}).values()):
            points.setdefault(float(ev["eps"]), res)  # the run's own evaluation first
    sizes = {p["aggregate"]["rollouts"] for p in points.values()}
    if len(sizes) > 1:  # e.g. 50 and 300 tuning rollouts: keep the size most points have
        keep = max(sizes, key=lambda n: (sum(p["aggregate"]["rollouts"] == n for p in points.values()), n))
        points = {e: p for e, p in points.items() if p["aggregate"]["rollouts"] == keep}
    if len(points) < 2:
        raise SystemExit(f"{args.run}: fewer than two evaluations on the {args.seed_set} seeds that differ only in evaluate.eps")
    eps = sorted(points)
    stages = points[eps[0]]["stages"]
    print("| eps | " + " | ".join(f"{s} (%)" for s in stages) + " | 95% CI |")
    print("|---|" + "---|" * (len(stages) + 1))
    for e in eps:
        a = points[e]["aggregate"]
        ci = a.get("overall_ci95") or [0, 0]
        print(f"| {e:g} | " + " | ".join(f"{100 * a['stages'][s]['mean']:.0f}" for s in stages) + f" | {100 * ci[0]:.0f}–{100 * ci[1]:.0f} |")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.2))
    for s in stages:
        ax.plot(eps, [100 * points[e]["aggregate"]["stages"][s]["mean"] for e in eps], marker="o", label=s)
    lo = [100 * (points[e]["aggregate"].get("overall_ci95") or [0, 0])[0] for e in eps]
    hi = [100 * (points[e]["aggregate"].get("overall_ci95") or [0, 0])[1] for e in eps]
    ax.fill_between(eps, lo, hi, alpha=0.15, color=f"C{len(stages) - 1}", label="95% CI (last stage)")
    ax.axvline(0.06, color="grey", lw=0.8, ls="--")
    ax.set_xlabel("eps (reach threshold, rad)")
    ax.set_ylabel("cumulative success (%)")
    ax.set_ylim(0, 102)
    method = config.get("method", "")
    n = points[eps[0]]["aggregate"]["rollouts"]
    where = "tuning seeds" if args.seed_set == "tuning" else "evaluation seeds"
    ax.set_title(f"{method} ({args.run.name}) on {points[eps[0]]['task']}: success against eps\n({n} rollouts a point, {where})",
                 fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    out = args.out or args.run / "report" / ("eps_curve.png" if args.seed_set == "evaluation" else "eps_curve_tuning.png")
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
