#!/usr/bin/env python
"""Simulator throughput: env steps/s without and with rendering, and demonstrations recorded per minute
with 1 and 2 workers. Prints one JSON object. Figures are from one run on a shared machine: compare
ratios within a run, not absolute numbers across runs.

  python benchmarks/sim_throughput.py [--task transfer_cube] [--steps 100] [--demos 4]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time

import numpy as np


def steps_per_second(task: str, steps: int, cameras: list[str], resolution: list[int], quality: str) -> float:
    from bikc.registry import TASKS

    env = TASKS.build({"name": task, "cameras": cameras, "resolution": resolution, "render_quality": quality})
    obs = env.reset(0)
    hold = obs["qpos"].astype(np.float64)
    env.step(hold)  # warm-up (first render creates the GL context)
    start = time.perf_counter()
    for _ in range(steps):
        env.step(hold)
    rate = steps / (time.perf_counter() - start)
    env.close()
    return rate


def demos_per_minute(task: str, demos: int, workers: int) -> float:
    from bikc.data.record import RecordSpec, record_dataset
    from bikc.plugins import load_builtins

    spec = RecordSpec(task={"name": task, "cameras": ["top"], "resolution": [240, 320]}, episodes=demos,
                      episodes_per_shard=demos, workers=workers, setup=load_builtins)
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        record_dataset(spec, os.path.join(tmp, "d"))
        return demos / (time.perf_counter() - start) * 60.0


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--task", default="transfer_cube")
    p.add_argument("--steps", type=int, default=100)
    p.add_argument("--demos", type=int, default=4)
    args = p.parse_args()
    import mujoco

    import bikc.builtins  # noqa: F401

    out: dict = {
        "task": args.task,
        "mujoco": mujoco.__version__,
        "machine": f"{platform.machine()}, {os.cpu_count()} cores",
        "MUJOCO_GL": os.environ.get("MUJOCO_GL"),
    }
    out["steps_per_s_no_render"] = round(steps_per_second(args.task, args.steps * 4, [], [240, 320], "fast"), 1)
    for quality in ("fast", "full"):
        for res in ([120, 160], [240, 320], [480, 640]):
            rate = steps_per_second(args.task, args.steps, ["top"], res, quality)
            key = f"render_{quality}_{res[0]}x{res[1]}"
            out[f"steps_per_s_{key}"] = round(rate, 1)
            out[f"ms_per_frame_{key}"] = round(1000.0 / rate - 1000.0 / out["steps_per_s_no_render"], 1)
    for workers in (1, 2):
        out[f"demos_per_min_{workers}_workers_240x320_top"] = round(demos_per_minute(args.task, args.demos, workers), 2)
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
