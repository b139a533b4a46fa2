"""Run the bikc pipeline a config names: record demos, label keyposes, fit, evaluate, report.

Examples:
  python tools/fit.py --config configs/bikc_plus.yaml
  python tools/fit.py --config configs/bikc_plus.yaml seed=1 trajectory.horizon=8
  python tools/fit.py --config configs/bikc_plus.yaml trajectory.head=@configs/head/ddpm.yaml
  python tools/fit.py --list            # every registered component with its config fields
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from bikc.cli.common import console_script, plugin_dirs, setup_logging


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        prog="fit.py",
        description=__doc__.split("\n\n")[0],
        epilog=__doc__.split("\n\n", 1)[1],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--config", type=Path, help="the run config (YAML), e.g. configs/bikc_plus.yaml")
    p.add_argument(
        "overrides",
        nargs="*",
        metavar="KEY=VALUE",
        help="overrides: key.sub=value (value parsed as YAML), or key=@fragment.yaml to replace a whole node",
    )
    p.add_argument("--force", action="append", default=[], metavar="STAGE", help="redo STAGE even if its output exists (repeatable)")
    p.add_argument("--print-config", action="store_true", help="validate, print the resolved config and exit")
    p.add_argument("--list", action="store_true", help="print every registered component and exit")
    p.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    args = p.parse_intermixed_args(argv)  # options may come after the overrides
    if not args.list and args.config is None:
        p.error("--config is required (e.g. --config configs/bikc_plus.yaml), or use --list")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    setup_logging(args.verbose)
    from omegaconf import OmegaConf

    from bikc.config import load_config, raw_plugins
    from bikc.pipeline import run_stages
    from bikc.plugins import load_plugins
    from bikc.registry import describe

    if args.list:
        load_plugins(plugin_dirs())
        print(describe(), end="")
        return 0
    modules, dirs = raw_plugins(args.config, args.overrides)
    loaded = load_plugins(plugin_dirs(dirs), modules)
    if loaded:
        logging.getLogger("bikc").info("plugins loaded: %s", ", ".join(loaded))
    cfg = load_config(args.config, args.overrides)
    if args.print_config:
        print(OmegaConf.to_yaml(cfg), end="")
        return 0
    run_dir = run_stages(cfg, force=set(args.force))
    print(f"done: {run_dir}")
    return 0

cli = console_script(main)


if __name__ == "__main__":
    cli()
