"""Flow matching (rectified flow) head: a worked example of a plugin, written only against bikc's public
plugin API (``bikc.registry.HEADS`` and ``bikc.models.heads.base.Head``).

Rectified flow (Liu et al. 2023, "Flow straight and fast"; Lipman et al. 2023, "Flow matching"): the
straight path x_t = (1 - t) x0 + t z between data x0 and noise z ~ N(0, I), t in [0, 1], has the constant
velocity v = z - x0. The network learns v(x_t, t | cond) with a mean-squared error; sampling integrates
dx/dt = v from t = 1 (noise) to t = 0 (data) with ``steps`` Euler steps, one network evaluation each.
The paper names flow matching as future work for faster, smoother policies (Sec. VII-B).

Select it in YAML with ``head: {name: flow_matching, steps: 4}``; ``steps`` can be changed at evaluation
time without retraining (``tools/eval.py --sampling steps=2``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch
import torch.nn.functional as F

from bikc.models.heads.base import Head
from bikc.registry import HEADS


@dataclass
class FlowMatchingConfig:
    steps: int = 4  # Euler steps (= network evaluations) per sample
    time_sampling: Literal["uniform", "logit_normal"] = "uniform"  # the training distribution of t
    time_scale: float = 1000.0  # t is passed to the network as t * time_scale (the range its step embedding expects)
    clip_sample: bool = True  # samples live in the normalized [-1, 1] range

    def __post_init__(self) -> None:
        if self.steps < 1:
            raise ValueError(f"steps must be >= 1, got {self.steps}")
        if self.time_scale <= 0:
            raise ValueError(f"time_scale must be > 0, got {self.time_scale}")


@HEADS.register("flow_matching", config=FlowMatchingConfig)
class FlowMatchingHead(Head):
    def __init__(self, cfg: FlowMatchingConfig, net, sample_shape, cond_dim: int, total_steps: int) -> None:
        super().__init__(cfg, net, sample_shape, cond_dim, total_steps)

    @property
    def nfe(self) -> int:  # follows cfg.steps, also when it is changed after training
        return self.cfg.steps

    def _times(self, b: int, like: torch.Tensor) -> torch.Tensor:
        if self.cfg.time_sampling == "logit_normal":  # more weight on the middle of the path (SD3's choice)
            return torch.sigmoid(torch.randn(b, device=like.device, dtype=like.dtype))
        return torch.rand(b, device=like.device, dtype=like.dtype)

    def loss(self, x0, cond, step=None):
        b = x0.shape[0]
        t = self._times(b, x0)
        z = torch.randn_like(x0)
        tt = t.view(-1, *([1] * (x0.dim() - 1)))
        x_t = (1.0 - tt) * x0 + tt * z
        v = self.net(x_t, t * self.cfg.time_scale, cond)
        loss = F.mse_loss(v, z - x0)
        return loss, {"velocity_mse": float(loss.detach())}

    @torch.no_grad()
    def sample(self, cond, generator=None):
        b = cond.shape[0]
        x = self.noise(b, cond, generator)
        dt = 1.0 / self.cfg.steps
        for i in range(self.cfg.steps):
            t = torch.full((b,), 1.0 - i * dt, device=cond.device, dtype=cond.dtype)
            x = x - dt * self.net(x, t * self.cfg.time_scale, cond)
        return x.clamp(-1, 1) if self.cfg.clip_sample else x
