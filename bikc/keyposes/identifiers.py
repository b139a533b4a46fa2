"""Coordination-mode identifiers: each turns an episode into a contact-graph sequence (stage 2's input).

* ``sim_contact``: the physics contact graphs the simulator recorded at every step (default in sim);
* ``vlm``: the paper's VLM-assisted identifier (``bikc.keyposes.vlm``);
* ``gripper``: a proprioceptive fallback for data with neither contacts nor a VLM: an arm holds an
  object while its gripper is commanded closed but its fingers stay apart (something is between them);
  two holding grippers close together hold the same object, farther apart but within reach they hold
  two objects that touch (assembly).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from bikc.data.shards import DataError, Episode
from bikc.keyposes.coordination import ContactSequence
from bikc.keyposes.rules import GRIPPER_INDEX, EpisodeSignals, smooth
from bikc.registry import MODE_IDENTIFIERS


@dataclass
class IdentifyContext:
    """What an identifier may need beyond the episode itself."""

    signals: EpisodeSignals
    cache_dir: Path | None = None
    task: dict[str, Any] = field(default_factory=dict)  # task description for the VLM prompt


@dataclass
class SimContactConfig:
    pass


@MODE_IDENTIFIERS.register("sim_contact", config=SimContactConfig)
class SimContactIdentifier:
    """The contact graphs recorded from MuJoCo at every step."""

    def __init__(self, cfg: SimContactConfig | None = None, **_: object) -> None:
        self.cfg = cfg

    def __call__(self, episode: Episode, ctx: IdentifyContext) -> ContactSequence:
        graph = episode.arrays.get("contacts")
        pairs = episode.meta.get("contact_pairs")
        if graph is None or not pairs:
            raise DataError(
                f"episode {episode.key} has no recorded contact graphs (source: {episode.meta.get('source')}); "
                f"use the 'vlm' or 'gripper' identifier for it"
            )
        return ContactSequence(graph=graph, pairs=[tuple(p) for p in pairs])


@dataclass
class GripperIdentifierConfig:
    closed_command: float = 0.5  # commanded (normalized) gripper below this: closing on something
    empty_closed: float = 0.2  # observed (normalized) finger opening above this while closed: holding
    same_object_distance: float = 0.05  # m between tool points: both grippers hold one object
    assembly_distance: float = 0.12  # m: two held objects this close are taken to touch
    smooth_window: int = 5


@MODE_IDENTIFIERS.register("gripper", config=GripperIdentifierConfig)
class GripperIdentifier:
    """Contacts guessed from gripper states and end-effector distances (no camera, no physics)."""

    PAIRS = [
        ("left_gripper", "right_gripper"), ("left_gripper", "table"), ("left_gripper", "object_a"),
        ("left_gripper", "object_b"), ("right_gripper", "table"), ("right_gripper", "object_a"),
        ("right_gripper", "object_b"), ("table", "object_a"), ("table", "object_b"), ("object_a", "object_b"),
    ]

    def __init__(self, cfg: GripperIdentifierConfig, **_: object) -> None:
        self.cfg = cfg

    def holding(self, sig: EpisodeSignals) -> dict[str, np.ndarray]:
        out = {}
        for arm in ("left", "right"):
            i = GRIPPER_INDEX[arm]
            cmd = smooth(sig.actions[:, i], self.cfg.smooth_window)
            opening = smooth(sig.qpos[:, i], self.cfg.smooth_window)
            out[arm] = (cmd < self.cfg.closed_command) & (opening > self.cfg.empty_closed)
        return out

    def __call__(self, episode: Episode, ctx: IdentifyContext) -> ContactSequence:
        sig = ctx.signals
        hold = self.holding(sig)
        tool = sig.tool_qpos
        dist = np.linalg.norm(tool[:, 0] - tool[:, 1], axis=1)
        T = sig.length
        idx = {frozenset(p): k for k, p in enumerate(self.PAIRS)}
        g = np.zeros((T, len(self.PAIRS)), dtype=np.uint8)

        def put(a: str, b: str, flags: np.ndarray) -> None:
            g[:, idx[frozenset((a, b))]] |= flags.astype(np.uint8)

        both = hold["left"] & hold["right"]
        shared = both & (dist < self.cfg.same_object_distance)
        # The left arm's object is object_a; the right arm's is object_b unless they share object_a.
        put("left_gripper", "object_a", hold["left"])
        put("right_gripper", "object_a", shared)
        put("right_gripper", "object_b", hold["right"] & ~shared)
        put("object_a", "object_b", both & ~shared & (dist < self.cfg.assembly_distance))
        put("table", "object_a", ~hold["left"] & ~shared)
        put("table", "object_b", ~hold["right"])
        return ContactSequence(graph=g, pairs=self.PAIRS)
