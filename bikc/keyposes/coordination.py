"""Stage 2 (paper Sec. IV-B, Fig. 3(b)): coordination intervals from a contact-graph sequence.

Entities are arms (``left_gripper``, ``right_gripper``), supporting surfaces (``table``) and objects
(everything else). Three principles mark steps as *coordination*:

1. both arms touch the same object at the same time (e.g. lifting a box together);
2. an object passes from one arm to the other (a handover). The holder is judged across the whole
   interval between the last step the first arm held it alone and the first step the second arm holds
   it alone, so a handover recorded as two single-edge changes (Add left, then Remove right, or Remove
   then Add) is found. The public reference code compares two consecutive graphs, each of which changes
   one edge, so its handover rule never fires;
3. two objects, each held by a different arm, come into contact (assembly, e.g. insertion). The mode
   lasts from the first contact until either arm lets go of its object.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

ARM_ENTITIES = ("left_gripper", "right_gripper")


@dataclass
class ContactSequence:
    """Per-step contact graphs: ``graph`` (T, P) uint8 over the entity ``pairs``."""

    graph: np.ndarray
    pairs: list[tuple[str, str]]
    surfaces: tuple[str, ...] = ("table",)
    arms: tuple[str, str] = ARM_ENTITIES

    def __post_init__(self) -> None:
        self.graph = np.asarray(self.graph, dtype=np.uint8)
        self.pairs = [tuple(p) for p in self.pairs]
        if self.graph.ndim != 2 or self.graph.shape[1] != len(self.pairs):
            raise ValueError(f"contact graph of shape {self.graph.shape} does not match {len(self.pairs)} pairs")
        self._index = {frozenset(p): i for i, p in enumerate(self.pairs)}

    @property
    def length(self) -> int:
        return int(self.graph.shape[0])

    @property
    def entities(self) -> list[str]:
        seen: list[str] = []
        for p in self.pairs:
            for e in p:
                if e not in seen:
                    seen.append(e)
        return seen

    @property
    def objects(self) -> list[str]:
        return [e for e in self.entities if e not in self.arms and e not in self.surfaces]

    def touch(self, a: str, b: str) -> np.ndarray:
        """(T,) bool: a and b in contact."""
        i = self._index.get(frozenset((a, b)))
        return np.zeros(self.length, dtype=bool) if i is None else self.graph[:, i].astype(bool)

    def edges_at(self, t: int) -> list[tuple[str, str]]:
        return [self.pairs[i] for i in np.flatnonzero(self.graph[t])]


@dataclass
class Interval:
    start: int  # inclusive
    end: int  # inclusive
    principle: int
    detail: str = ""

    def as_dict(self) -> dict:
        return {"start": self.start, "end": self.end, "principle": self.principle, "detail": self.detail}


def runs(flags: np.ndarray) -> list[tuple[int, int]]:
    """Inclusive (start, end) of every run of true values."""
    f = np.concatenate([[False], np.asarray(flags, dtype=bool), [False]])
    d = np.diff(f.astype(np.int8))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1, strict=True))


def principle_shared_object(seq: ContactSequence) -> list[Interval]:
    left, right = seq.arms
    out = []
    for obj in seq.objects:
        both = seq.touch(left, obj) & seq.touch(right, obj)
        out += [Interval(int(s), int(e), 1, f"both arms touch {obj}") for s, e in runs(both)]
    return out


def principle_handover(seq: ContactSequence, max_gap: int = 25) -> list[Interval]:
    """Holder changes from one arm to the other; at most ``max_gap`` steps with no holder in between,
    during which the object touches no supporting surface (else it was put down, not handed over)."""
    left, right = seq.arms
    out = []
    for obj in seq.objects:
        tl, tr = seq.touch(left, obj), seq.touch(right, obj)
        on_surface = np.zeros(seq.length, dtype=bool)
        for s in seq.surfaces:
            on_surface |= seq.touch(s, obj)
        last_arm, last_t = None, -1
        free_steps = 0
        touched_surface = False
        for t in range(seq.length):
            sole = left if (tl[t] and not tr[t]) else right if (tr[t] and not tl[t]) else None
            if sole is not None:
                if last_arm is not None and sole != last_arm and free_steps <= max_gap and not touched_surface:
                    out.append(Interval(last_t, t, 2, f"{obj} passes from {last_arm} to {sole}"))
                last_arm, last_t = sole, t
                free_steps, touched_surface = 0, False
            elif last_arm is not None:
                if not (tl[t] or tr[t]):
                    free_steps += 1
                touched_surface |= bool(on_surface[t])
    return out


def principle_assembly(seq: ContactSequence, fill_gap: int = 0) -> list[Interval]:
    """Grasps are judged with gaps of up to ``fill_gap`` steps closed: the impact of the first
    contact can make a held object's contact flicker for a step."""
    left, right = seq.arms
    out = []
    for o1, o2 in itertools.combinations(seq.objects, 2):
        contact = seq.touch(o1, o2)
        for a1, a2 in ((left, right), (right, left)):
            held = close_gaps(seq.touch(a1, o1), fill_gap) & close_gaps(seq.touch(a2, o2), fill_gap)
            t = 0
            while t < seq.length:
                if held[t] and contact[t]:
                    end = t
                    while end + 1 < seq.length and held[end + 1]:
                        end += 1
                    out.append(Interval(t, end, 3, f"{o1} (held by {a1}) meets {o2} (held by {a2})"))
                    t = end + 1
                else:
                    t += 1
    return out


def close_gaps(mask: np.ndarray, max_gap: int) -> np.ndarray:
    """Fill runs of false no longer than ``max_gap`` between true runs (contact flicker)."""
    mask = np.asarray(mask, dtype=bool).copy()
    r = runs(mask)
    for (_, e1), (s2, _) in zip(r[:-1], r[1:], strict=True):
        if s2 - e1 - 1 <= max_gap:
            mask[e1 + 1 : s2] = True
    return mask


@dataclass
class CoordinationResult:
    mask: np.ndarray  # (T,) bool: coordination mode at each step
    intervals: list[Interval] = field(default_factory=list)  # what each principle found

    def spans(self) -> list[tuple[int, int]]:
        return [(int(s), int(e)) for s, e in runs(self.mask)]


def identify_coordination(
    seq: ContactSequence,
    principles: Sequence[int] = (1, 2, 3),
    handover_max_gap: int = 25,
    fill_gap: int = 5,
) -> CoordinationResult:
    found: list[Interval] = []
    if 1 in principles:
        found += principle_shared_object(seq)
    if 2 in principles:
        found += principle_handover(seq, handover_max_gap)
    if 3 in principles:
        found += principle_assembly(seq, fill_gap)
    mask = np.zeros(seq.length, dtype=bool)
    for iv in found:
        mask[iv.start : iv.end + 1] = True
    return CoordinationResult(mask=close_gaps(mask, fill_gap), intervals=sorted(found, key=lambda i: (i.start, i.principle)))
