#!/usr/bin/env python
"""Train the image BiKC+ trajectory generator (configs/bikc_plus.yaml's: ResNet-18 + the paper's UNet,
consistency head, top camera 240x320) for --steps steps through Lightning on whatever device is there,
and report steps/s (after the first 10% of steps), peak device memory and the GPU's utilisation (sampled
with nvidia-smi when it exists). One JSON object on stdout.

  python benchmarks/train_image.py --data DATASET [--steps 2000] [--precision bf16-mixed] [--small]

DATASET is a recorded bikc dataset with the top camera (benchmarks/loader.py --workdir makes one, as does
tools/record_demos.py); it is labelled here if it has no keypose labels. --small: a narrow network and
the frames as recorded (for the CPU check the tests run); figures to report use the defaults.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


class GpuSampler:
    """nvidia-smi's utilisation.gpu and memory.used every 0.5 s, in a thread (nothing without nvidia-smi)."""

    def __init__(self) -> None:
        self.samples: list[tuple[float, float]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True) if shutil.which("nvidia-smi") else None

    def _run(self) -> None:
        while not self._stop.is_set():
            out = subprocess.run(["nvidia-smi", "--query-gpu=utilization.gpu,memory.used", "--format=csv,noheader,nounits"],
                                 capture_output=True, text=True)
            try:
                util, mem = (float(v) for v in out.stdout.splitlines()[0].split(","))
                self.samples.append((util, mem))
            except (ValueError, IndexError):
                pass
            self._stop.wait(0.5)

    def __enter__(self) -> GpuSampler:
        if self._thread:
            self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        if self._thread:
            self._thread.join(timeout=5)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", type=Path, required=True)
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--precision", default="bf16-mixed")
    p.add_argument("--workers", type=int, default=4)
    p.add_argument("--small", action="store_true")
    args = p.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    import lightning as L
    import torch

    import bikc.builtins  # noqa: F401
    from bikc.config import load_config, section
    from bikc.data.datamodule import BikcDataModule, DataSpec
    from bikc.data.shards import read_manifest
    from bikc.keyposes.label import label_dataset, validate_section
    from bikc.models.training import make_trainer
    from bikc.models.trajectory_generator import TrajectoryGenerator

    over = [f"train.precision={args.precision}", f"train.batch_size={args.batch_size}"]
    if args.small:
        over += ["trajectory.encoder={name: resnet18, width: 16, feature_dim: 64}",
                 "trajectory.network={name: unet1d, down_dims: [32, 64, 128]}"]
    cfg = load_config(REPO / "configs" / "bikc_plus.yaml", over)
    keyposes = validate_section(section(cfg, "keyposes"))
    labels = keyposes.sidecar_name()
    if not (args.data / "keyposes" / f"{labels}.json").is_file():
        label_dataset(args.data, keyposes)
    manifest = read_manifest(args.data)
    sec = section(cfg, "trajectory")
    dm = BikcDataModule(DataSpec(folder=str(args.data), labels=labels, cameras=["top"], batch_size=args.batch_size,
                                 num_workers=args.workers, val_episodes=1, switch_eps=sec.switch_eps))
    dm.setup()
    spec = {"state_dim": dm.meta["state_dim"], "obs_horizon": sec.obs_horizon, "cameras": ["top"],
            "image_shape": tuple(dm.meta["image_shape"])}
    import dataclasses

    train = {"max_steps": args.steps, "warmup_steps": min(500, args.steps // 10), "precision": args.precision}
    model = TrajectoryGenerator(dataclasses.asdict(sec), spec, dm.stats, train)

    class Clock(L.Callback):
        def __init__(self) -> None:
            self.times: list[float] = []

        def on_train_batch_end(self, *a: object) -> None:
            if torch.cuda.is_available():
                torch.cuda.synchronize()
            self.times.append(time.perf_counter())

    clock = Clock()
    out_dir = Path(os.environ.get("OUT", "/tmp")) / "train_image_run"
    trainer = make_trainer(out_dir, max_steps=args.steps, monitor="val/action_mse", val_every_steps=args.steps, ema=True,
                           precision=args.precision, callbacks=[clock], progress=False)
    if torch.cuda.is_available():
        torch.cuda.reset_peak_memory_stats()
    with GpuSampler() as gpu:
        trainer.fit(model, datamodule=dm)
    t = np.asarray(clock.times)
    skip = max(1, len(t) // 10)
    rate = (len(t) - skip - 1) / (t[-1] - t[skip]) if len(t) > skip + 1 else None
    util = [u for u, _ in gpu.samples]
    res = {"device": torch.cuda.get_device_name() if torch.cuda.is_available() else "cpu", "torch": torch.__version__,
           "precision": args.precision, "batch_size": args.batch_size, "loader_workers": args.workers, "small": args.small,
           "frames": list(dm.meta["image_shape"]), "episodes": manifest["episodes"], "steps": len(t),
           "steps_per_s": round(rate, 3) if rate else None,
           "peak_memory_gib": round(torch.cuda.max_memory_allocated() / 2**30, 2) if torch.cuda.is_available() else None,
           "gpu_util_mean_pct": round(float(np.mean(util)), 1) if util else None,
           "gpu_memory_used_max_mib": max(m for _, m in gpu.samples) if gpu.samples else None,
           "train_loss_last": float(trainer.callback_metrics.get("train/loss", float("nan")))}
    print(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
