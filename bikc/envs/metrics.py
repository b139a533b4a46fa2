"""Per-stage success of rollouts, as the paper's Table I reports it.

Each task has an ordered list of stages (Transfer: grasp, lift, transfer; Insertion: grasp, contact,
insert) and a per-step predicate for each, computed from the physics contacts. A stage counts as reached
in an episode when its predicate holds for ``min_steps`` consecutive steps and every earlier stage was
reached too.

Two summaries over N rollouts:

* conditional (the paper's): rate_k = reached_k / reached_{k-1} (reached_0 = N), overall = product of
  the rates = reached_last / N;
* cumulative: fraction_k = reached_k / N.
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
