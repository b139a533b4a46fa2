"""Import ALOHA / ACT-format HDF5 episodes into bikc episode shards (or export shards back).

Examples:
  python tools/import_aloha.py --src ~/aloha_data/pick_cup --out data/pick_cup
  python tools/import_aloha.py --src ~/aloha_data/pick_cup --out data/pick_cup --cameras cam_high,cam_left_wrist
  python tools/import_aloha.py --src ~/aloha_data/cup_insertion --out data/cup_insertion --task aloha_real --resize 120x160
  python tools/import_aloha.py --src ~/act/sim_transfer_cube_scripted --out data/act_transfer --task transfer_cube
  python tools/import_aloha.py --export --src data/transfer_cube --out /tmp/act_format [--compress]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from bikc.cli.common import console_script, setup_logging
from bikc.cli.record_demos import parse_resolution


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], epilog=__doc__.split("\n\n", 1)[1],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--src", type=Path, required=True, help="folder of episode_*.hdf5 files (or, with --export, a bikc dataset)")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--cameras", default="", help="comma-separated cameras to import (default: all in the files)")
    p.add_argument("--task", default=None,
                   help="the task the episodes show: a sim task (transfer_cube, insertion: its keypose presets and "
                        "evaluation apply) or a name for a real one (default: the files' task attribute, else 'aloha')")
    p.add_argument("--resize", type=parse_resolution, default=None,
                   help="HEIGHTxWIDTH: scale every frame to this size (e.g. 120x160 for the real rig's 480x640 cameras)")
    p.add_argument("--episodes-per-shard", type=int, default=10)
    p.add_argument("--overwrite", action="store_true", help="replace the shards of a non-empty --out")
    p.add_argument("--export", action="store_true", help="write a bikc dataset back out as ALOHA HDF5 files")
    p.add_argument("--compress", action="store_true", help="with --export: JPEG rows padded as ALOHA's recorder does")
    args = p.parse_args()
    setup_logging()
    from bikc.data.aloha_hdf5 import export_aloha, find_episode_files, import_aloha
    from bikc.data.imports import describe_import
    from bikc.progress import progress_bar

    if args.export:
        from bikc.data.shards import read_manifest

        total = read_manifest(args.src)["episodes"]
        with progress_bar(total=total, desc="exporting", unit="ep") as bar:
            paths = export_aloha(args.src, args.out, compress=args.compress, advance=bar.update)
        print(f"{len(paths)} episodes -> {args.out}")
        return 0
    cameras = [c for c in args.cameras.split(",") if c] or None
    files = find_episode_files(args.src)
    with progress_bar(total=len(files), desc="importing", unit="ep") as bar:
        manifest = import_aloha(args.src, args.out, cameras, args.episodes_per_shard, args.overwrite, advance=bar.update,
                                task=args.task, resize=args.resize)
    print(f"{describe_import(manifest)} in {len(manifest['shards'])} shards -> {args.out}")
    return 0

cli = console_script(main)


if __name__ == "__main__":
    cli()
