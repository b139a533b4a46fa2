"""The paper's two simulated tasks (Sec. V-A, from ACT): Transfer Cube and Insertion."""

from __future__ import annotations

import numpy as np

from bikc.envs.aloha import AlohaTask, TaskConfig, arm_entity
from bikc.envs.experts import insertion_plan, transfer_cube_plan
from bikc.registry import TASKS

IDENTITY_QUAT = np.array([1.0, 0.0, 0.0, 0.0])


def _pose(rng: np.random.Generator, x: tuple[float, float], y: tuple[float, float], z: float) -> np.ndarray:
    return np.concatenate([[rng.uniform(*x), rng.uniform(*y), z], IDENTITY_QUAT])


@TASKS.register("transfer_cube", config=TaskConfig)
class TransferCube(AlohaTask):
    """The right arm picks up the red cube and hands it to the left arm in mid-air."""

    name = "transfer_cube"
    xml = "bimanual_viperx_transfer_cube.xml"
    ee_xml = "bimanual_viperx_end_effector_transfer_cube.xml"
    entities = ("left_gripper", "right_gripper", "table", "cube")
    stages = ("grasp", "lift", "transfer")
    object_dim = 7
    CUBE_Z = 0.02  # resting height of the cube centre (ACT samples z = 0.05, mid-air; we place it at rest)
    expert_plan = staticmethod(transfer_cube_plan)

    @staticmethod
    def sample_objects(rng):
        # ACT's ranges: x in [0, 0.2], y in [0.4, 0.6].
        return _pose(rng, (0.0, 0.2), (0.4, 0.6), TransferCube.CUBE_Z)

    @staticmethod
    def geom_entity(geom):
        if geom == "table":
            return "table"
        if geom == "red_box":
            return "cube"
        return arm_entity(geom)

    def stage_flags(self, pairs):
        touch = self.touching(pairs)
        right = ("cube", "right_gripper") in touch
        left = ("cube", "left_gripper") in touch
        on_table = ("cube", "table") in touch
        # "transfer" needs the handover finished: the left gripper holds the cube off the table and the
        # right one has let go (ACT's check, left touches and no table, already fires while both hold it).
        return np.array(
            [right, (left or right) and not on_table, left and not right and not on_table], dtype=np.uint8
        )


@TASKS.register("insertion", config=TaskConfig)
class Insertion(AlohaTask):
    """The left arm picks up the socket, the right arm the peg; the peg is inserted in mid-air."""

    name = "insertion"
    xml = "bimanual_viperx_insertion.xml"
    ee_xml = "bimanual_viperx_end_effector_insertion.xml"
    entities = ("left_gripper", "right_gripper", "table", "peg", "socket")
    stages = ("grasp", "contact", "insert")
    object_dim = 14
    PEG_Z = 0.01
    SOCKET_Z = 0.022
    expert_plan = staticmethod(insertion_plan)

    @staticmethod
    def sample_objects(rng):
        # ACT's ranges: peg x in [0.1, 0.2], socket x in [-0.2, -0.1], both y in [0.4, 0.6].
        peg = _pose(rng, (0.1, 0.2), (0.4, 0.6), Insertion.PEG_Z)
        socket = _pose(rng, (-0.2, -0.1), (0.4, 0.6), Insertion.SOCKET_Z)
        return np.concatenate([peg, socket])

    @staticmethod
    def geom_entity(geom):
        if geom == "table":
            return "table"
        if geom == "red_peg":
            return "peg"
        if geom.startswith("socket-") or geom == "pin":
            return "socket"
        return arm_entity(geom)

    def stage_flags(self, pairs):
        touch = self.touching(pairs)
        pin = frozenset(("red_peg", "pin")) in pairs  # the peg reaches the pin inside the socket
        held = ("left_gripper", "socket") in touch and ("peg", "right_gripper") in touch
        off_table = ("peg", "table") not in touch and ("socket", "table") not in touch
        contact = ("peg", "socket") in touch
        return np.array([held and off_table, contact and off_table, pin], dtype=np.uint8)
