"""Low-dim observation encoder: a per-step MLP on the state vector, concatenated over the history."""

from __future__ import annotations

from dataclasses import dataclass, field

from torch import nn

from bikc.models.encoders.base import Encoder, ObsSpec
from bikc.registry import ENCODERS


@dataclass
class StateEncoderConfig:
    hidden_dims: list[int] = field(default_factory=lambda: [256])  # [] passes the state through
    out_dim: int = 128  # per step (ignored when hidden_dims is empty)

    def __post_init__(self) -> None:
        if any(h < 1 for h in self.hidden_dims) or self.out_dim < 1:
            raise ValueError(f"hidden_dims and out_dim must be >= 1, got {list(self.hidden_dims)} and {self.out_dim}")


@ENCODERS.register("state", config=StateEncoderConfig)
class StateEncoder(Encoder):
    """(B, H_o, S) normalized states -> (B, H_o * per-step features)."""

    def __init__(self, cfg: StateEncoderConfig, spec: ObsSpec, **_: object) -> None:
        super().__init__()
        self.spec = spec
        if cfg.hidden_dims:
            layers: list[nn.Module] = []
            width = spec.state_dim
            for h in cfg.hidden_dims:
                layers += [nn.Linear(width, h), nn.Mish()]
                width = h
            layers.append(nn.Linear(width, cfg.out_dim))
            self.mlp: nn.Module = nn.Sequential(*layers)
            per_step = cfg.out_dim
        else:
            self.mlp = nn.Identity()
            per_step = spec.state_dim
        self.out_dim = per_step * spec.obs_horizon

    def forward(self, obs):
        x = obs["state"]  # (B, H_o, S)
        return self.mlp(x).flatten(1)
