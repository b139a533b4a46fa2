"""DDPM head: the Diffusion Policy baseline (Ho et al. 2020; Chi et al. 2023; Song et al. DDIM).

Training: x_t = sqrt(abar_t) x0 + sqrt(1 - abar_t) eps with a squared-cosine schedule (Nichol & Dhariwal
2021, Eq. 17: abar(t) = cos^2(((t/T) + s) / (1 + s) * pi/2), s = 0.008, betas capped at 0.999) and an
epsilon-prediction MSE loss. Sampling: ancestral DDPM over all T steps, or deterministic DDIM (eta = 0)
over a configurable number of evenly spaced steps (paper: 10 in simulation), leading or trailing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import torch
import torch.nn.functional as F

from bikc.models.heads.base import Head
from bikc.registry import HEADS


@dataclass
class DDPMConfig:
    num_train_steps: int = 100
    sampler: Literal["ddpm", "ddim"] = "ddim"
    num_inference_steps: int = 10  # DDIM only; DDPM always walks all num_train_steps
    clip_sample: bool = True  # clip the x0 estimate to the normalized [-1, 1] range at every step
    # DDIM's steps: "leading" = 0, T/n, ..., T - T/n (diffusers' default, which Diffusion Policy's code
    # uses: the first step treats pure noise as x at t = T - T/n, where sqrt(abar) = 0.14 at T = 100, n = 10);
    # "trailing" = T - 1, T - 1 - T/n, ..., T/n - 1 (the first step where x is pure noise, sqrt(abar) = 0.0005;
    # Lin et al. 2024, "Common diffusion noise schedules and sample steps are flawed", Table 2)
    timestep_spacing: Literal["leading", "trailing"] = "leading"

    def __post_init__(self) -> None:
        if self.num_train_steps < 2:
            raise ValueError(f"num_train_steps must be >= 2, got {self.num_train_steps}")
        if not 1 <= self.num_inference_steps <= self.num_train_steps:
            raise ValueError(
                f"num_inference_steps must lie in [1, num_train_steps={self.num_train_steps}], "
                f"got {self.num_inference_steps}"
            )
        if self.timestep_spacing not in ("leading", "trailing"):
            raise ValueError(f"timestep_spacing must be 'leading' or 'trailing', got {self.timestep_spacing!r}")

    def ddim_steps(self) -> list[int]:
        """DDIM's timesteps, from the noisiest to 0-adjacent, per ``timestep_spacing``."""
        n, t_max = self.num_inference_steps, self.num_train_steps
        if self.timestep_spacing == "trailing":
            return [round(t_max - i * t_max / n) - 1 for i in range(n)]
        ratio = t_max // n
        return [i * ratio for i in range(n)][::-1]


def squared_cosine_betas(num_steps: int, max_beta: float = 0.999, s: float = 0.008) -> torch.Tensor:
    """beta_t = 1 - abar(t+1)/abar(t) for the squared-cosine abar, capped at ``max_beta`` (float64)."""

    def abar(t: float) -> float:
        return math.cos((t / num_steps + s) / (1 + s) * math.pi / 2) ** 2

    betas = [min(1 - abar(i + 1) / abar(i), max_beta) for i in range(num_steps)]
    return torch.tensor(betas, dtype=torch.float64)


@HEADS.register("ddpm", config=DDPMConfig)
class DDPMHead(Head):
    """Denoising diffusion with epsilon prediction; DDPM or DDIM sampling."""

    def __init__(self, cfg: DDPMConfig, net, sample_shape, cond_dim: int, total_steps: int) -> None:
        super().__init__(cfg, net, sample_shape, cond_dim, total_steps)
        betas = squared_cosine_betas(cfg.num_train_steps)
        alphas = 1.0 - betas
        self.register_buffer("betas", betas.float(), persistent=False)
        self.register_buffer("alphas", alphas.float(), persistent=False)
        self.register_buffer("alphas_cumprod", torch.cumprod(alphas, 0).float(), persistent=False)

    @property
    def nfe(self) -> int:
        return self.cfg.num_train_steps if self.cfg.sampler == "ddpm" else self.cfg.num_inference_steps

    def q_sample(self, x0: torch.Tensor, t: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """Forward noising x_t = sqrt(abar_t) x0 + sqrt(1 - abar_t) noise; ``t`` is (B,) integer steps."""
        abar = self.alphas_cumprod[t].view(-1, *([1] * (x0.dim() - 1)))
        return abar.sqrt() * x0 + (1 - abar).sqrt() * noise

    def loss(self, x0, cond, step=None):
        t = torch.randint(0, self.cfg.num_train_steps, (x0.shape[0],), device=x0.device)
        noise = torch.randn_like(x0)
        pred = self.net(self.q_sample(x0, t, noise), t.to(x0.dtype), cond)
        loss = F.mse_loss(pred, noise)
        return loss, {"eps_mse": float(loss.detach())}

    def _x0_from_eps(self, x_t, eps, abar):
        x0 = (x_t - (1 - abar).sqrt() * eps) / abar.sqrt()
        return x0.clamp(-1, 1) if self.cfg.clip_sample else x0

    @torch.no_grad()
    def sample(self, cond, generator=None):
        b = cond.shape[0]
        x = self.noise(b, cond, generator)
        if self.cfg.sampler == "ddpm":
            return self._sample_ddpm(x, cond, generator)
        return self._sample_ddim(x, cond)

    def _sample_ddpm(self, x, cond, generator):
        b = x.shape[0]
        for t in reversed(range(self.cfg.num_train_steps)):
            tt = torch.full((b,), t, device=x.device, dtype=x.dtype)
            eps = self.net(x, tt, cond)
            abar_t = self.alphas_cumprod[t]
            abar_prev = self.alphas_cumprod[t - 1] if t > 0 else torch.ones_like(abar_t)
            beta_t = self.betas[t]
            x0 = self._x0_from_eps(x, eps, abar_t)
            # Posterior q(x_{t-1} | x_t, x0) (Ho et al. 2020, Eq. 7)
            mean = (abar_prev.sqrt() * beta_t / (1 - abar_t)) * x0 + (
                self.alphas[t].sqrt() * (1 - abar_prev) / (1 - abar_t)
            ) * x
            if t > 0:
                var = beta_t * (1 - abar_prev) / (1 - abar_t)
                x = mean + var.clamp_min(1e-20).sqrt() * self.noise(b, cond, generator)
            else:
                x = mean
        return x

    def _sample_ddim(self, x, cond):
        b = x.shape[0]
        steps = self.cfg.ddim_steps()
        for k, t in enumerate(steps):
            tt = torch.full((b,), t, device=x.device, dtype=x.dtype)
            eps = self.net(x, tt, cond)
            abar_t = self.alphas_cumprod[t]
            prev = steps[k + 1] if k + 1 < len(steps) else -1
            abar_prev = self.alphas_cumprod[prev] if prev >= 0 else torch.ones_like(abar_t)
            x0 = self._x0_from_eps(x, eps, abar_t)
            eps = (x - abar_t.sqrt() * x0) / (1 - abar_t).sqrt()  # consistent with the clipped x0
            x = abar_prev.sqrt() * x0 + (1 - abar_prev).sqrt() * eps  # DDIM, eta = 0 (Song et al., Eq. 12)
        return x
