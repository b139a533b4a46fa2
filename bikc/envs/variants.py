"""Evaluation-only variants of the simulated tasks (``task.variant``): the generalization studies of the
paper's Tables IV (other objects) and V (distractors), rebuilt in simulation.

* ``colour``: the task's objects in other colours (the cube green; the peg green and the socket yellow);
* ``size``: the task's objects scaled by ``task.object_scale`` (default 0.8), resting on the table at
  their scaled height, at the same positions the seed gives;
* ``distractors``: ``task.distractors`` (default 3) boxes and cylinders of random colours and sizes on
  the far strip of the table (behind the objects, outside the arms' demonstrated paths), placed by the
  episode seed. They are free bodies (an arm can push them) but no entity of the task: contacts with
  them neither count for the stages nor enter the contact graph.

Variants combine (``task.variant=[colour,distractors]``). The model is edited with MuJoCo's ``MjSpec``
and compiled once per env; the demonstrations are always recorded without a variant.
"""

from __future__ import annotations

import os
import tempfile
from typing import Any

import numpy as np

VARIANTS = ("colour", "size", "distractors")
DISTRACTOR_PALETTE = np.array([[0.95, 0.85, 0.1], [0.6, 0.2, 0.8], [1.0, 0.55, 0.1], [0.9, 0.9, 0.9], [0.1, 0.75, 0.75]])
DISTRACTOR_REGION = ((-0.3, 0.3), (0.68, 0.78))  # x, y (m): the far strip of the table
# m between distractor centres: more than twice the largest one's radius about its axis (0.042 m), so
# none starts inside another
DISTRACTOR_SPACING = 0.09
MAX_DISTRACTORS = 6  # what the strip holds at that spacing with room to spare


def build_physics(xml_path: str, variant: list[str], colours: dict[str, list[float]], bodies: tuple[str, ...],
                  scale: float, distractors: int, seed_for_shapes: int = 0) -> Any:
    """A dm_control Physics of ``xml_path`` with the variant's edits (``colours``: geom -> rgba for
    ``colour``; ``bodies``: the object bodies ``size`` scales)."""
    import mujoco
    from dm_control import mujoco as dm

    spec = mujoco.MjSpec.from_file(xml_path)
    if "colour" in variant:
        for geom, rgba in colours.items():
            _named(spec.geom(geom), "geom", geom, xml_path).rgba = rgba
    if "size" in variant:
        for name in bodies:
            for geom in _named(spec.body(name), "body", name, xml_path).geoms:
                geom.size = np.asarray(geom.size) * scale
                geom.pos = np.asarray(geom.pos) * scale
    if "distractors" in variant:
        rng = np.random.default_rng([seed_for_shapes, 7])  # shapes and colours are the model's; poses the seed's
        for i in range(distractors):
            half = rng.uniform(0.015, 0.03)
            # mass, inertia and contact settings of the task's own objects (gym-aloha's cube)
            body = spec.worldbody.add_body(name=f"distractor_{i}", pos=[0.0, 0.9 + 0.1 * i, half], mass=0.05,
                                           ipos=[0.0, 0.0, 0.0], inertia=[0.002, 0.002, 0.002], explicitinertial=True)
            body.add_freejoint(name=f"distractor_{i}_joint")
            kind = mujoco.mjtGeom.mjGEOM_BOX if i % 2 == 0 else mujoco.mjtGeom.mjGEOM_CYLINDER
            size = [half, rng.uniform(0.015, 0.03), half] if i % 2 == 0 else [rng.uniform(0.015, 0.025), half, 0.0]
            body.add_geom(name=f"distractor_{i}", type=kind, size=size,
                          rgba=[*DISTRACTOR_PALETTE[i % len(DISTRACTOR_PALETTE)], 1.0], friction=[1.0, 0.005, 0.0001],
                          condim=4, solimp=[2.0, 1.0, 0.01, 0.5, 2.0], solref=[0.01, 1.0])
    model = spec.compile()
    with tempfile.TemporaryDirectory() as tmp:  # dm_control loads compiled models from a binary file
        path = os.path.join(tmp, "variant.mjb")
        mujoco.mj_saveModel(model, path, None)
        return dm.Physics.from_binary_path(path)


def _named(element: Any, kind: str, name: str, xml_path: str) -> Any:
    if element is None:
        from bikc.errors import ConfigError

        raise ConfigError(f"{xml_path} has no {kind} '{name}' (named in the task's variant settings)")
    return element


def distractor_poses(seed: int, n: int, heights: np.ndarray) -> np.ndarray:
    """(n, 7) free-joint poses on the far strip of the table, ``DISTRACTOR_SPACING`` apart, random yaw."""
    rng = np.random.default_rng([seed, 3])
    (x0, x1), (y0, y1) = DISTRACTOR_REGION
    out: list[np.ndarray] = []
    for i in range(n):
        for _ in range(1000):
            xy = rng.uniform([x0, y0], [x1, y1])
            if all(np.linalg.norm(xy - p[:2]) >= DISTRACTOR_SPACING for p in out):
                break
        else:
            raise RuntimeError(f"seed {seed}: no free place for distractor {i} on the strip {DISTRACTOR_REGION}")
        yaw = rng.uniform(0, np.pi)
        out.append(np.array([xy[0], xy[1], heights[i], np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]))
    return np.stack(out) if out else np.zeros((0, 7))
