"""Trainer construction shared by the fit stages: EMA, checkpoints (last and best), TensorBoard, LR."""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import lightning as L
from lightning.pytorch.callbacks import LearningRateMonitor, ModelCheckpoint
from lightning.pytorch.loggers import TensorBoardLogger

from bikc.errors import BikcError
from bikc.models.ema import EMA
from bikc.progress import duration, is_terminal, tidy_lightning_logging


class NonFiniteError(BikcError):
    """Training produced a NaN or inf loss or gradient."""


class FiniteGuard(L.Callback):
    """Stops training at the first non-finite loss or gradient, before the optimizer applies it, naming
    the step (and the parameter): the weights stay finite, and the checkpoints saved so far stay valid."""

    def on_before_optimizer_step(self, trainer, pl_module, optimizer) -> None:
        import torch

        named = [(n, p.grad) for n, p in pl_module.named_parameters() if p.grad is not None]
        if not named or bool(torch.stack([torch.isfinite(g).all() for _, g in named]).all()):
            return  # one check (and one device sync) per step
        for name, grad in named:
            if not torch.isfinite(grad).all():
                raise NonFiniteError(
                    f"training stopped at step {trainer.global_step}: the gradient of {name} is not finite (NaN or "
                    f"inf; a learning rate of {_lr(trainer)} may be too high, or the data hold bad values). The "
                    f"last finite checkpoint is kept in {_ckpt_dir(trainer)}"
                )

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        import torch

        loss = outputs.get("loss") if isinstance(outputs, dict) else outputs
        if torch.is_tensor(loss) and not torch.isfinite(loss).all():
            raise NonFiniteError(f"training stopped at step {trainer.global_step}: the loss is {float(loss)} "
                                 f"(learning rate {_lr(trainer)}). The last finite checkpoint is kept in {_ckpt_dir(trainer)}")


class RNGState(L.Callback):
    """Saves the random states (python, numpy, torch CPU and CUDA) in every checkpoint and restores them
    when training resumes, right before the first training batch (after any validation the restart runs),
    so that a resumed run draws the same noise as the uninterrupted one."""

    def __init__(self) -> None:
        self._pending: dict | None = None

    def state_dict(self) -> dict:
        import random

        import numpy as np
        import torch

        state = {"python": list(random.getstate()[1]), "python_pos": random.getstate()[2],
                 "numpy": np.random.get_state()[1].tolist(), "numpy_pos": int(np.random.get_state()[2]),
                 "numpy_gauss": [int(np.random.get_state()[3]), float(np.random.get_state()[4])],
                 "torch": torch.get_rng_state()}
        if torch.cuda.is_available():
            state["cuda"] = torch.cuda.get_rng_state_all()
        return state

    def load_state_dict(self, state: dict) -> None:
        self._pending = state

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
        if not self._pending:
            return
        import random

        import numpy as np
        import torch

        st, self._pending = self._pending, None
        random.setstate((3, tuple(int(x) for x in st["python"]), st["python_pos"]))
        gauss = st.get("numpy_gauss", [0, 0.0])
        np.random.set_state(("MT19937", np.asarray(st["numpy"], dtype=np.uint32), st["numpy_pos"], gauss[0], gauss[1]))
        torch.set_rng_state(st["torch"])
        if "cuda" in st and torch.cuda.is_available():
            torch.cuda.set_rng_state_all(st["cuda"])


def _lr(trainer) -> str:
    try:
        return f"{trainer.optimizers[0].param_groups[0]['lr']:.3g}"
    except (IndexError, KeyError, AttributeError):
        return "?"


