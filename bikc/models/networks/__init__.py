"""Denoising networks called by heads as ``net(x_t, t, cond)``."""

from __future__ import annotations

from bikc.models.networks import mlp, transformer, unet1d  # noqa: F401  (registration)
