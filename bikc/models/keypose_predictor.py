"""High-level keypose predictor g_w(k_{j+1}, m_{j+1} | o_t, k_j) (paper Sec. IV-C).

A shared observation encoder feeds a keypose head (any registered head; default consistency) that
generates k_{j+1}, and an MLP mode head trained with BCE on m_{j+1}; loss L_k + beta L_m (beta = 1).
Validation on held-out episodes: per-arm L2 error of sampled keyposes, mode accuracy and F1.
"""

from __future__ import annotations

from typing import Any

import lightning as L
import torch
import torch.nn.functional as F
import torchmetrics
from torch import nn

from bikc.config import KeyposePredictorSection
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


class KeyposePredictor(L.LightningModule):
    level = "keypose_predictor"  # the config section and run sub-folder of this level
    monitor = "val/keypose_l2"  # the validation metric its best checkpoint is chosen by
    data_mode = "keypose"  # the samples it trains on (bikc.data.datamodule.DataSpec.mode)

    def __init__(
        self,
        model: dict[str, Any],  # the config's keypose_predictor section (plain containers, saved in the checkpoint)
        obs_spec: dict[str, Any],
        stats: dict[str, Any],
        train: dict[str, Any] | None = None,  # the train section (max_steps: this level's)
        plugins: list[str] | None = None,
    ) -> None:
        super().__init__()
        self.save_hyperparameters()
        self.hparams["components"] = component_modules(model)  # which plugin modules a checkpoint needs
        self.hparams["level"] = self.level  # which class rebuilds this checkpoint
        self.section: KeyposePredictorSection = model_section(KeyposePredictorSection, model, "keypose_predictor")
        self.settings = train_settings(train)
        self.beta = self.section.mode_loss_weight
        self.encoder = build_encoder(model["encoder"], obs_spec)
        # The condition: observation features and the current keypose k_j.
        self.cond_dim = self.encoder.out_dim + JOINTS
        self.head = build_head(model["head"], model["network"], (1, JOINTS), self.cond_dim, JOINTS,
                               total_steps=self.settings.max_steps)
        hidden = self.section.mode_hidden
        self.mode_head = nn.Sequential(nn.Linear(self.cond_dim, hidden), nn.Mish(), nn.Linear(hidden, hidden), nn.Mish(), nn.Linear(hidden, 1))
        self.normalizer = Normalizer(stats={k: tuple(v) for k, v in stats.items()})
        self.val_l2_left = torchmetrics.MeanMetric()
        self.val_l2_right = torchmetrics.MeanMetric()
        self.val_mode_acc = torchmetrics.classification.BinaryAccuracy()
        self.val_mode_f1 = torchmetrics.classification.BinaryF1Score()

    def condition(self, batch: dict[str, Any]) -> torch.Tensor:
        kcur = self.normalizer.normalize("keypose", batch["keypose_cur"].float())
        return torch.cat([encode_observation(self.encoder, self.normalizer, batch), kcur], dim=-1)

    @torch.no_grad()
    def predict(self, batch: dict[str, Any], generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """(k_{j+1} unnormalized (B, 14), P(m_{j+1} = 1) (B,)) from raw observations and k_j."""
        cond = self.condition(batch)
        k = self.head.sample(cond, generator=generator)[:, 0]
        return self.normalizer.unnormalize("keypose", k), torch.sigmoid(self.mode_head(cond)[:, 0])

    def configure_model(self) -> None:  # Lightning calls it once, on the training device
        apply_layout(self, self.settings)

    def training_step(self, batch, batch_idx):
        batch = noisy_state(batch, self.settings.state_noise)
        cond = self.condition(batch)
        x0 = self.normalizer.normalize("keypose", batch["keypose_next"].float())[:, None]  # (B, 1, 14)
        loss_k, logs = self.head.loss(x0, cond, step=self.global_step)
        loss_m = F.binary_cross_entropy_with_logits(self.mode_head(cond)[:, 0], batch["mode_next"].float())
        loss = loss_k + self.beta * loss_m
        bs = x0.shape[0]
        self.log("train/loss", loss, prog_bar=True, batch_size=bs)
        self.log("train/keypose_loss", loss_k, batch_size=bs)
        self.log("train/mode_bce", loss_m, batch_size=bs)
        for k, v in logs.items():
            self.log(f"train/{k}", v, batch_size=bs)
        return loss

    def validation_step(self, batch, batch_idx):
        k, p = self.predict(batch)
        target = batch["keypose_next"].float()
        self.val_l2_left.update(torch.linalg.vector_norm(k[:, :7] - target[:, :7], dim=-1))
        self.val_l2_right.update(torch.linalg.vector_norm(k[:, 7:] - target[:, 7:], dim=-1))
        m = batch["mode_next"].long()
        self.val_mode_acc.update(p, m)
        self.val_mode_f1.update(p, m)

    def on_validation_epoch_end(self) -> None:
        left, right = self.val_l2_left.compute(), self.val_l2_right.compute()
        self.log("val/keypose_l2_left", left)
        self.log("val/keypose_l2_right", right)
        self.log("val/keypose_l2", (left + right) / 2, prog_bar=True)
        self.log("val/mode_accuracy", self.val_mode_acc.compute())
        self.log("val/mode_f1", self.val_mode_f1.compute())
        for m in (self.val_l2_left, self.val_l2_right, self.val_mode_acc, self.val_mode_f1):
            m.reset()

    def configure_optimizers(self):
        return adamw_with_cosine(self.parameters(), self.settings)
