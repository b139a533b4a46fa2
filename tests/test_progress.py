"""Progress in a terminal and in a log file (bikc/progress.py), with a real Lightning Trainer."""

from __future__ import annotations

import io
import logging

import lightning as L
import torch

from bikc.models.training import LogProgress
from bikc.progress import LogBar, progress_bar


def test_a_bar_off_a_terminal_is_a_few_log_lines(caplog):
    stream = io.StringIO()  # not a terminal
    bar = progress_bar(total=100, desc="record transfer_cube", unit="ep", stream=stream)
    assert isinstance(bar, LogBar)
    bar.min_seconds = 0.0
    with caplog.at_level(logging.INFO, logger="bikc"), bar:
        for _ in range(100):
            bar.update()
    lines = [r.getMessage() for r in caplog.records]
    assert 9 <= len(lines) <= 11, lines  # every tenth and the end, not one line per update
    assert lines[0].startswith("record transfer_cube: 10/100 ep (10%)") and "left" in lines[0]
    assert lines[-1].startswith("record transfer_cube: 100/100 ep (100%)") and "left" not in lines[-1]
    assert stream.getvalue() == ""  # nothing drawn


def test_log_bar_rate_limits_its_lines(caplog):
    with caplog.at_level(logging.INFO, logger="bikc"), LogBar(total=1000, desc="evaluate", unit="rollout", min_seconds=3600) as bar:
        for _ in range(1000):
            bar.update()
    assert len(caplog.records) == 1 and caplog.records[0].getMessage().startswith("evaluate: 1000/1000 rollout (100%)")


class _Tiny(L.LightningModule):
    def __init__(self) -> None:
        super().__init__()
        self.net = torch.nn.Linear(2, 1)

    def training_step(self, batch, batch_idx):
        loss = self.net(batch[0]).pow(2).mean()
        self.log("train/loss", loss)
        return loss

    def validation_step(self, batch, batch_idx):
        self.log("val/loss", self.net(batch[0]).pow(2).mean())

    def configure_optimizers(self):
        return torch.optim.SGD(self.parameters(), lr=0.1)


def test_training_progress_as_log_lines_in_a_real_trainer(caplog):
    data = torch.utils.data.TensorDataset(torch.randn(64, 2))
    loader = torch.utils.data.DataLoader(data, batch_size=4)
    trainer = L.Trainer(max_steps=40, val_check_interval=20, check_val_every_n_epoch=None, logger=False,
                        enable_checkpointing=False, enable_progress_bar=False, enable_model_summary=False,
                        callbacks=[LogProgress("trajectory", min_seconds=0.0)], accelerator="cpu", num_sanity_val_steps=0)
    with caplog.at_level(logging.INFO, logger="bikc"):
        trainer.fit(_Tiny(), loader, loader)
    lines = [r.getMessage() for r in caplog.records if r.name == "bikc"]
    assert lines[0] == "trajectory: training from step 0 to 40"
    steps = [m for m in lines if m.startswith("trajectory: step ")]
    assert len(steps) == 10 and steps[0].startswith("trajectory: step 4/40 (10%)") and "train/loss" in steps[0]
    assert steps[-1].startswith("trajectory: step 40/40 (100%)") and "left" not in steps[-1]
    vals = [m for m in lines if "validation at step" in m]
    assert vals == [m for m in vals if "val/loss" in m] and [v.split(":")[1] for v in vals] == [" validation at step 20", " validation at step 40"]
