"""Algorithm 1's reach test (pure numpy), shared by the controller, the data pipeline and diagnostics."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from bikc.robot import ARM

REACH_JOINTS = ("all", "arm")


def arm_distances(qpos: np.ndarray, keypose: np.ndarray, joints: str = "all") -> tuple[np.ndarray, np.ndarray]:
    """(B,) L2 of the left and of the right arm from the keypose, over an arm's 7 values ("all") or its 6
    arm joints ("arm"): what the reach test compares with eps."""
    if joints not in REACH_JOINTS:
        raise ValueError(f"reach joints must be one of {list(REACH_JOINTS)}, got '{joints}'")
    n = ARM if joints == "all" else ARM - 1  # the gripper is the last value of each arm
    return (np.linalg.norm(qpos[:, :n] - keypose[:, :n], axis=1),
            np.linalg.norm(qpos[:, ARM:ARM + n] - keypose[:, ARM:ARM + n], axis=1))


def coordination_from_probability(p: np.ndarray, threshold: float) -> np.ndarray:
    """Which keyposes are in coordination mode from the predictor's P(m = 1): above ``threshold``; a
    threshold of 0 puts every keypose in it (a probability that underflowed to 0 as well), 1 none. The one
    rule the controller acts on and diagnostics score."""
    p = np.asarray(p)
    return np.ones(p.shape, dtype=bool) if threshold == 0.0 else p > threshold


def keypose_reached(qpos: np.ndarray, keypose: np.ndarray, coordination: np.ndarray, eps: float,
                    coordination_norm: str = "per_arm", joints: str = "all") -> np.ndarray:
    """(B,) bool: Algorithm 1's Phi_1 (coordination: both arms within eps, or the L2 over both arms below
    eps with ``coordination_norm='joint'``) or Phi_2 (otherwise: either arm within eps). ``joints``: the
    L2 over an arm's 7 values ("all") or over its 6 arm joints without the gripper ("arm")."""
    return reached_from_distances(*arm_distances(qpos, keypose, joints), coordination, eps, coordination_norm)


def reached_from_distances(d_left: np.ndarray, d_right: np.ndarray, coordination: np.ndarray, eps: float,
                           coordination_norm: str = "per_arm") -> np.ndarray:
    """``keypose_reached`` from the arms' distances (``arm_distances``), for a caller that needs them too."""
    if coordination_norm == "joint":
        both = np.hypot(d_left, d_right) < eps
    else:
        both = (d_left < eps) & (d_right < eps)
    either = (d_left < eps) | (d_right < eps)
    return np.where(coordination, both, either)


def reach_boundaries(qpos: np.ndarray, steps: Sequence[int], keyposes: np.ndarray, modes: np.ndarray,
                     eps: float, joints: str = "all") -> list[int]:
    """The sub-stage boundaries at which Algorithm 1 (observed joints, per arm) would switch keyposes
    when replaying a demonstration: boundary j + 1 is the first step at or after boundary j at which
    q_t reaches k_{j+1}, or the labelled step t_{j+1} when it does not before then. The first and the
    last labelled steps stay; the boundaries only move earlier and stay strictly increasing."""
    steps = [int(s) for s in steps]
    out = [steps[0]]
    for j in range(len(steps) - 2):  # boundaries 1 .. J-1 (the last sub-stage runs to the episode end)
        lo, hi = out[-1], steps[j + 1]
        if hi <= lo:
            out.append(lo + 1)
            continue
        window = qpos[lo:hi]
        fired = keypose_reached(window, np.repeat(keyposes[j + 1][None], len(window), 0),
                                np.repeat(bool(modes[j + 1]), len(window)), eps, joints=joints)
        hits = np.flatnonzero(fired)
        out.append(max(lo + 1, lo + int(hits[0])) if hits.size else hi)
    if len(steps) > 1:
        out.append(max(steps[-1], out[-1] + 1))
    return out
