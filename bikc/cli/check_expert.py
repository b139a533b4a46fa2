"""Measure the scripted experts' success rate on a task: in the end-effector rollout and in the joint
replay that demonstrations are recorded from. Run it after changing the MuJoCo pins (docs/architecture.md,
"MuJoCo pins and expert success").

Example:
  python tools/check_expert.py --task transfer_cube --seeds 100 --workers 2
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import time

from bikc.cli.common import console_script, setup_logging

_STATE: dict = {}


def _init(task: str, noise: float, revision: int | None = None) -> None:
    try:  # an exception escaping a pool initializer makes the pool respawn workers forever
        import bikc.builtins  # noqa: F401
        from bikc.envs.experts import EndEffectorSim
        from bikc.registry import TASKS

        env = TASKS.build({"name": task, "cameras": [], "expert_revision": revision})
        _STATE.update(env=env, ee=EndEffectorSim(type(env)), noise=noise)
    except Exception as err:  # noqa: BLE001
        _STATE["error"] = err


def _job(seed: int) -> tuple[int, bool, bool]:
    from bikc.envs.experts import check_seed

    if "error" in _STATE:
        raise _STATE["error"]
    ee_ok, joint_ok = check_seed(_STATE["env"], seed, _STATE["ee"], _STATE["noise"])
    return seed, ee_ok, joint_ok


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], epilog=__doc__.split("\n\n", 1)[1],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", required=True)
    p.add_argument("--seeds", type=int, default=100, help="seeds 0..N-1 (demo seed range)")
    p.add_argument("--noise", type=float, default=0.0)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--expert-revision", type=int, default=None, help="the expert's revision (task.expert_revision; default: the task's default)")
    args = p.parse_args()
    setup_logging()
    import mujoco

    import bikc.builtins  # noqa: F401
    from bikc.progress import progress_bar
    from bikc.registry import TASKS

    revision = TASKS.get(args.task, where="--task").cls.resolve_expert_revision(args.expert_revision)
    start = time.time()
    ctx = mp.get_context("spawn")
    with ctx.Pool(args.workers, initializer=_init, initargs=(args.task, args.noise, revision)) as pool:
        rows = []
        with progress_bar(total=args.seeds, desc=f"expert {args.task}", unit="seed") as bar:
            for row in pool.imap(_job, range(args.seeds)):
                rows.append(row)
                bar.update()
    ee = sum(r[1] for r in rows)
    joint = sum(r[2] for r in rows)
    report = {
        "task": args.task,
        "mujoco": mujoco.__version__,
        "seeds": args.seeds,
        "noise": args.noise,
        "expert_revision": revision,
        "ee_success": ee / args.seeds,
        "joint_replay_success": joint / args.seeds,
        "joint_replay_failures": [r[0] for r in rows if not r[2]],
        "seconds": round(time.time() - start, 1),
    }
    print(json.dumps(report))
    return 0

cli = console_script(main)


if __name__ == "__main__":
    cli()
