"""Low-level trajectory generator pi_theta(a_t..a_{t+H_a-1} | o_{t-H_o+1..t}, k_{j+1}) (paper Sec. IV-D).

Conditioned on the target keypose k_{j+1}, the one it is given at deployment (the public reference
code trains on k_j; docs/architecture.md, "Design decisions"); ``keypose: none`` gives the flat baselines (CP, DP, ACT). Glue only:
encoder, network and head come from the registries; normalization statistics are buffers.
"""

from __future__ import annotations

from typing import Any

import lightning as L
import torch
import torchmetrics

from bikc.config import TrajectorySection
from bikc.errors import ConfigError
from bikc.models.common import (
    JOINTS,
    adamw_with_cosine,
    apply_layout,
    build_encoder,
    build_head,
    component_modules,
    encode_observation,
    model_section,
    noisy_state,
    train_settings,
)
from bikc.models.normalizer import Normalizer


class TrajectoryGenerator(L.LightningModule):
    level = "trajectory"  # the config section and run sub-folder of this level
    monitor = "val/action_mse"  # the validation metric its best checkpoint is chosen by
    data_mode = "trajectory"  # the samples it trains on (bikc.data.datamodule.DataSpec.mode)

    def __init__(
        self,
        model: dict[str, Any],  # the config's trajectory section (plain containers, saved in the checkpoint)
        obs_spec: dict[str, Any],  # ObsSpec fields
        stats: dict[str, Any],  # normalization statistics from the training split
        train: dict[str, Any] | None = None,  # the train section (max_steps: this level's)
        plugins: list[str] | None = None,  # plugin modules the components need (recorded for rebuilding)
    ) -> None:
        super().__init__()
        self.save_hyperparameters()
        self.hparams["components"] = component_modules(model)  # which plugin modules a checkpoint needs
        self.hparams["level"] = self.level  # which class rebuilds this checkpoint
        self.section: TrajectorySection = model_section(TrajectorySection, model, "trajectory")
        if isinstance(self.section.clock_steps, str):
            raise ConfigError("trajectory.clock_steps: 'task' is resolved to a number when a run config loads "
                              "(bikc.config.load_config); a model section built by hand needs the number")
        self.settings = train_settings(train)
        self.use_keypose = self.section.keypose != "none"
        self.horizon = self.section.horizon
        self.encoder = build_encoder(model["encoder"], obs_spec)
        kp_dim = JOINTS if self.use_keypose else 0
        self.clock_steps = self.section.clock_steps  # > 0: the steps since the sub-stage began are an input
        self.cond_dim = self.encoder.out_dim + kp_dim + (1 if self.clock_steps else 0)
        self.head = build_head(model["head"], model["network"], (self.horizon, JOINTS), self.cond_dim, kp_dim,
                               total_steps=self.settings.max_steps)
        self.normalizer = Normalizer(stats={k: tuple(v) for k, v in stats.items()})
        self.val_mse = torchmetrics.MeanMetric()

    # -- shared -----------------------------------------------------------------------------------
    def condition(self, batch: dict[str, Any]) -> torch.Tensor:
        feats = [encode_observation(self.encoder, self.normalizer, batch)]
        if self.clock_steps:
            if "stage_time" not in batch:
                raise KeyError("this trajectory generator was trained with trajectory.clock_steps > 0 and needs "
                               "batch['stage_time'], the steps since the current sub-stage began")
            tau = torch.as_tensor(batch["stage_time"], device=feats[0].device).float().clamp(0, self.clock_steps)
            # in [-1, 1] like the normalized inputs; before the keypose, which the networks expect last
            feats.append((2.0 * tau / self.clock_steps - 1.0)[:, None])
        if self.use_keypose:
            feats.append(self.normalizer.normalize("keypose", batch["keypose_next"].float()))
        return torch.cat(feats, dim=-1)

    @torch.no_grad()
    def predict_chunk(self, batch: dict[str, Any], generator: torch.Generator | None = None) -> torch.Tensor:
        """Unnormalized action chunks (B, H_a, 14) for raw observations (and target keyposes)."""
        x = self.head.sample(self.condition(batch), generator=generator)
        return self.normalizer.unnormalize("action", x)

    def configure_model(self) -> None:  # Lightning calls it once, on the training device
        apply_layout(self, self.settings)

    # -- training ---------------------------------------------------------------------------------
    def training_step(self, batch, batch_idx):
        batch = noisy_state(batch, self.settings.state_noise)
        x0 = self.normalizer.normalize("action", batch["action"].float())
        loss, logs = self.head.loss(x0, self.condition(batch), step=self.global_step)
        bs = x0.shape[0]
        self.log("train/loss", loss, prog_bar=True, batch_size=bs)
        for k, v in logs.items():
            self.log(f"train/{k}", v, batch_size=bs)
        return loss

    def validation_step(self, batch, batch_idx):
        pred = self.predict_chunk(batch)
        mse = ((pred - batch["action"].float()) ** 2).mean(dim=(1, 2))
        self.val_mse.update(mse)

    def on_validation_epoch_end(self) -> None:
        self.log("val/action_mse", self.val_mse.compute(), prog_bar=True)
        self.val_mse.reset()

    def configure_optimizers(self):
        return adamw_with_cosine(self.parameters(), self.settings)
