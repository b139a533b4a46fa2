"""Deterministic regression head (MSE): the BiKC keypose-predictor baseline."""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from bikc.models.heads.base import Head
from bikc.registry import HEADS


@dataclass
class RegressionConfig:
    """The network sees a zero input and a zero step, so it acts as a plain conditional regressor."""

    clip_sample: bool = True  # outputs live in the normalized [-1, 1] range


@HEADS.register("regression", config=RegressionConfig)
class RegressionHead(Head):
    """Deterministic head: x0 = net(0, 0, cond), trained with mean squared error."""

    nfe = 1

    def __init__(self, cfg: RegressionConfig, net, sample_shape, cond_dim: int, total_steps: int) -> None:
        super().__init__(cfg, net, sample_shape, cond_dim, total_steps)

    def _predict(self, cond: torch.Tensor) -> torch.Tensor:
        b = cond.shape[0]
        x = torch.zeros((b, *self.sample_shape), device=cond.device, dtype=cond.dtype)
        t = torch.zeros(b, device=cond.device, dtype=cond.dtype)
        return self.net(x, t, cond)

    def loss(self, x0, cond, step=None):
        loss = F.mse_loss(self._predict(cond), x0)
        return loss, {"mse": float(loss.detach())}

    @torch.no_grad()
    def sample(self, cond, generator=None):
        out = self._predict(cond)
        return out.clamp(-1, 1) if self.cfg.clip_sample else out
