"""A GRU over the low-dim state history, registered as the encoder ``gru_state``.

Importing this module registers the encoder; bikc imports it through the ``bikc.plugins`` entry point
declared in pyproject.toml.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from bikc.models.encoders.base import Encoder, ObsSpec
from bikc.registry import ENCODERS


@dataclass
class GRUStateConfig:
    hidden: int = 128  # GRU width = the feature size handed to the head

    def __post_init__(self) -> None:
        if self.hidden < 1:
            raise ValueError(f"hidden must be >= 1, got {self.hidden}")


@ENCODERS.register("gru_state", config=GRUStateConfig)
class GRUStateEncoder(Encoder):
    """(B, H_o, S) normalized states -> the GRU's last hidden state (B, hidden)."""

    def __init__(self, cfg: GRUStateConfig, spec: ObsSpec, **_: object) -> None:
        super().__init__()
        self.gru = nn.GRU(spec.state_dim, cfg.hidden, batch_first=True)
        self.out_dim = cfg.hidden

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        _, h = self.gru(obs["state"])  # h: (1, B, hidden)
        return h[0]
