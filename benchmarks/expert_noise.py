#!/usr/bin/env python
"""How much action noise a task's scripted expert tolerates: a yardstick for a generator's draws.

Usage: python benchmarks/expert_noise.py --task insertion [--episodes 50] [--stds 0,0.005,0.01,0.02]
       [--out benchmarks/results/expert_noise_insertion.json]

Plays the scripted expert with Gaussian noise of std S (rad) added to its 12 arm-joint actions (the
grippers untouched), in two forms: a new draw every control step ("step", like a rough chunk) and one
draw held for 8 steps ("chunk", like one chunk's offset from the next). Prints cumulative per-stage
success, the drop rate (a lifted object that fell back) and the executed actions' change per step
(``action_step_rad``, the figure an evaluation's results.json reports for a policy) for each S, on the
tuning seeds (from 9 x 10^8). Nothing is trained; a run takes a few minutes on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bikc.envs.runner import ExpertPolicy, RolloutSpec, evaluate  # noqa: E402
from bikc.robot import ARM_JOINT_IDX  # noqa: E402

HOLD = 8  # steps one "chunk" draw is held (the configs execute 8 actions of each chunk)


class NoisyExpert(ExpertPolicy):
    """The scripted expert plus Gaussian noise on the arm joints, seeded from the rollout's seed."""

    def __init__(self, task: dict, std: float, kind: str) -> None:
        super().__init__(task)
        self.std, self.kind = float(std), kind

    def __getstate__(self) -> dict:  # rollout workers get the policy pickled
        return {**super().__getstate__(), "std": self.std, "kind": self.kind}

    def act(self, obs: dict) -> np.ndarray:
        out = np.array(super().act(obs), dtype=np.float64)
        for b, (seed, t) in enumerate(zip(obs["seed"], obs["t"], strict=True)):
            draw = int(t) if self.kind == "step" else int(t) // HOLD
            rng = np.random.default_rng([int(seed), draw, 7])
            out[b, ARM_JOINT_IDX] += self.std * rng.standard_normal(len(ARM_JOINT_IDX))
        return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--task", default="insertion")
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--stds", default="0,0.005,0.01,0.02", help="comma-separated noise stds (rad)")
    p.add_argument("--kinds", default="step,chunk")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", type=Path, help="JSON (default benchmarks/results/expert_noise_<task>.json)")
    args = p.parse_args()
    try:
        stds = [float(s) for s in args.stds.split(",")]
    except ValueError:
        raise SystemExit(f"--stds must be comma-separated numbers, got {args.stds!r}") from None
    kinds = args.kinds.split(",")
    if any(k not in ("step", "chunk") for k in kinds) or any(not (s >= 0 and np.isfinite(s)) for s in stds) or args.episodes < 1:
        raise SystemExit("--kinds takes step and/or chunk, --stds finite values >= 0, --episodes >= 1")
    from bikc.plugins import load_builtins

    load_builtins()
    task = {"name": args.task, "cameras": []}
    seeds = [900_000_000 + i for i in range(args.episodes)]
    rows = []
    print("| noise | std (rad) | " + "stages (%) | drop rate (%) | action_step_rad | minutes |")
    print("|---|---|---|---|---|---|")
    for kind in kinds:
        for std in stds:
            tic = time.time()
            spec = RolloutSpec(task=task, seeds=seeds, workers=args.workers, setup=load_builtins)
            s = evaluate(NoisyExpert(task, std, kind), spec)["summary"]
            row = {"kind": kind, "std": std, "cumulative": s["cumulative"], "drop_rate": s["drop_rate"],
                   "action_step_rad": s["action_step_rad"], "episodes": s["n"], "seconds": time.time() - tic}
            rows.append(row)
            stages = " / ".join(f"{100 * v:.0f}" for v in s["cumulative"].values())
            print(f"| {kind} | {std:g} | {stages} | {100 * s['drop_rate']:.0f} | {s['action_step_rad']:.4f} | {row['seconds'] / 60:.1f} |",
                  flush=True)
    out = args.out or Path(__file__).resolve().parent / "results" / f"expert_noise_{args.task}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".json.tmp")
    tmp.write_text(json.dumps({"task": args.task, "seeds": [seeds[0], seeds[-1]], "stages": list(rows[0]["cumulative"]),
                               "rows": rows}, indent=1))
    tmp.replace(out)
    print(f"results: {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
