"""cVAE head: the ACT baseline (Zhao et al. 2023).

Training: a transformer encoder over [CLS, observation, a_1 .. a_H] gives the posterior q(z | a, o) =
N(mu, sigma^2) with z of dim 32; the network decodes the chunk from (z, o); loss = L1 reconstruction +
kl_weight * KL(q || N(0, I)) (kl_weight 10). Inference: z = 0 (the prior mean), one network call.

Deviation from ACT: its CVAE encoder sees only qpos and the actions; ours sees the observation feature
the trajectory generator is conditioned on (for state configs that is qpos plus object state).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch
import torch.nn.functional as F
from torch import nn

from bikc.models.heads.base import Head
from bikc.registry import HEADS


@dataclass
class CVAEConfig:
    latent_dim: int = 32
    kl_weight: float = 10.0
    d_model: int = 256
    nhead: int = 8
    dim_feedforward: int = 1024
    n_encoder_layers: int = 4
    dropout: float = 0.1
    clip_sample: bool = True
    # "zero": ACT's inference (z = 0, the prior mean; one mode); "prior": z ~ N(0, I) (a generative sample)
    inference_latent: Literal["zero", "prior"] = "zero"


def kl_to_standard_normal(mu: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """KL(N(mu, exp(logvar)) || N(0, I)), summed over latent dims, per row."""
    return 0.5 * (mu.pow(2) + logvar.exp() - 1.0 - logvar).sum(dim=-1)


@HEADS.register("cvae", config=CVAEConfig)
class CVAEHead(Head):
    """Conditional VAE over action chunks; the decoder network gets the latent as its input."""

    nfe = 1  # one decoder call, whatever the latent

    @staticmethod
    def network_input_shape(cfg: CVAEConfig, sample_shape: tuple[int, int]) -> tuple[int, int]:
        return (1, cfg.latent_dim)

    def __init__(self, cfg: CVAEConfig, net, sample_shape, cond_dim: int, total_steps: int) -> None:
        super().__init__(cfg, net, sample_shape, cond_dim, total_steps)
        T, D = self.sample_shape
        self.cls = nn.Parameter(torch.zeros(1, 1, cfg.d_model))
        self.action_in = nn.Linear(D, cfg.d_model)
        self.cond_in = nn.Linear(cond_dim, cfg.d_model)
        self.pos = nn.Parameter(torch.randn(1, T + 2, cfg.d_model) * 0.02)
        layer = nn.TransformerEncoderLayer(cfg.d_model, cfg.nhead, cfg.dim_feedforward, cfg.dropout, batch_first=True)
        self.encoder = nn.TransformerEncoder(layer, cfg.n_encoder_layers, enable_nested_tensor=False)
        self.to_latent = nn.Linear(cfg.d_model, 2 * cfg.latent_dim)

    def posterior(self, x0: torch.Tensor, cond: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        b = x0.shape[0]
        tokens = torch.cat([self.cls.expand(b, -1, -1), self.cond_in(cond)[:, None], self.action_in(x0)], dim=1) + self.pos
        mu, logvar = self.to_latent(self.encoder(tokens)[:, 0]).chunk(2, dim=-1)
        return mu, logvar

    def _decode(self, z: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        t = torch.zeros(z.shape[0], device=z.device, dtype=z.dtype)
        return self.net(z[:, None, :], t, cond)

    def loss(self, x0, cond, step=None):
        mu, logvar = self.posterior(x0, cond)
        z = mu + torch.randn_like(mu) * (0.5 * logvar).exp()  # reparameterization
        recon = F.l1_loss(self._decode(z, cond), x0)
        kl = kl_to_standard_normal(mu, logvar).mean()
        loss = recon + self.cfg.kl_weight * kl
        return loss, {"l1": float(recon.detach()), "kl": float(kl.detach())}

    @torch.no_grad()
    def sample(self, cond, generator=None):
        shape = (cond.shape[0], self.cfg.latent_dim)
        if self.cfg.inference_latent == "prior":
            z = torch.randn(shape, generator=generator, device=cond.device, dtype=cond.dtype)
        else:
            z = torch.zeros(shape, device=cond.device, dtype=cond.dtype)
        out = self._decode(z, cond)
        return out.clamp(-1, 1) if self.cfg.clip_sample else out
