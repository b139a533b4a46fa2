"""A conditional MLP denoiser for small, flat samples (keyposes, low-dim toy problems)."""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import nn

from bikc.models.networks.embedding import SinusoidalEmbedding
from bikc.registry import NETWORKS


@dataclass
class MLPConfig:
    hidden_dims: list[int] = field(default_factory=lambda: [256, 256, 256])
    step_embed_dim: int = 128
    activation: str = "mish"

    def __post_init__(self) -> None:
        if not self.hidden_dims:
            raise ValueError("hidden_dims must list at least one layer width")
        if self.activation not in _ACTIVATIONS:
            raise ValueError(f"activation must be one of {sorted(_ACTIVATIONS)}, got '{self.activation}'")


_ACTIVATIONS = {"mish": nn.Mish, "relu": nn.ReLU, "gelu": nn.GELU, "silu": nn.SiLU}


@NETWORKS.register("mlp", config=MLPConfig)
class MLPDenoiser(nn.Module):
    """x_t (B, T, D) flattened, concatenated with the step embedding and the condition -> (B, T, D)."""

    def __init__(self, cfg: MLPConfig, sample_shape: tuple[int, int], cond_dim: int, in_shape=None, **_: object) -> None:
        super().__init__()
        self.sample_shape = tuple(sample_shape)
        flat = self.sample_shape[0] * self.sample_shape[1]
        in_flat = int(in_shape[0]) * int(in_shape[1]) if in_shape is not None else flat
        act = _ACTIVATIONS[cfg.activation]
        self.step_embed = nn.Sequential(
            SinusoidalEmbedding(cfg.step_embed_dim), nn.Linear(cfg.step_embed_dim, cfg.step_embed_dim), act()
        )
        layers: list[nn.Module] = []
        width = in_flat + cfg.step_embed_dim + cond_dim
        for h in cfg.hidden_dims:
            layers += [nn.Linear(width, h), act()]
            width = h
        layers.append(nn.Linear(width, flat))
        self.body = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor, t: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        b = x.shape[0]
        h = torch.cat([x.reshape(b, -1), self.step_embed(t), cond.reshape(b, -1)], dim=-1)
        return self.body(h).view(b, *self.sample_shape)
