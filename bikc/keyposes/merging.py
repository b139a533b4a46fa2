"""Stage 3 (paper Sec. IV-B, Fig. 2(b)): per-arm keyposes and coordination modes -> bimanual keyposes.

Output per episode: keypose steps t_j, keyposes k_j (the 14-D joint vector, paper: k_j = q_{t_j}) and
modes m_j (1: both arms must reach k_j; 0: either arm reaching its half completes the sub-stage).

* ``coordination`` (BiKC+): a keypose of one arm inside a coordination interval makes the other arm's
  state at that step a keypose too; outside, the other arm keeps heading for its own next keypose, so
  k_j holds that arm's joints at its next keypose step. m_j = the mode at t_j.
* ``union`` (BiKC): the union of both arms' keypose steps, each k_j = q_{t_j} for both arms, and every
  keypose synchronizes both arms (m_j = 1), as BiKC imposes a keypose on the idle arm.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bikc.keyposes.kinematics import ARM_SLICE
from bikc.registry import MERGE_STRATEGIES


@dataclass
class BimanualKeyposes:
    steps: list[int]  # t_j, strictly increasing, t_0 = 0 and t_{J-1} = T - 1
    keyposes: np.ndarray  # (J, 14)
    modes: list[int]  # m_j in {0, 1}
    arm_steps: dict[str, list[int]]  # per-arm keypose steps after synchronization

    def as_dict(self) -> dict:
        return {
            "steps": [int(s) for s in self.steps],
            "keyposes": np.asarray(self.keyposes, dtype=np.float64).round(6).tolist(),
            "modes": [int(m) for m in self.modes],
            "arm_steps": {k: [int(s) for s in v] for k, v in self.arm_steps.items()},
        }


def _next_at_or_after(steps: list[int], t: int) -> int:
    for s in steps:
        if s >= t:
            return s
    return steps[-1]


def enforce_bimanual_gap(merged: BimanualKeyposes, qpos: np.ndarray, min_gap: int, share: bool = False) -> BimanualKeyposes:
    """Merge bimanual keyposes closer than ``min_gap`` steps (a cluster spans less than ``min_gap`` from
    its first step): the cluster's last step survives, since its sub-stage is complete only once all of
    its events happened, and it is in coordination mode if any keypose of its cluster was. An arm's own
    keypose steps that merged into a later one are dropped, so in the merged sub-stage that arm heads
    for its next keypose: were its earlier pose kept as its part of the survivor, the reach rule's
    "either arm" would fire as soon as that arm got there, before the survivor's own event (a left arm
    waiting near the handover point would end the right arm's grasp sub-stage). The first and last
    steps always stay; steps within ``min_gap`` of the start form their own clusters.

    ``share``: an arm's merged keypose moves to the survivor instead (``keyposes.bimanual_merge: share``),
    so its part of the survivor is its own state at that step. Whether an arm's event came a few steps
    before or after the other arm's then no longer decides whether its target in that sub-stage is this
    pose or one far ahead."""
    steps = list(merged.steps)
    if min_gap <= 1 or len(steps) <= 2:
        return merged
    survivor: dict[int, int] = {steps[0]: steps[0]}
    modes: dict[int, int] = {steps[0]: merged.modes[0]}
    cluster: list[int] = []

    def close(cluster: list[int]) -> None:
        last = cluster[-1]
        for t in cluster:
            survivor[t] = last
        modes[last] = max(merged.modes[steps.index(t)] for t in cluster)

    for t in steps[1:]:
        if cluster and t - cluster[0] >= min_gap:
            close(cluster)
            cluster = []
        cluster.append(t)
    close(cluster)  # holds the last step, which therefore survives
    kept = sorted(set(survivor.values()))
    if share:
        arm_steps = {arm: sorted({survivor[t] for t in s}) for arm, s in merged.arm_steps.items()}
    else:
        arm_steps = {arm: [t for t in s if survivor[t] == t] for arm, s in merged.arm_steps.items()}
    keyposes = np.zeros((len(kept), qpos.shape[1]), dtype=np.float64)
    for j, t in enumerate(kept):
        for arm, sl in ARM_SLICE.items():
            keyposes[j, sl] = qpos[_next_at_or_after(arm_steps[arm], t), sl]
    return BimanualKeyposes(steps=kept, keyposes=keyposes, modes=[modes[t] for t in kept], arm_steps=arm_steps)


@dataclass
class CoordinationMergeConfig:
    pass


@MERGE_STRATEGIES.register("coordination", config=CoordinationMergeConfig)
class CoordinationMerge:
    """BiKC+'s coordination-driven merging."""

    def __init__(self, cfg: CoordinationMergeConfig | None = None, **_: object) -> None:
        self.cfg = cfg

    def __call__(self, arm_steps: dict[str, list[int]], coordination: np.ndarray, qpos: np.ndarray) -> BimanualKeyposes:
        coordination = np.asarray(coordination, dtype=bool)
        left, right = set(arm_steps["left"]), set(arm_steps["right"])
        # In coordination mode, one arm's keypose is the other arm's keypose too.
        left |= {t for t in arm_steps["right"] if coordination[t]}
        right |= {t for t in arm_steps["left"] if coordination[t]}
        synced = {"left": sorted(left), "right": sorted(right)}
        steps = sorted(left | right)
        keyposes = np.zeros((len(steps), qpos.shape[1]), dtype=np.float64)
        for j, t in enumerate(steps):
            for arm in ("left", "right"):
                # Outside coordination an arm without a keypose here keeps heading for its next one.
                keyposes[j, ARM_SLICE[arm]] = qpos[_next_at_or_after(synced[arm], t), ARM_SLICE[arm]]
        modes = [int(coordination[t]) for t in steps]
        return BimanualKeyposes(steps=steps, keyposes=keyposes, modes=modes, arm_steps=synced)


@dataclass
class UnionMergeConfig:
    pass


@MERGE_STRATEGIES.register("union", config=UnionMergeConfig)
class UnionMerge:
    """BiKC's straightforward merging: the union of both arms' keypose steps."""

    def __init__(self, cfg: UnionMergeConfig | None = None, **_: object) -> None:
        self.cfg = cfg

    def __call__(self, arm_steps: dict[str, list[int]], coordination: np.ndarray, qpos: np.ndarray) -> BimanualKeyposes:
        steps = sorted(set(arm_steps["left"]) | set(arm_steps["right"]))
        keyposes = np.asarray(qpos, dtype=np.float64)[steps]
        return BimanualKeyposes(steps=steps, keyposes=keyposes, modes=[1] * len(steps), arm_steps={"left": steps, "right": steps})
