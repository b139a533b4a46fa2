"""The interface every generative head implements."""

from __future__ import annotations

import abc
import dataclasses
from typing import Any

import torch
from torch import nn


class Head(nn.Module, abc.ABC):
    """Base class of generative heads.

    A head models p(x0 | cond) for samples of shape ``sample_shape`` (``(T, D)``: a length-T sequence of
    D-dim vectors; T = 1 for keyposes, T = H_a for action chunks). It is built as
    ``cls(cfg, net=..., sample_shape=..., cond_dim=..., total_steps=...)``: its validated dataclass config,
    the network the registry built for it, the sample shape, the width of the condition vector and the
    number of training steps (for heads with a curriculum).

    Subclasses implement :meth:`loss`, :meth:`sample` and the property :attr:`nfe` (the network
    evaluations one call of ``sample`` costs, computed from ``cfg`` so that it follows
    :meth:`configure_sampling`).
    """

    cfg: Any  # the head's dataclass config (its registry entry's)

    @staticmethod
    def network_input_shape(cfg: object, sample_shape: tuple[int, int]) -> tuple[int, int]:
        """The shape of the network's input x_t: the sample itself for denoising heads."""
        return tuple(sample_shape)

    def __init__(self, cfg: Any, net: nn.Module, sample_shape: tuple[int, int], cond_dim: int, total_steps: int) -> None:
        super().__init__()
        self.cfg = cfg
        self.net = net
        self.sample_shape = tuple(int(s) for s in sample_shape)
        self.cond_dim = int(cond_dim)
        self.total_steps = int(total_steps)

    @property
    @abc.abstractmethod
    def nfe(self) -> int:
        """Network evaluations of one ``sample`` call, from ``cfg``."""

    @abc.abstractmethod
    def loss(self, x0: torch.Tensor, cond: torch.Tensor, step: int | None = None) -> tuple[torch.Tensor, dict[str, float]]:
        """Training loss for clean samples ``x0`` (B, T, D) given ``cond``; ``step`` is the global
        training step (heads with a curriculum use it). Returns (scalar loss, logs)."""

    @abc.abstractmethod
    def sample(self, cond: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """Draw one sample x0 (B, T, D) per row of ``cond`` (called under ``torch.no_grad``)."""

    def noise(self, batch: int, cond: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """Standard normal noise of shape (batch, *sample_shape) on ``cond``'s device and dtype."""
        return torch.randn((batch, *self.sample_shape), generator=generator, device=cond.device, dtype=cond.dtype)

    def configure_sampling(self, **changes: Any) -> None:
        """Change sampling settings of a trained head (e.g. ``num_inference_steps=5``) without retraining:
        a field of ``cfg`` that does not exist raises KeyError naming the valid ones; the config's own
        checks run again (ValueError or TypeError). Heads that derive state from these settings
        override :meth:`sampling_changed`."""
        self.cfg = self.sampling_config(**changes)
        self.sampling_changed()

    def sampling_config(self, **changes: Any) -> Any:
        """The config :meth:`configure_sampling` would set, checked as it checks it, without changing the head."""
        fields = {f.name for f in dataclasses.fields(self.cfg)}
        unknown = sorted(set(changes) - fields)
        if unknown:
            raise KeyError(f"{type(self).__name__} has no setting {', '.join(map(repr, unknown))} (settings: {', '.join(sorted(fields))})")
        return dataclasses.replace(self.cfg, **changes)

    def sampling_changed(self) -> None:
        """Called after :meth:`configure_sampling` changed ``cfg`` (nothing to do by default)."""
