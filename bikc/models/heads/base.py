"""The interface every generative head implements."""

from __future__ import annotations

import torch
from torch import nn


class Head(nn.Module):
    """Base class of generative heads.

    A head models p(x0 | cond) for samples of shape ``sample_shape`` (``(T, D)``: a length-T sequence of
    D-dim vectors; T = 1 for keyposes, T = H_a for action chunks). Subclasses implement ``loss`` and
    ``sample`` and set ``nfe``, the number of network evaluations one call of ``sample`` costs.
    """

    nfe: int = 1

    @staticmethod
    def network_input_shape(cfg: object, sample_shape: tuple[int, int]) -> tuple[int, int]:
        """The shape of the network's input x_t: the sample itself for denoising heads."""
        return tuple(sample_shape)

    def __init__(self, net: nn.Module, sample_shape: tuple[int, int]) -> None:
        super().__init__()
        self.net = net
        self.sample_shape = tuple(int(s) for s in sample_shape)

    def loss(
        self, x0: torch.Tensor, cond: torch.Tensor, step: int | None = None
    ) -> tuple[torch.Tensor, dict[str, float]]:
        """Training loss for clean samples ``x0`` (B, T, D) given ``cond``; ``step`` is the global
        training step (heads with a curriculum use it). Returns (scalar loss, logs)."""
        raise NotImplementedError

    @torch.no_grad()
    def sample(self, cond: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """Draw one sample x0 (B, T, D) per row of ``cond``."""
        raise NotImplementedError

    def _noise(self, batch: int, cond: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
        return torch.randn(
            (batch, *self.sample_shape), generator=generator, device=cond.device, dtype=cond.dtype
        )
