"""Trainer construction shared by the fit stages: EMA, checkpoints (last and best), TensorBoard, LR."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import lightning as L
from lightning.pytorch.callbacks import LearningRateMonitor, ModelCheckpoint
from lightning.pytorch.loggers import TensorBoardLogger

from bikc.models.ema import EMA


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
) -> L.Trainer:
    run_dir = Path(run_dir)
    cbs: list[L.Callback] = [*callbacks]
    if ema:
        cbs.append(EMA())
    cbs.append(ModelCheckpoint(dirpath=run_dir / "checkpoints", filename="best-{step}", monitor=monitor, mode=mode,
                               save_last=True, save_top_k=1))
    logger = TensorBoardLogger(str(run_dir), name="tensorboard", version="", default_hp_metric=False)
    if not fast_dev_run:
        cbs.append(LearningRateMonitor(logging_interval="step"))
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
        enable_progress_bar=progress,
        log_every_n_steps=log_every_steps,
        use_distributed_sampler=False,  # the DataModule splits episodes over ranks and workers itself
    )
