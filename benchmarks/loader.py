#!/usr/bin/env python
"""Image samples per second the DataModule delivers (JPEG decode, history stacking, collate; obs horizon 2;
the crop happens in the encoder, on the training device) with 0 (in-process), 1, 2 and 4 loader workers,
beside the samples per second one training step of the image trajectory generator consumes at batch 64,
and the seconds a new epoch waits for its first batch with and without persistent workers. One run, one
machine: the ratio of the two rates says how many workers a step of a given time needs.

  python benchmarks/loader.py [--episodes 6] [--batches 12] [--workers 0,1,2,4] [--small] [--out FILE]

The dataset is recorded once (Transfer Cube, top camera, 240x320, fast rendering) in --workdir (default
a temp folder). --small: 96x128 frames, a narrow network and fewer batches (a quick check, as the tests
run it); figures to report use the defaults.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import tempfile
import time
from pathlib import Path


def dataset(work: Path, episodes: int, resolution: list[int]) -> Path:
    import bikc.builtins  # noqa: F401
    from bikc.data.record import RecordSpec, record_dataset

    out = work / f"transfer_cube_top_{resolution[0]}x{resolution[1]}"
    task = {"name": "transfer_cube", "cameras": ["top"], "resolution": resolution, "render_quality": "fast"}
    record_dataset(RecordSpec(task=task, episodes=episodes, episodes_per_shard=episodes, workers=1), out)
    return out


def image_datamodule(folder: Path, workers: int, batch_size: int):
    """The top-camera DataModule both measurements read, set up."""
    from bikc.data.datamodule import BikcDataModule, DataSpec

    dm = BikcDataModule(DataSpec(folder=str(folder), cameras=["top"], batch_size=batch_size, num_workers=workers,
                                 val_episodes=1, shuffle_buffer=256))
    dm.setup()
    return dm


def loader_rate(folder: Path, workers: int, batches: int, batch_size: int) -> float:
    """Samples per second over ``batches`` batches, after two warm-up batches (workers started)."""
    dm = image_datamodule(folder, workers, batch_size)
    got, tic = 0, None
    while got < batches:  # the epoch may be shorter than the batches asked: start another
        for i, batch in enumerate(dm.train_dataloader()):
            if tic is None and i == 1:
                tic = time.perf_counter()
            elif tic is not None:
                got += 1
                if got >= batches:
                    break
            assert batch["images"]["top"].shape[0] == batch_size
    return batches * batch_size / (time.perf_counter() - tic)


def restart_seconds(folder: Path, workers: int, batch_size: int, persistent: bool) -> float:
    """Seconds from the start of the second epoch to its first batch: with persistent workers (the
    DataModule's choice) the workers and their shard readers carry over; without, they start again."""
    from torch.utils.data import DataLoader

    loader = image_datamodule(folder, workers, batch_size).train_dataloader()
    if not persistent:
        loader = DataLoader(loader.dataset, batch_size=batch_size, num_workers=workers, persistent_workers=False, drop_last=True)
    for _ in loader:  # the first epoch
        pass
    tic = time.perf_counter()
    next(iter(loader))
    return time.perf_counter() - tic


def step_rate(folder: Path, batch_size: int, small: bool, steps: int) -> float:
    """Samples per second one training step of the image trajectory generator (ResNet-18 + the paper's
    UNet, consistency head) takes in on this machine's CPU."""
    import torch

    from bikc.data.datamodule import BikcDataModule, DataSpec
    from bikc.models.trajectory_generator import TrajectoryGenerator

    dm = BikcDataModule(DataSpec(folder=str(folder), cameras=["top"], batch_size=batch_size, val_episodes=1, shuffle_buffer=256))
    dm.setup()
    batch = next(iter(dm.train_dataloader()))
    spec = {"state_dim": dm.meta["state_dim"], "obs_horizon": 2, "cameras": ["top"], "image_shape": tuple(dm.meta["image_shape"])}
    enc = {"name": "resnet18", "width": 16 if small else 64, "feature_dim": 64 if small else 256}
    net = {"name": "unet1d", "down_dims": [32, 64, 128] if small else [256, 512, 1024]}
    model = TrajectoryGenerator({"keypose": "none", "horizon": 16, "encoder": enc, "network": net, "head": {"name": "consistency"}},
                                spec, dm.stats, {"max_steps": 100})
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4)
    times = []
    for i in range(steps + 1):
        tic = time.perf_counter()
        x0 = model.normalizer.normalize("action", batch["action"].float())
        loss, _ = model.head.loss(x0, model.condition(batch), step=i)  # what training_step computes
        opt.zero_grad()
        loss.backward()
        opt.step()
        if i:  # the first step warms up
            times.append(time.perf_counter() - tic)
    return batch_size / (sum(times) / len(times))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--episodes", type=int, default=6, help="recorded episodes (one held out; each worker needs one)")
    p.add_argument("--batches", type=int, default=12)
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--workers", default="0,1,2,4")
    p.add_argument("--train-steps", type=int, default=2)
    p.add_argument("--small", action="store_true")
    p.add_argument("--workdir", type=Path, default=None)
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    resolution = [96, 128] if args.small else [240, 320]
    counts = [int(x) for x in args.workers.split(",") if x]
    if not counts or max(counts) > args.episodes - 1:
        raise SystemExit(f"--workers {args.workers}: each loader worker needs a training episode of its own "
                         f"(--episodes {args.episodes} keeps {args.episodes - 1}); record more episodes")
    with tempfile.TemporaryDirectory() as tmp:
        work = (args.workdir or Path(tmp)).resolve()
        folder = dataset(work, args.episodes, resolution)
        rates = {}
        for w in counts:
            rates[w] = round(loader_rate(folder, w, args.batches, args.batch_size), 1)
            print(f"loader, {w} workers: {rates[w]} samples/s", file=sys.stderr)
        restart = {}
        for w in [c for c in counts if c > 0]:
            restart[w] = {kind: round(restart_seconds(folder, w, args.batch_size, kind == "persistent"), 2)
                          for kind in ("not_persistent", "persistent")}
            print(f"epoch restart, {w} workers: {restart[w]} s to the first batch", file=sys.stderr)
        consume = round(step_rate(folder, args.batch_size, args.small, args.train_steps), 1)
    one = rates.get(1) or max(rates.values())
    need = {f"{t:g} s step": math.ceil(args.batch_size / t / one) for t in (0.05, 0.1, 0.2, 0.5)}
    import torch

    out = {"machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "torch": torch.__version__},
           "resolution": resolution, "batch_size": args.batch_size, "obs_horizon": 2, "small": args.small,
           "loader_samples_per_s": {str(k): v for k, v in rates.items()},
           "epoch_restart_s_to_first_batch": {str(k): v for k, v in restart.items()},
           "train_step_samples_per_s_this_cpu": consume,
           "loader_over_cpu_step": round(one / consume, 2),
           "workers_needed_at_one_worker_rate": need}
    text = json.dumps(out, indent=2)
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
