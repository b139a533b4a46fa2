"""Observation encoders: ``obs -> (B, out_dim)`` features over an observation history. No lightning."""

from __future__ import annotations

from bikc.models.encoders import resnet, state  # noqa: F401  (registration)
