"""Score a coordination-mode identifier against sim_contact on recorded sim demonstrations: per-step
agreement of the coordination labels, and precision / recall / F1 of the coordination steps.

Example:
  python tools/score_identifier.py --data data/transfer_cube --identifier gripper
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from bikc.cli.common import REPO, console_script, plugin_dirs, setup_logging


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], epilog=__doc__.split("\n\n", 1)[1],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", type=Path, required=True)
    p.add_argument("--identifier", required=True, help="identifier to score (gripper, vlm, ...)")
    p.add_argument("--preset", type=Path, help="keyposes settings YAML (default configs/keyposes/<task>.yaml)")
    p.add_argument("--per-episode", action="store_true", help="print every episode's scores")
    p.add_argument("overrides", nargs="*", metavar="KEY=VALUE", help="overrides, e.g. identifier.same_object_distance=0.1")
    args = p.parse_args()
    setup_logging()
    from bikc.data.shards import read_manifest
    from bikc.keyposes.label import load_preset
    from bikc.keyposes.score import score_identifier
    from bikc.plugins import load_plugins
    from bikc.progress import progress_bar

    load_plugins(plugin_dirs())
    manifest = read_manifest(args.data)
    section = load_preset(args.preset, manifest.get("task"), [f"identifier={{name: {args.identifier}}}", *args.overrides], REPO)
    with progress_bar(total=manifest["episodes"], desc=f"scoring {args.identifier}", unit="ep") as bar:
        result = score_identifier(args.data, section, advance=bar.update)
    if args.per_episode:
        for key, s in result["per_episode"].items():
            print(f"{key}: " + ", ".join(f"{k} {v:.3f}" for k, v in s.items()))
    print(json.dumps({k: v for k, v in result.items() if k != "per_episode"}))
    return 0

cli = console_script(main)


if __name__ == "__main__":
    cli()
