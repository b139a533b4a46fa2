"""Evaluate trained checkpoints in closed loop and print the results table.

Examples:
  python tools/eval.py --run runs/transfer_cube/bikc_plus/20261214-160000
  python tools/eval.py --run runs/transfer_cube/cp/20261214-160000 evaluate.episodes=20 evaluate.seeds=1
  python tools/eval.py --run runs/transfer_cube/act/20261214-160000 evaluate.execution=chunk
  python tools/eval.py --run runs/transfer_cube/cp/20261214-160000 evaluate.seed_offset=5000 evaluate.seeds=3
  python tools/eval.py --run runs/transfer_cube/bikc_plus/20261214-160000 --sampling steps=2
  python tools/eval.py --run runs/transfer_cube/bikc_plus/A --trajectory A/trajectory/checkpoints/last.ckpt --trajectory B/trajectory/checkpoints/last.ckpt
  python tools/eval.py --trajectory path/to/trajectory.ckpt --keypose path/to/keypose.ckpt --config configs/state/bikc_plus.yaml

The run's saved config.yaml supplies the task and the evaluation settings (override them as key=value);
plugins that the config or the checkpoints name are loaded first. Results go to <out>/results.json and
results.md (default <run>/evals/<time>/).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from bikc.cli.common import console_script, plugin_dirs, setup_logging


def main() -> int:
    p = argparse.ArgumentParser(prog="eval.py", description=__doc__.split("\n\n")[0], epilog=__doc__.split("\n\n", 1)[1],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run", type=Path, help="a run folder (its config.yaml and checkpoints)")
    p.add_argument("--config", type=Path, help="a config (with --trajectory): task and evaluation settings")
    p.add_argument("--trajectory", type=Path, action="append", default=[],
                   help="trajectory generator checkpoint (default: the run's; all its members with trajectory.members > 1); "
                        "given twice or more, the generators are deployed as one ensemble, the mean of their chunks (beyond the paper)")
    p.add_argument("--keypose", type=Path, help="keypose predictor checkpoint (hierarchical policies; default: the run's)")
    p.add_argument("--sampling", action="append", default=[], metavar="KEY=VALUE", help="trajectory head sampling setting (repeatable)")
    p.add_argument("--keypose-sampling", action="append", default=[], metavar="KEY=VALUE", help="keypose head sampling setting")
    p.add_argument("--out", type=Path, help="output folder (default <run>/evals/<time>)")
    p.add_argument("--label", help="name of this evaluation in tables (default: the method)")
    p.add_argument("overrides", nargs="*", metavar="KEY=VALUE", help="overrides of the config (evaluate.*, trajectory.n_action_steps, task.*)")
    args = p.parse_intermixed_args()  # key=value overrides may come before or after the options
    if (args.run is None) == (args.config is None):
        p.error("give --run RUN_FOLDER, or --config CONFIG with --trajectory CKPT")
    setup_logging()
    import json

    from omegaconf import OmegaConf

    from bikc.config import apply_overrides, load_config, raw_plugins, read_config
    from bikc.errors import BikcError
    from bikc.files import atomic_write_text
    from bikc.pipeline import evaluate_run, member_checkpoints
    from bikc.plugins import load_plugins
    from bikc.policy.load import checkpoint_plugins, find_checkpoint
    from bikc.results import TABLE_NOTE, markdown_table

    config = args.config or args.run / "config.yaml"
    overrides = list(args.overrides)
    modules, dirs = raw_plugins(config, overrides)
    traj, kp = args.trajectory, args.keypose
    if args.run is not None:
        # evaluate.checkpoint=best on the command line counts before the config is validated
        raw = apply_overrides(read_config(config), overrides)
        which = OmegaConf.select(raw, "evaluate.checkpoint", default="last")
        members = OmegaConf.select(raw, "trajectory.members", default=1)  # > 1: the run's ensemble, every member
        traj = traj or member_checkpoints(args.run, int(members), which)
        if kp is None and (args.run / "keypose_predictor").is_dir():
            kp = find_checkpoint(args.run / "keypose_predictor", which)
    if not traj:
        raise BikcError("give --trajectory CKPT (or --run RUN_FOLDER)")
    ckpt_mods = [m for t in traj for m in checkpoint_plugins(t)] + (checkpoint_plugins(kp) if kp else [])
    load_plugins(plugin_dirs(dirs), list(dict.fromkeys([*modules, *ckpt_mods])))
    cfg = load_config(config, overrides)
    out = args.out or (args.run / "evals" if args.run else Path("runs") / "evals") / time.strftime("%Y%m%d-%H%M%S")
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    label = args.label or cfg.method
    try:
        results = evaluate_run(cfg, out, traj, kp, run_dir=args.run, label=label,
                               sampling=args.sampling, keypose_sampling=args.keypose_sampling)
    except BaseException:
        if created and not any(out.iterdir()):  # nothing evaluated: leave no empty results folder behind
            out.rmdir()
        raise
    table = markdown_table([{"method": label, "results": results}])
    atomic_write_text(out / "results.md", f"# {label} on {cfg.task.name}\n\n" + table + "\n" + TABLE_NOTE)
    print(table, end="")
    print(f"results: {out / 'results.json'}")
    agg = results["aggregate"]
    print(json.dumps({"overall": agg["overall"]["mean"], "latency_ms": agg["latency_ms"]["mean"],
                      "action_step_rad": agg.get("action_step_rad", {}).get("mean"),
                      "drop_rate": agg.get("drop_rate", {}).get("mean")}))
    return 0

cli = console_script(main)


if __name__ == "__main__":
    cli()
