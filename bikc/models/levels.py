"""The two trained levels of a hierarchical policy, by name (what a checkpoint records as ``level``)."""

from __future__ import annotations

from typing import Any

from bikc.models.keypose_predictor import KeyposePredictor
from bikc.models.trajectory_generator import TrajectoryGenerator

LEVELS: dict[str, type] = {cls.level: cls for cls in (KeyposePredictor, TrajectoryGenerator)}


def checkpoint_level(ckpt: dict[str, Any]) -> str:
    """The level a checkpoint holds: recorded in its hyper-parameters; checkpoints written before that
    was recorded are told apart by the keypose predictor's mode head."""
    level = (ckpt.get("hyper_parameters") or {}).get("level")
    if level is not None:
        return str(level)
    return "keypose_predictor" if any(k.startswith("mode_head.") for k in ckpt.get("state_dict", {})) else "trajectory"
