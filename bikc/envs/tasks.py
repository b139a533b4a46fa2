"""The paper's two simulated tasks (Sec. V-A, from ACT): Transfer Cube and Insertion."""

from __future__ import annotations

import numpy as np

from bikc.envs.aloha import AlohaTask, TaskConfig, arm_entity
from bikc.envs.experts import (
    HANDOVER_REVISION,
    InsertionServo,
    insertion_plan,
    transfer_cube_left_plan,
    transfer_cube_plan,
)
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
    object_bodies = ("box",)
    variant_colours = {"red_box": [0.1, 0.7, 0.2, 1.0]}  # a green cube
    CUBE_Z = 0.02  # resting height of the cube centre (ACT samples z = 0.05, mid-air; we place it at rest)
    expert_revisions = (1, 2)  # the handover's receiver pose (bikc/envs/experts.py, HANDOVER)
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


@TASKS.register("transfer_cube_modes", config=TaskConfig)
class TransferCubeModes(TransferCube):
    """Transfer Cube with multi-modal demonstrations (the paper's Cup Insertion study, Table III, in sim):
    either the right gripper picks the cube and hands it to the left one (mode ``right_first``, ACT's
    Transfer Cube) or the left picks it and hands it to the right (``left_first``), in the share
    ``task.mode_ratio`` : 1 - ratio, drawn per demonstration seed. The cube lies in the middle of the
    table, where both arms reach it, and where it lies says nothing about the mode: a policy sees the
    same observations in both and must commit to one. ``behaviour_mode()`` tells which one a rollout
    took (the first gripper to touch the cube); stage "transfer" is the cube held off the table by the
    other gripper alone."""

    name = "transfer_cube_modes"
    modes = ("right_first", "left_first")

    def __init__(self, cfg: TaskConfig | None = None, **kw) -> None:
        super().__init__(cfg, **kw)
        self.new_episode()

    def new_episode(self) -> None:
        self.first_holder: str | None = None
        self._lifting: tuple[str | None, int] = (None, 0)  # who holds the cube off the table alone, for how long

    @staticmethod
    def sample_objects(rng):
        return _pose(rng, (-0.06, 0.06), (0.45, 0.6), TransferCube.CUBE_Z)

    def demo_mode(self, seed: int) -> str:
        return self.modes[0] if np.random.default_rng([seed, 5]).random() < self.cfg.mode_ratio else self.modes[1]

    @staticmethod
    def expert_plan(obj, start, rng, noise, mode: str = "right_first", revision: int = HANDOVER_REVISION):
        return (transfer_cube_plan if mode == "right_first" else transfer_cube_left_plan)(obj, start, rng, noise, revision=revision)

    def behaviour_mode(self) -> str | None:
        """The mode this episode took: the first gripper to hold the cube off the table alone for
        ``stage_min_steps`` steps (a brush of the other gripper does not count; None: neither did)."""
        return None if self.first_holder is None else f"{self.first_holder}_first"

    def stage_flags(self, pairs):
        touch = self.touching(pairs)
        right = ("cube", "right_gripper") in touch
        left = ("cube", "left_gripper") in touch
        on_table = ("cube", "table") in touch
        alone = "right" if right and not left else "left" if left and not right else None
        if self.first_holder is None:
            who, n = self._lifting
            n = n + 1 if alone is not None and alone == who and not on_table else (1 if alone and not on_table else 0)
            self._lifting = (alone if n else None, n)
            if n >= self.cfg.stage_min_steps:
                self.first_holder = alone
        transfer = False  # the cube held off the table alone by the gripper that did not lift it first
        if self.first_holder is not None:
            transfer = (left if self.first_holder == "right" else right) and alone is not None and alone != self.first_holder
        return np.array([left or right, (left or right) and not on_table, transfer and not on_table], dtype=np.uint8)


@TASKS.register("insertion", config=TaskConfig)
class Insertion(AlohaTask):
    """The left arm picks up the socket, the right arm the peg; the peg is inserted in mid-air."""

    name = "insertion"
    xml = "bimanual_viperx_insertion.xml"
    ee_xml = "bimanual_viperx_end_effector_insertion.xml"
    entities = ("left_gripper", "right_gripper", "table", "peg", "socket")
    stages = ("grasp", "contact", "insert")
    object_dim = 14
    object_bodies = ("peg", "socket")
    # a green peg (and the socket's pin) in a yellow socket
    variant_colours = {"red_peg": [0.1, 0.7, 0.2, 1.0], "pin": [0.1, 0.7, 0.2, 1.0],
                       **{f"socket-{i}": [0.95, 0.8, 0.1, 1.0] for i in range(1, 5)}}
    # Both grasps fall within bimanual_min_gap and which comes last varies: with "next", the arm whose
    # grasp came first gets a later keypose (lift or the insertion pose) as its part of keypose 1 in some
    # demonstrations and its grasp in others; "share" keeps it the arm's own state at the grasp step.
    bimanual_merge = "share"
    # The grasp keypose where the grippers begin to close (keyposes.rules' gripper_event closing: task): the
    # arms at their grasp poses, the fingers open. Where they stop closing (the paper's rule) the fingers
    # have jammed on peg and socket at an opening that varies from one demonstration to the next (right
    # gripper 0.33-0.87 until the lift pulls the peg in) and the keypose predictor can only guess it. The
    # arm's stall, detected 6-30 steps late while the fingers close, would add a keypose then: min_gap 40
    # keeps one keypose per arm there.
    gripper_closing = "start"
    keypose_min_gap = 40
    # DART-style demonstrations (data.dart: task): the expert's replay drifts by a smooth 0.01 rad offset
    # and its recorded targets lead back; measured with the state BiKC+ on the tuning seeds, insert 53.3 -> 64.3%
    dart = 0.01
    # trajectory.clock_steps: task (the state BiKC+ config): the steps since the last keypose switch are an input
    # of the trajectory generator, up to 200. Both arms slow almost to a stop where they meet and restart slowly
    # (the expert's 20-step hold there); without the clock a learned generator that arrives where the expert
    # stood often stays until the episode ends (docs/results.md, "Insertion's sub-stage clock").
    generator_clock_steps = 200
    # trajectory.max_steps: task (the state configs, BiKC+'s and CP's generators, and BiKC's): 60000 steps, with
    # the 512 x 3 generator the state configs take on Insertion (configs/state/bikc_plus.yaml, task_overrides), in
    # the time 1024 x 3 trains 30000 (16-20 minutes here). Tuning seeds, 300 rollouts a training seed, pooled over
    # seeds 0-2: 1024 x 3 at 30000 -> 512 x 3 at 60000, BiKC+ 90.7 -> 92.1, CP 76.8 -> 83.1 (docs/results.md,
    # "How the state configs' recipe was chosen"). Before: 20000 -> 30000 steps at 1024 x 3, BiKC+ 85.2 -> 91.7.
    generator_max_steps = 60000
    PEG_Z = 0.01
    SOCKET_Z = 0.022
    # task.expert_revision: 2 (the default) servoes the right arm onto the socket's axis in the replay while
    # the peg approaches (bikc/envs/experts.py, InsertionServo: 52 of 60 replays succeed against 33); 1, the
    # earlier expert, replays the end-effector plan as it is
    expert_revisions = (1, 2)
    default_expert_revision = 2
    expert_revision_name = "servo"

    @staticmethod
    def expert_plan(obj, start, rng, noise, revision: int = 1):
        return insertion_plan(obj, start, rng, noise)

    def expert_servo(self):
        """A fresh servo for one replay of revision 2 (None for revision 1)."""
        return InsertionServo() if self.expert_revision() == 2 else None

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
