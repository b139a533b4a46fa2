"""Run by test_training.py: one epoch of 2-process DDP (gloo) on CPU, recording what each rank sees."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import lightning as L

import bikc.builtins  # noqa: F401
from bikc.data.datamodule import BikcDataModule, DataSpec
from bikc.models.training import make_trainer
from bikc.models.trajectory_generator import TrajectoryGenerator


class Seen(L.Callback):
    def __init__(self, out: str) -> None:
        self.out, self.ids = out, []

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx):
        self.ids += [[int(e), int(t)] for e, t in zip(batch["episode"], batch["t"], strict=True)]

    def on_train_end(self, trainer, pl_module):
        Path(self.out, f"rank{trainer.global_rank}.json").write_text(json.dumps({"ids": self.ids, "steps": trainer.global_step}))


def main(folder: str, out: str) -> None:
    spec = DataSpec(folder=folder, mode="trajectory", labels="sim_contact-coordination", val_episodes=1, batch_size=16)
    dm = BikcDataModule(spec)
    dm.setup()
    model = TrajectoryGenerator(
        model={"keypose": "next", "horizon": 16, "encoder": {"name": "state"}, "network": {"name": "mlp", "hidden_dims": [32]},
               "head": {"name": "consistency"}},
        obs_spec={"state_dim": dm.meta["state_dim"], "obs_horizon": 2}, stats=dm.stats, train={"max_steps": 1000, "warmup_steps": 1},
    )
    trainer = make_trainer(out, max_steps=1000, monitor="val/action_mse", devices=2, strategy="ddp_spawn", accelerator="cpu",
                           progress=False, callbacks=[Seen(out)], max_epochs=1)
    trainer.fit(model, datamodule=dm)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
