#!/usr/bin/env python
"""Where a task's scripted expert holds the objects it lifts, and how often it succeeds from each hold.

Usage: python benchmarks/expert_holds.py --dataset data/insertion_state_dart0.01x10 [--attempts 150]
       [--out benchmarks/results/expert_holds_insertion.json]

Records the expert on ``--attempts`` seeds from 8 x 10^8 (neither demonstration, tuning nor evaluation seeds)
with the dataset's own recording settings (its manifest's DART offsets and expert noise), failures kept, and
measures each lifted object's hold as ``tools/diagnose.py --rollouts`` does for a policy: how far the object's
centre hangs below the gripper's fingers over the first 25 steps of the lift. Prints the dataset's own
demonstrations' 10-90% range of that hold and the expert's success closer than, within and farther than it,
the yardstick for a policy's figures from ``tools/diagnose.py --rollouts``. Nothing is trained; 150 attempts
take about 2 minutes on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

SEED_BASE = 800_000_000


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--dataset", type=Path, required=True, help="a recorded dataset folder (its manifest.json names the task)")
    p.add_argument("--attempts", type=int, default=150, help="expert attempts (default 150)")
    p.add_argument("--out", type=Path, help="also write the figures as JSON here")
    args = p.parse_args()
    from bikc.data.record import record_episode
    from bikc.data.shards import read_episodes
    from bikc.diagnose import demonstration_holds, holds_against_demonstrations
    from bikc.envs.runner import object_names
    from bikc.errors import BikcError
    from bikc.plugins import load_builtins
    from bikc.progress import progress_bar
    from bikc.registry import TASKS

    manifest_path = args.dataset / "manifest.json"
    if not manifest_path.is_file():
        raise SystemExit(f"{args.dataset}: no manifest.json (not a recorded dataset folder)")
    if args.attempts < 1:
        raise SystemExit(f"--attempts must be >= 1, got {args.attempts}")
    spec = json.loads(manifest_path.read_text()).get("spec") or {}
    task = dict(spec.get("task") or {})
    if "name" not in task:
        raise SystemExit(f"{manifest_path}: its spec names no task")
    load_builtins()
    try:
        env = TASKS.build(task | {"cameras": []}, where="task")
    except BikcError as e:
        raise SystemExit(str(e)) from None
    start = time.time()
    try:
        objects = object_names(env, {"object_state": env.object_state()})
        try:
            demos = demonstration_holds(list(read_episodes(args.dataset)), env, objects)
        except BikcError as e:
            raise SystemExit(f"{args.dataset}: {e}") from None
        if not any(demos):
            raise SystemExit(f"{args.dataset}: no demonstration lifts an object, so there is no hold to compare with")
        rows = []
        with progress_bar(total=args.attempts, desc="expert attempts", unit="attempt") as bar:
            for seed in range(SEED_BASE, SEED_BASE + args.attempts):
                ep, ok = record_episode(env, seed, noise=float(spec.get("noise", 0.0)), dart=float(spec.get("dart", 0.0)),
                                        dart_steps=int(spec.get("dart_steps", 10)))
                held = demonstration_holds([ep], env, objects)[0]
                rows.append({"seed": seed, "success": bool(ok), "holds": {k: {"below_fingers_mm": v} for k, v in held.items()}})
                bar.update(1)
    finally:
        env.close()
    bands = holds_against_demonstrations(rows, demos)
    rate = float(np.mean([r["success"] for r in rows]))
    print(f"{task['name']}: the expert succeeds in {sum(r['success'] for r in rows)} of {len(rows)} attempts ({100 * rate:.1f}%; "
          f"seeds from {SEED_BASE}, dart {spec.get('dart', 0.0)}, noise {spec.get('noise', 0.0)}); {time.time() - start:.0f} s")
    print("| object | the demonstrations' hold (10-90%, mm below the fingers) | closer | within | farther |")
    print("|---|---|---|---|---|")
    for name, h in bands.items():
        lo, hi = h["range_mm"]
        cells = [f"{h[b]['successes']} of {h[b]['rollouts']} succeed" for b in ("closer", "within", "farther")]
        print(f"| {name} | {lo:.0f}-{hi:.0f} (median {h['median_mm']:.0f}, {h['demonstrations']} demonstrations) | " + " | ".join(cells) + " |")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"task": task["name"], "dataset": str(args.dataset), "attempts": len(rows),
                                        "success_rate": rate, "bands": bands, "attempts_per_seed": rows}, indent=1) + "\n")
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
