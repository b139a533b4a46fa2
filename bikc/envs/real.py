"""The real ALOHA rig as a task: its observation layout, with no simulator behind it.

A run trained with ``task.name: aloha_real`` (``configs/real/``) reads the real rig's four cameras
``cam_high``, ``cam_low``, ``cam_left_wrist``, ``cam_right_wrist`` and its 14-d joint state (6 joints and
the normalized gripper per arm, left then right: the same layout as the simulated tasks). Its data come
from the rig's own HDF5 episodes (``tools/import_aloha.py --task aloha_real --resize 120x160``) and it is
deployed through the policy server (``tools/serve.py``); there is nothing to record or evaluate here, and
building it as an environment says so.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from bikc.envs.aloha import TaskConfig
from bikc.errors import BikcError
from bikc.registry import TASKS

REAL_CAMERAS = ("cam_high", "cam_low", "cam_left_wrist", "cam_right_wrist")


@dataclass
class RealTaskConfig(TaskConfig):
    """The simulated tasks' settings (one settings class for every task), with the rig's cameras and the
    paper's real-world image size (4 x 120x160, downscaled from 480x640)."""

    cameras: list[str] = field(default_factory=lambda: list(REAL_CAMERAS))
    resolution: list[int] = field(default_factory=lambda: [120, 160])

    def __post_init__(self) -> None:
        bad = [c for c in self.cameras if c not in REAL_CAMERAS]
        if bad:
            raise ValueError(f"unknown camera(s) {bad} for the real rig; it has {list(REAL_CAMERAS)}")
        if self.variant or self.mode_ratio != 0.5:
            raise ValueError("task.variant and task.mode_ratio are settings of the simulated tasks, not of aloha_real")
        self.check_common()


@TASKS.register("aloha_real", config=RealTaskConfig)
class AlohaReal:
    """The real bimanual ALOHA: no simulator, no scripted expert, no stage detector."""

    name = "aloha_real"
    entities = ("left_gripper", "right_gripper", "table")
    stages: tuple[str, ...] = ()  # success on the rig is judged by whoever runs it
    object_dim = 0  # the rig has no object poses: state configs do not apply
    simulated = False  # nothing to record or evaluate in: the pipeline asks for data.path

    def __init__(self, cfg: RealTaskConfig | None = None, **_: object) -> None:
        raise BikcError("task 'aloha_real' is the real robot and has no simulator: train on its episodes "
                        "(data.path, imported with tools/import_aloha.py --task aloha_real), leave 'record' "
                        "and 'evaluate' out of stages (configs/real/ does), and run it on the rig through "
                        "tools/serve.py --run RUN")