class LogProgress(L.Callback):
    """Training progress as log lines: every tenth of ``max_steps`` (and at most one per ``min_seconds``)
    the step, the rate, the time left and the last logged losses; after every validation its metrics."""

    def __init__(self, name: str, min_seconds: float = 30.0, logger: logging.Logger | None = None) -> None:
        self.name, self.min_seconds, self._log = name, min_seconds, logger or logging.getLogger("bikc")
        self._start = self._last = 0.0
        self._start_step = 0
        self._next = 0

    def _every(self, trainer: L.Trainer) -> int:
        return max(1, (trainer.max_steps if trainer.max_steps and trainer.max_steps > 0 else 1000) // 10)

    def on_train_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:  # noqa: ARG002
        self._start = self._last = time.monotonic()
        self._start_step = trainer.global_step
        self._next = trainer.global_step + self._every(trainer)
        total = trainer.max_steps if trainer.max_steps and trainer.max_steps > 0 else None
        self._log.info("%s: training from step %d%s", self.name, trainer.global_step, f" to {total}" if total else "")

    @staticmethod
    def _metrics(trainer: L.Trainer, prefix: str) -> str:
        parts = []
        for k, v in sorted(trainer.callback_metrics.items()):
            if k.startswith(prefix):
                try:
                    parts.append(f"{k} {float(v):.4g}")
                except (TypeError, ValueError):
                    continue
        return ", ".join(parts)

    def on_train_batch_end(self, trainer: L.Trainer, pl_module: L.LightningModule, outputs: Any, batch: Any,  # noqa: ARG002
                           batch_idx: int) -> None:  # noqa: ARG002
        step, now = trainer.global_step, time.monotonic()
        if step < self._next or (now - self._last < self.min_seconds and step < (trainer.max_steps or 0)):
            return
        self._last, self._next = now, step + self._every(trainer)
        done = step - self._start_step
        rate = done / (now - self._start) if now > self._start else 0.0
        total = trainer.max_steps if trainer.max_steps and trainer.max_steps > 0 else None
        where = f"step {step}/{total} ({100 * step / total:.0f}%)" if total else f"step {step}"
        left = f", about {duration((total - step) / rate)} left" if total and rate > 0 and step < total else ""
        losses = self._metrics(trainer, "train/")
        self._log.info("%s: %s, %.1f steps/s%s%s", self.name, where, rate, left, f"; {losses}" if losses else "")

    def on_validation_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:  # noqa: ARG002
        if trainer.sanity_checking:
            return
        metrics = self._metrics(trainer, "val/")
        if metrics:
            self._log.info("%s: validation at step %d: %s", self.name, trainer.global_step, metrics)



def _ckpt_dir(trainer) -> str:
    cb = getattr(trainer, "checkpoint_callback", None)
    return str(getattr(cb, "dirpath", None) or "the run's checkpoints folder")


def make_trainer(
    run_dir: str | Path,
    max_steps: int,
    monitor: str,
    mode: str = "min",
    devices: int | str = 1,
    strategy: str = "auto",
    accelerator: str = "auto",
    grad_clip: float | None = 1.0,
    val_every_steps: int | None = None,
    fast_dev_run: bool | int = False,
    ema: bool = True,
    progress: bool = True,
    callbacks: Sequence[L.Callback] = (),
    log_every_steps: int = 10,
    max_epochs: int = -1,
    precision: str = "32",
    snapshot_every_steps: int = 0,
) -> L.Trainer:
    run_dir = Path(run_dir)
    tidy_lightning_logging()
    cbs: list[L.Callback] = [FiniteGuard(), RNGState(), *callbacks]
    if ema:
        cbs.append(EMA())
    cbs.append(ModelCheckpoint(dirpath=run_dir / "checkpoints", filename="best-{step}", monitor=monitor, mode=mode,
                               save_last=True, save_top_k=1))
    if snapshot_every_steps:  # kept, never pruned: snapshot-step=N.ckpt
        cbs.append(ModelCheckpoint(dirpath=run_dir / "checkpoints", filename="snapshot-{step}", monitor=None,
                                   every_n_train_steps=snapshot_every_steps, save_top_k=-1, save_last=False))
    # event files right in the level's folder: TensorBoard names the run <method>/<run>/<level>
    logger = TensorBoardLogger(str(run_dir), name="", version="", default_hp_metric=False)
    if not fast_dev_run:
        cbs.append(LearningRateMonitor(logging_interval="step"))
    bar = progress and is_terminal(sys.stdout)  # Lightning's bar draws on stdout; in a log file, log lines instead
    if progress and not bar:
        cbs.append(LogProgress(run_dir.name))
    return L.Trainer(
        default_root_dir=str(run_dir),
        max_steps=max_steps,
        max_epochs=max_epochs,
        devices=devices,
        strategy=strategy,
        accelerator=accelerator,
        gradient_clip_val=grad_clip,
        val_check_interval=val_every_steps,
        check_val_every_n_epoch=None if val_every_steps else 1,
        fast_dev_run=fast_dev_run,
        callbacks=cbs,
        logger=False if fast_dev_run else logger,
        enable_progress_bar=bar,
        log_every_n_steps=log_every_steps,
        use_distributed_sampler=False,  # the DataModule splits episodes over ranks and workers itself
        precision=precision,
    )
