"""Simulated ALOHA tasks, scripted experts, contact graphs, stage metrics and the rollout runner."""

from __future__ import annotations

from bikc.envs import real, tasks  # noqa: F401  (registration)
from bikc.envs.aloha import CAMERAS, FPS, AlohaTask, TaskConfig

__all__ = ["CAMERAS", "FPS", "AlohaTask", "TaskConfig"]
