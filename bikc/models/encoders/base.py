"""What every observation encoder receives and returns."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import torch
from torch import nn


@dataclass
class ObsSpec:
    """Sizes of the observations an encoder sees (runtime, from the data)."""

    state_dim: int  # per-step low-dim vector (normalized qpos, plus object state where used)
    obs_horizon: int = 2  # H_o
    cameras: list[str] = field(default_factory=list)
    image_shape: tuple[int, int] = (0, 0)  # (H, W) of stored frames


class Encoder(nn.Module):
    """``forward(obs)`` with ``obs["state"]`` (B, H_o, S) in [-1, 1] and, for image encoders,
    ``obs["images"][camera]`` (B, H_o, 3, H, W) uint8 or float in [0, 1]; returns (B, out_dim)."""

    out_dim: int
    channels_last: bool = False  # convolutional encoders lay their inputs out so (train.channels_last)

    @classmethod
    def cameras(cls, cfg: Any, task_cameras: Sequence[str]) -> list[str]:
        """The cameras this encoder reads, of those the task renders: only their frames are decoded and
        batched for it. Default: none (a low-dim encoder); image encoders return the ones they use."""
        return []

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:  # pragma: no cover - interface
        raise NotImplementedError
