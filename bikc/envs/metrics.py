"""Per-stage success of rollouts, as the paper's Table I reports it.

Each task has an ordered list of stages (Transfer: grasp, lift, transfer; Insertion: grasp, contact,
insert) and a per-step predicate for each, computed from the physics contacts. A stage counts as reached
in an episode when its predicate holds for ``min_steps`` consecutive steps and every earlier stage was
reached too.

Two summaries over N rollouts:

* conditional (the paper's): rate_k = reached_k / reached_{k-1} (reached_0 = N), overall = product of
  the rates = reached_last / N;
* cumulative: fraction_k = reached_k / N.

``object_drops`` finds, from the objects' heights, each object that was lifted and came back down.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from bikc.envs.aloha import first_sustained


@dataclass
class EpisodeStages:
    reached: list[bool]
    first_step: list[int]  # -1 where not reached

    @property
    def success(self) -> bool:
        return bool(self.reached[-1])


def episode_stages(flags: np.ndarray, min_steps: int = 3) -> EpisodeStages:
    """``flags``: (T, S) per-step stage predicates of one episode."""
    flags = np.asarray(flags)
    reached: list[bool] = []
    first: list[int] = []
    ok = True
    for k in range(flags.shape[1]):
        step = first_sustained(flags[:, k], min_steps)
        ok = ok and step >= 0
        reached.append(ok)
        first.append(step if ok else -1)
    return EpisodeStages(reached=reached, first_step=first)


LIFT_M = 0.03  # an object counts as lifted this far (m) above its height at the first step ...
LAND_M = 0.01  # ... and as back down once within this of it again


def object_drops(heights: np.ndarray, min_steps: int = 3, lift_m: float = LIFT_M, land_m: float = LAND_M) -> list[tuple[int, int]]:
    """``heights``: (T, K) heights (m) of an episode's K objects, one row per step. (object, step) each
    time an object that had stayed at least ``lift_m`` above its first-step height for ``min_steps``
    consecutive steps came back within ``land_m`` of that height: a drop (or a put-down), with the step
    it landed. Sorted by step; an object lifted and dropped twice counts twice."""
    h = np.asarray(heights, dtype=np.float64)
    if h.ndim != 2:
        raise ValueError(f"object heights must be (steps, objects), got shape {h.shape}")
    out = []
    for k in range(h.shape[1]):
        up, down = h[:, k] > h[0, k] + lift_m, h[:, k] < h[0, k] + land_m
        run, lifted = 0, False
        for t in range(len(h)):
            run = run + 1 if up[t] else 0
            lifted = lifted or run >= min_steps
            if lifted and down[t]:
                out.append((k, t))
                lifted, run = False, 0
    return sorted(out, key=lambda x: (x[1], x[0]))


def summarize(stage_names: Sequence[str], episodes: Sequence[EpisodeStages]) -> dict:
    """Conditional and cumulative per-stage rates over rollouts (divided by the rollouts evaluated)."""
    n = len(episodes)
    counts = [sum(int(e.reached[k]) for e in episodes) for k in range(len(stage_names))]
    conditional, cumulative = {}, {}
    prev = n
    for name, c in zip(stage_names, counts, strict=True):
        conditional[name] = c / prev if prev else 0.0
        cumulative[name] = c / n if n else 0.0
        prev = c
    return {
        "n": n,
        "counts": dict(zip(stage_names, counts, strict=True)),
        "conditional": conditional,
        "cumulative": cumulative,
        "overall": counts[-1] / n if n else 0.0,
    }
