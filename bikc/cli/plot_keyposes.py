"""Plot keypose labels: one PNG per episode (joint trajectories with keypose markers, coordination
intervals shaded, the contact timeline, and camera frames at the keyposes).

Example:
  python tools/plot_keyposes.py --data data/transfer_cube --labels sim_contact-coordination --episodes 3
"""

from __future__ import annotations

import argparse
from pathlib import Path

from bikc.cli.common import console_script, setup_logging


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], epilog=__doc__.split("\n\n", 1)[1],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", type=Path, required=True)
    p.add_argument("--labels", default="sim_contact-coordination", help="sidecar name (keyposes/<name>.json)")
    p.add_argument("--episodes", type=int, default=3, help="plot the first N episodes (0: all)")
    p.add_argument("--camera", help="camera for the frame strip (default: the first)")
    p.add_argument("--out", type=Path, help="output folder (default <data>/keyposes/plots/<labels>)")
    args = p.parse_args()
    setup_logging()
    from bikc.data.shards import read_episodes
    from bikc.data.sidecar import read_sidecar
    from bikc.keyposes.plot import plot_episode

    labels = read_sidecar(args.data, args.labels)["episodes"]
    out = args.out or args.data / "keyposes" / "plots" / args.labels
    n = 0
    for ep in read_episodes(args.data):
        if args.episodes and n >= args.episodes:
            break
        if ep.key not in labels:
            continue
        print(plot_episode(ep, labels[ep.key], out / f"{ep.key}.png", args.camera))
        n += 1
    return 0

cli = console_script(main)


if __name__ == "__main__":
    cli()
