"""Record scripted demonstrations of a simulated task into webdataset shards.

Example:
  python tools/record_demos.py --task transfer_cube --episodes 50 --cameras top --resolution 240x320 \\
      --out data/transfer_cube --workers 2

A rerun with the same --out and settings resumes an interrupted recording; a non-empty folder that
holds something else is refused unless --overwrite is given.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from bikc.cli.common import console_script, setup_logging


def parse_resolution(text: str) -> list[int]:
    try:
        h, w = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"resolution must look like HEIGHTxWIDTH (e.g. 240x320), got '{text}'") from None
    if min(h, w) < 8:
        raise argparse.ArgumentTypeError(f"resolution {text}: height and width must be >= 8")
    return [h, w]


def parse_cameras(text: str) -> list[str]:
    return [c for c in text.split(",") if c] if text not in ("", "none") else []


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], epilog=__doc__.split("\n\n", 1)[1],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", required=True, help="registered task name (transfer_cube, insertion)")
    p.add_argument("--episodes", type=int, default=50, help="successful demonstrations to keep (default 50)")
    p.add_argument("--cameras", type=parse_cameras, default=["top"], help="comma-separated cameras, or 'none' (default top)")
    p.add_argument("--resolution", type=parse_resolution, default=[240, 320], help="HEIGHTxWIDTH (default 240x320)")
    p.add_argument("--render-quality", choices=["fast", "full"], default="fast", help="fast: no shadows/multisampling")
    p.add_argument("--noise", type=float, default=0.0, help="std (m) of expert waypoint jitter for diversity (default 0)")
    p.add_argument("--dart", type=float, default=0.0,
                   help="std (rad) of a smooth offset on the arm targets the expert executes; the recorded actions stay the expert's (default 0)")
    p.add_argument("--dart-steps", type=int, default=10, help="correlation time of the --dart offset, in control steps (default 10)")
    p.add_argument("--episodes-per-shard", type=int, default=10)
    p.add_argument("--jpeg-quality", type=int, default=90)
    p.add_argument("--workers", type=int, default=1, help="worker processes (spawned; each builds its own env)")
    p.add_argument("--out", type=Path, required=True, help="output folder (created)")
    p.add_argument("--overwrite", action="store_true", help="replace the shards of a non-empty --out")
    args = p.parse_args()
    setup_logging()

    from bikc.plugins import load_builtins
    from bikc.progress import progress_bar

    load_builtins()
    from bikc.data.record import RecordSpec, record_dataset
    from bikc.errors import ConfigError
    from bikc.registry import TASKS

    if args.episodes < 1 or args.episodes_per_shard < 1 or args.workers < 1:
        raise ConfigError("--episodes, --episodes-per-shard and --workers must be >= 1")
    if not (0 <= args.dart < float("inf")) or not (0 <= args.noise < float("inf")) or args.dart_steps < 1:
        raise ConfigError(f"--dart and --noise must be finite and >= 0, --dart-steps >= 1; got {args.dart} / {args.noise} / {args.dart_steps}")
    task = {"name": args.task, "cameras": args.cameras, "resolution": args.resolution, "render_quality": args.render_quality}
    TASKS.validate(task, where="--task")  # fail on a bad name or camera before spawning anything
    spec = RecordSpec(task=task, episodes=args.episodes, episodes_per_shard=args.episodes_per_shard,
                      noise=args.noise, dart=args.dart, dart_steps=args.dart_steps, jpeg_quality=args.jpeg_quality, workers=args.workers,
                      setup=load_builtins)
    start = time.time()
    with progress_bar(total=args.episodes, desc=f"recording {args.task}", unit="ep") as bar:
        manifest = record_dataset(spec, args.out, overwrite=args.overwrite, advance=bar.update)
    wall = time.time() - start
    rate = manifest["expert_success_rate"]
    print(
        f"{manifest['episodes']} episodes in {len(manifest['shards'])} shards -> {args.out} "
        f"({wall:.1f} s; expert success {rate:.1%} over {manifest['expert_attempts']} attempts)"
    )
    return 0

cli = console_script(main)


if __name__ == "__main__":
    cli()
