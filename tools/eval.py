#!/usr/bin/env python
"""Evaluate trained checkpoints in closed loop and print the results table.

Examples:
  python tools/eval.py --run runs/transfer_cube/bikc_plus/20261214-160000
  python tools/eval.py --run runs/transfer_cube/cp/20261214-160000 evaluate.episodes=20 evaluate.seeds=1
  python tools/eval.py --run runs/transfer_cube/act/20261214-160000 evaluate.execution=chunk
  python tools/eval.py --run runs/transfer_cube/cp/20261214-160000 evaluate.seed_offset=5000 evaluate.seeds=3
  python tools/eval.py --run runs/transfer_cube/bikc_plus/20261214-160000 --sampling steps=2
  python tools/eval.py --trajectory path/to/trajectory.ckpt --keypose path/to/keypose.ckpt --config configs/state/bikc_plus.yaml

The run's saved config.yaml supplies the task and the evaluation settings (override them as key=value);
plugins that the config or the checkpoints name are loaded first. Results go to <out>/results.json and
results.md (default <run>/evals/<time>/).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import plugin_dirs, run_main, setup_logging  # noqa: E402


def parse_value(text: str):
    import yaml

    return yaml.safe_load(text)


def set_sampling(module, assignments: list[str], where: str) -> None:
    """Change sampling settings of a loaded head (e.g. a flow head's ``steps``) without retraining."""
    import dataclasses

    from bikc.errors import ConfigError

    head = module.head
    cfg = getattr(head, "cfg", None)
    for text in assignments:
        if "=" not in text:
            raise ConfigError(f"--{where} '{text}' must look like key=value")
        key, raw = text.split("=", 1)
        if cfg is None or not dataclasses.is_dataclass(cfg) or key not in {f.name for f in dataclasses.fields(cfg)}:
            known = [f.name for f in dataclasses.fields(cfg)] if cfg is not None and dataclasses.is_dataclass(cfg) else []
            raise ConfigError(f"--{where} {key}: the {type(head).__name__} has no setting '{key}' (settings: {', '.join(known)})")
        value = parse_value(raw)
        try:
            new = dataclasses.replace(cfg, **{key: value})  # re-runs the config's own checks
        except (TypeError, ValueError) as err:
            raise ConfigError(f"--{where} {key}={raw}: {err}") from None
        head.cfg = cfg = new
        if hasattr(head, "configure_sampling"):
            head.configure_sampling()


def main() -> int:
    p = argparse.ArgumentParser(prog="eval.py", description=__doc__.split("\n\n")[0], epilog=__doc__.split("\n\n", 1)[1],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run", type=Path, help="a run folder (its config.yaml and checkpoints)")
    p.add_argument("--config", type=Path, help="a config (with --trajectory): task and evaluation settings")
    p.add_argument("--trajectory", type=Path, help="trajectory generator checkpoint (default: the run's)")
    p.add_argument("--keypose", type=Path, help="keypose predictor checkpoint (hierarchical policies; default: the run's)")
    p.add_argument("--sampling", action="append", default=[], metavar="KEY=VALUE", help="trajectory head sampling setting (repeatable)")
    p.add_argument("--keypose-sampling", action="append", default=[], metavar="KEY=VALUE", help="keypose head sampling setting")
    p.add_argument("--out", type=Path, help="output folder (default <run>/evals/<time>)")
    p.add_argument("--label", help="name of this evaluation in tables (default: the method)")
    p.add_argument("overrides", nargs="*", metavar="KEY=VALUE", help="overrides of the config (evaluate.*, trajectory.n_action_steps, task.*)")
    args = p.parse_args()
    if (args.run is None) == (args.config is None):
        p.error("give --run RUN_FOLDER, or --config CONFIG with --trajectory CKPT")
    setup_logging()
    import json

    from tqdm import tqdm

    from bikc.config import load_config, raw_plugins
    from bikc.data.shards import read_manifest
    from bikc.errors import BikcError
    from bikc.files import atomic_write_text
    from bikc.pipeline import dataset_dir
    from bikc.plugins import PluginSet, load_plugins
    from bikc.policy.load import build_policy, checkpoint_plugins, find_checkpoint
    from bikc.registry import to_container
    from bikc.results import TABLE_NOTE, evaluate_blocks, markdown_table, write_results

    config = args.config or args.run / "config.yaml"
    ev_over = list(args.overrides)
    modules, dirs = raw_plugins(config, ev_over)
    cfg_pre = None
    traj = args.trajectory
    kp = args.keypose
    if args.run is not None:
        from omegaconf import OmegaConf

        from bikc.config import apply_overrides, read_yaml

        cfg_pre = apply_overrides(read_yaml(config), ev_over)  # evaluate.checkpoint=best on the command line counts
        which = OmegaConf.select(cfg_pre, "evaluate.checkpoint", default="last")
        traj = traj or find_checkpoint(args.run / "trajectory", which)
        if kp is None and (args.run / "keypose_predictor").is_dir():
            kp = find_checkpoint(args.run / "keypose_predictor", which)
    if traj is None:
        raise BikcError("give --trajectory CKPT (or --run RUN_FOLDER)")
    ckpt_mods = checkpoint_plugins(traj) + (checkpoint_plugins(kp) if kp else [])
    load_plugins(plugin_dirs(dirs), list(dict.fromkeys([*modules, *ckpt_mods])))
    cfg = load_config(config, ev_over)
    ev = to_container(cfg.evaluate)
    policy = build_policy(ev, traj, kp, n_action_steps=cfg.trajectory.n_action_steps, seed=cfg.seed)
    set_sampling(policy.generator, args.sampling, "sampling")
    if args.keypose_sampling:
        if not hasattr(policy, "predictor"):
            raise BikcError("--keypose-sampling: this policy has no keypose predictor")
        set_sampling(policy.predictor, args.keypose_sampling, "keypose-sampling")
    out = args.out or (args.run or Path("runs") / "evals") / "evals" / time.strftime("%Y%m%d-%H%M%S")
    out.mkdir(parents=True, exist_ok=True)
    folder = dataset_dir(cfg)
    manifest = read_manifest(folder) if (folder / "manifest.json").is_file() else None
    start = time.time()
    with tqdm(total=ev["episodes"] * ev["seeds"], desc="evaluate", unit="rollout") as bar:
        results = evaluate_blocks(policy, to_container(cfg.task), ev, out / "videos", manifest,
                                  setup=PluginSet(tuple(str(d) for d in plugin_dirs(dirs)), tuple(dict.fromkeys([*modules, *ckpt_mods]))),
                                  advance=bar.update)
    label = args.label or cfg.method
    results.update({"method": label, "run": str(args.run or ""), "checkpoint_step": policy.generator.checkpoint_step, "seed": int(cfg.seed),
                    "checkpoint": ev["checkpoint"],
                    "checkpoints": {"trajectory": str(traj), "keypose_predictor": str(kp) if kp else None},
                    "sampling": {"trajectory": args.sampling, "keypose": args.keypose_sampling}, "evaluate": ev,
                    "nfe": getattr(policy.generator.head, "nfe", None), "eval_seconds": time.time() - start})
    write_results(out, results)
    table = markdown_table([{"method": label, "results": results}])
    atomic_write_text(out / "results.md", f"# {label} on {cfg.task.name}\n\n" + table + "\n" + TABLE_NOTE)
    print(table, end="")
    print(f"results: {out / 'results.json'}")
    print(json.dumps({"overall": results["aggregate"]["overall"]["mean"], "latency_ms": results["aggregate"]["latency_ms"]["mean"]}))
    return 0


if __name__ == "__main__":
    run_main(main)
