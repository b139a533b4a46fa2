"""Generative heads. A head owns its noise schedule, loss and sampler and calls its network as
``net(x_t, t, cond)`` with ``cond`` passed through untouched. Heads never import lightning."""

from __future__ import annotations

from bikc.models.heads import consistency, cvae, ddpm, regression  # noqa: F401  (registration)
from bikc.models.heads.base import Head

__all__ = ["Head"]
