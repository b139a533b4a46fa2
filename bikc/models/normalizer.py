"""Per-field min-max normalization whose statistics travel inside the model (as buffers)."""

from __future__ import annotations

from collections.abc import Sequence

import torch


class Normalizer(torch.nn.Module):
    """Min-max normalization of named fields to [-1, 1], with statistics as buffers (saved in the model)."""

    def __init__(self, stats: dict[str, tuple[Sequence[float], Sequence[float]]]) -> None:
        super().__init__()
        self.names: list[str] = []
        for name, (lo, hi) in stats.items():
            self.add(name, torch.as_tensor(lo, dtype=torch.float32), torch.as_tensor(hi, dtype=torch.float32))

    def add(self, name: str, lo: torch.Tensor, hi: torch.Tensor) -> None:
        self.register_buffer(f"{name}_lo", lo.clone())
        self.register_buffer(f"{name}_hi", hi.clone())
        self.names.append(name)

    def _range(self, name: str) -> tuple[torch.Tensor, torch.Tensor]:
        lo, hi = getattr(self, f"{name}_lo"), getattr(self, f"{name}_hi")
        span = (hi - lo).clamp_min(1e-4)  # constant dimensions map to 0 instead of dividing by zero
        return lo, span

    def normalize(self, name: str, x: torch.Tensor) -> torch.Tensor:
        lo, span = self._range(name)
        return (x - lo) / span * 2.0 - 1.0

    def unnormalize(self, name: str, x: torch.Tensor) -> torch.Tensor:
        lo, span = self._range(name)
        return (x + 1.0) / 2.0 * span + lo
