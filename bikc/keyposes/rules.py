"""Stage 1 (paper Sec. IV-B): per-arm heuristic keyposes from a demonstration's action trajectory.

Rules, each registered in ``KEYPOSE_RULES`` and picked per task in YAML:

* ``gripper_event``: the gripper begins to open or stops closing (smoothed gripper rate vs a threshold);
* ``ee_stall``: the end-effector speed (forward kinematics on the MuJoCo arm model) falls below a
  threshold after the arm has been moving (the stall before an interaction);
* ``gripper_distance``: the distance between the two grippers falls below a threshold (both arms);
* ``gripper_height``: a gripper's height over the table falls below a threshold.

The first and last steps are always keyposes; ``min_gap_filter`` removes near duplicates.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Literal

import numpy as np

from bikc.registry import KEYPOSE_RULES

ARMS = ("left", "right")
GRIPPER_INDEX = {"left": 6, "right": 13}


class EpisodeSignals:
    """The signals rules read, computed once per episode (forward kinematics on demand)."""

    def __init__(self, actions: np.ndarray, qpos: np.ndarray, fps: float = 50.0, kinematics=None) -> None:
        self.actions = np.asarray(actions, dtype=np.float64)
        self.qpos = np.asarray(qpos, dtype=np.float64)
        self.fps = float(fps)
        self._kin = kinematics

    @property
    def length(self) -> int:
        return len(self.actions)

    def joints(self, source: str) -> np.ndarray:
        return self.actions if source == "action" else self.qpos

    @cached_property
    def tool_action(self) -> np.ndarray:
        """(T, 2, 3) tool-point positions of the commanded joints."""
        return self._kinematics().gripper_positions(self.actions)

    @cached_property
    def tool_qpos(self) -> np.ndarray:
        return self._kinematics().gripper_positions(self.qpos)

    def tool(self, source: str) -> np.ndarray:
        return self.tool_action if source == "action" else self.tool_qpos

    def _kinematics(self):
        if self._kin is None:
            from bikc.keyposes.kinematics import ArmKinematics

            self._kin = ArmKinematics()
        return self._kin


def smooth(x: np.ndarray, window: int) -> np.ndarray:
    """Centred moving average with edge padding (same length)."""
    if window <= 1:
        return np.asarray(x, dtype=np.float64)
    pad = window // 2
    xp = np.pad(np.asarray(x, dtype=np.float64), (pad, window - 1 - pad), mode="edge")
    return np.convolve(xp, np.ones(window) / window, mode="valid")


def onsets(flags: np.ndarray) -> list[int]:
    """Steps where a boolean signal turns true (not counting a true first step)."""
    f = np.asarray(flags, dtype=bool)
    return [int(t) for t in np.flatnonzero(f[1:] & ~f[:-1]) + 1]


@dataclass
class GripperEventConfig:
    source: Literal["action", "qpos"] = "action"
    smooth_window: int = 5
    rate_threshold: float = 0.01  # normalized gripper units per step
    # the closing event: where the gripper stops closing (stop: the paper's rule, the default) or the last
    # step before it begins to close (start: the arm at its grasp pose, the fingers still open, so the
    # keypose's gripper value is the open gripper's and not wherever the closing fingers stopped on the
    # object); task: the task's choice (keyposes.min_gap's comment, bikc/keyposes/settings.py)
    closing: Literal["stop", "start", "task"] = "stop"


@KEYPOSE_RULES.register("gripper_event", config=GripperEventConfig)
class GripperEvent:
    """Keypose where the gripper begins to open or stops closing (or, with ``closing: start``, begins to close)."""

    def __init__(self, cfg: GripperEventConfig, **_: object) -> None:
        self.cfg = cfg

    def __call__(self, sig: EpisodeSignals) -> dict[str, list[int]]:
        if self.cfg.closing == "task":
            from bikc.errors import ConfigError

            raise ConfigError("gripper_event: closing is 'task' but was never resolved against a task; give stop or start")
        out = {}
        for arm in ARMS:
            g = smooth(sig.joints(self.cfg.source)[:, GRIPPER_INDEX[arm]], self.cfg.smooth_window)
            rate = np.diff(g, prepend=g[0])
            opening = rate > self.cfg.rate_threshold
            closing = rate < -self.cfg.rate_threshold
            if self.cfg.closing == "start":
                closes = [t - 1 for t in onsets(closing)]  # the last step before the gripper moves
            else:
                closes = [t for t in onsets(~closing) if t > 0 and closing[t - 1]]
            out[arm] = sorted(onsets(opening) + closes)
        return out


@dataclass
class EEStallConfig:
    source: Literal["action", "qpos"] = "action"
    smooth_window: int = 5
    speed_threshold: float = 0.02  # m/s
    min_moving_steps: int = 20  # the arm must have moved this long before a stall counts (skips the start-up settle)


@KEYPOSE_RULES.register("ee_stall", config=EEStallConfig)
class EEStall:
    """Keypose where the end-effector speed falls below a threshold after a motion."""

    def __init__(self, cfg: EEStallConfig, **_: object) -> None:
        self.cfg = cfg

    def __call__(self, sig: EpisodeSignals) -> dict[str, list[int]]:
        pos = sig.tool(self.cfg.source)
        out = {}
        for k, arm in enumerate(ARMS):
            speed = np.linalg.norm(np.diff(pos[:, k], axis=0, prepend=pos[:1, k]), axis=1) * sig.fps
            moving = smooth(speed, self.cfg.smooth_window) > self.cfg.speed_threshold
            steps, run = [], 0
            for t in range(1, len(moving)):
                run = run + 1 if moving[t - 1] else 0
                if moving[t - 1] and not moving[t] and run >= self.cfg.min_moving_steps:
                    steps.append(t)
            out[arm] = steps
        return out


@dataclass
class GripperDistanceConfig:
    source: Literal["action", "qpos"] = "action"
    threshold: float = 0.1  # m between the two tool points


@KEYPOSE_RULES.register("gripper_distance", config=GripperDistanceConfig)
class GripperDistance:
    """Keypose for both arms where the grippers come closer than a threshold."""

    def __init__(self, cfg: GripperDistanceConfig, **_: object) -> None:
        self.cfg = cfg

    def __call__(self, sig: EpisodeSignals) -> dict[str, list[int]]:
        pos = sig.tool(self.cfg.source)
        steps = onsets(np.linalg.norm(pos[:, 0] - pos[:, 1], axis=1) < self.cfg.threshold)
        return {arm: list(steps) for arm in ARMS}


@dataclass
class GripperHeightConfig:
    source: Literal["action", "qpos"] = "action"
    threshold: float = 0.05  # m over the table top (z = 0)


@KEYPOSE_RULES.register("gripper_height", config=GripperHeightConfig)
class GripperHeight:
    """Keypose for an arm where its gripper comes lower than a threshold over the table."""

    def __init__(self, cfg: GripperHeightConfig, **_: object) -> None:
        self.cfg = cfg

    def __call__(self, sig: EpisodeSignals) -> dict[str, list[int]]:
        pos = sig.tool(self.cfg.source)
        return {arm: onsets(pos[:, k, 2] < self.cfg.threshold) for k, arm in enumerate(ARMS)}


def min_gap_filter(steps: list[int], length: int, min_gap: int) -> list[int]:
    """Sorted unique steps with 0 and length-1 always kept and no two closer than ``min_gap``
    (within a cluster the earliest survives; steps too close to the end give way to it)."""
    last = length - 1
    kept = [0]
    for t in sorted(set(int(s) for s in steps)):
        if 0 < t < last and t - kept[-1] >= min_gap and last - t >= min_gap:
            kept.append(t)
    kept.append(last)
    return kept


def arm_keyposes(rules, sig: EpisodeSignals, min_gap: int) -> dict[str, list[int]]:
    """Run every rule and merge their steps per arm, then apply the minimum-gap filter."""
    found: dict[str, list[int]] = {arm: [] for arm in ARMS}
    for rule in rules:
        for arm, steps in rule(sig).items():
            found[arm] += steps
    return {arm: min_gap_filter(found[arm], sig.length, min_gap) for arm in ARMS}
