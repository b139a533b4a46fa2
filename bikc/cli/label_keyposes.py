"""Label a dataset with bimanual keyposes and coordination modes (a sidecar beside the shards).

Examples:
  python tools/label_keyposes.py --data data/transfer_cube --identifier sim_contact --merge coordination
  python tools/label_keyposes.py --data data/transfer_cube --identifier gripper --merge union
  python tools/label_keyposes.py --data data/my_task --preset configs/keyposes/insertion.yaml min_gap=15

Thresholds come from --preset (default: configs/keyposes/<task>.yaml for the dataset's task); any
setting of the keyposes section can be overridden as key=value.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from bikc.cli.common import REPO, console_script, plugin_dirs, setup_logging


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], epilog=__doc__.split("\n\n", 1)[1],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", type=Path, required=True, help="dataset folder (with manifest.json)")
    p.add_argument("--identifier", help="coordination-mode identifier (sim_contact, vlm, gripper, ...)")
    p.add_argument("--merge", help="merge strategy (coordination, union)")
    p.add_argument("--preset", type=Path, help="keyposes settings YAML (default configs/keyposes/<task>.yaml)")
    p.add_argument("--name", help="sidecar name (default <identifier>-<merge>)")
    p.add_argument("overrides", nargs="*", metavar="KEY=VALUE", help="overrides of the keyposes settings")
    args = p.parse_args()
    setup_logging()
    from bikc.data.shards import read_manifest
    from bikc.keyposes.label import label_dataset, load_preset
    from bikc.plugins import load_plugins
    from bikc.progress import progress_bar

    load_plugins(plugin_dirs())
    manifest = read_manifest(args.data)
    extra = [f"identifier={{name: {args.identifier}}}"] if args.identifier else []
    extra += [f"merge={{name: {args.merge}}}"] if args.merge else []
    extra += [f"name={args.name}"] if args.name else []
    section = load_preset(args.preset, manifest.get("task"), [*extra, *args.overrides], REPO)
    with progress_bar(total=manifest["episodes"], desc="labelling", unit="ep") as bar:
        path, s = label_dataset(args.data, section, advance=bar.update)
    print(f"keyposes per episode: min {s['keyposes_min']} / mean {s['keyposes_mean']:.1f} / max {s['keyposes_max']}")
    print(f"steps in coordination: {100 * s['coordination_fraction']:.1f}%")
    print(f"episodes with warnings: {s['episodes_with_warnings']} of {s['episodes']}")
    import json

    labels = json.loads(path.read_text())["episodes"]
    for key, v in labels.items():
        for w in v["warnings"]:
            print(f"  warning: {key}: {w}")
    print(f"wrote {path}")
    return 0

cli = console_script(main)


if __name__ == "__main__":
    cli()
