"""Import a local LeRobot dataset (v3.0 or v2.1) into bikc episode shards, or export shards as one.

Examples:
  python tools/import_lerobot.py --src ~/lerobot/aloha_sim_transfer_cube_scripted --out data/lr_transfer --task transfer_cube
  python tools/import_lerobot.py --src ~/lerobot/aloha_static_coffee --out data/coffee --cameras cam_high,cam_left_wrist
  python tools/import_lerobot.py --export --src data/transfer_cube --out /tmp/lerobot_transfer [--version v2.1]

A dataset from the Hugging Face Hub is read from a local copy (e.g. `huggingface-cli download --repo-type
dataset lerobot/aloha_sim_transfer_cube_scripted --local-dir ~/lerobot/aloha_sim_transfer_cube_scripted`).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from bikc.cli.common import console_script, setup_logging


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog="\n".join(__doc__.splitlines()[1:]),
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--src", type=Path, required=True, help="a local LeRobot dataset folder (or, with --export, a bikc dataset)")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--cameras", default="", help="comma-separated cameras to import, without 'observation.images.' "
                                                 "(default: every video feature)")
    p.add_argument("--task", default=None, help="the task the episodes show: a sim task (transfer_cube, insertion) or a "
                                                "name for a real one (default: 'lerobot')")
    p.add_argument("--episodes-per-shard", type=int, default=10)
    p.add_argument("--overwrite", action="store_true", help="replace the shards of a non-empty --out")
    p.add_argument("--export", action="store_true", help="write a bikc dataset out as a LeRobot dataset")
    p.add_argument("--version", default="v3.0", choices=["v3.0", "v2.1"], help="with --export: the codebase version")
    p.add_argument("--episodes-per-file", type=int, default=50, help="with --export (v3.0): episodes per parquet/mp4 file")
    p.add_argument("--chunks-size", type=int, default=1000, help="with --export: files per chunk folder")
    args = p.parse_args()
    setup_logging()
    from bikc.data.imports import describe_import
    from bikc.data.lerobot import export_lerobot, import_lerobot, read_info
    from bikc.progress import progress_bar

    if args.export:
        from bikc.data.shards import read_manifest

        total = read_manifest(args.src)["episodes"]
        with progress_bar(total=total, desc="exporting", unit="ep") as bar:
            export_lerobot(args.src, args.out, version=args.version, episodes_per_file=args.episodes_per_file,
                           chunks_size=args.chunks_size, advance=bar.update)
        print(f"{total} episodes -> LeRobot {args.version} dataset {args.out}")
        return 0
    info = read_info(args.src)
    cameras = [c for c in args.cameras.split(",") if c] or None
    with progress_bar(total=info.get("total_episodes"), desc="importing", unit="ep") as bar:
        manifest = import_lerobot(args.src, args.out, cameras, args.episodes_per_shard, args.overwrite, task=args.task,
                                  advance=bar.update)
    print(f"{describe_import(manifest)} from LeRobot {manifest['lerobot_version']} -> {args.out}")
    return 0


cli = console_script(main)


if __name__ == "__main__":
    cli()
