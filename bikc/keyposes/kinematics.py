"""Forward kinematics of the two vx300s arms on the MuJoCo model (not a hand-written robot model)."""

from __future__ import annotations

import numpy as np

from bikc.envs.aloha import GRIPPER_POS_CLOSE, GRIPPER_POS_OPEN, assets_dir
from bikc.robot import ARM_SLICE  # noqa: F401  - re-exported

ARMS = ("left", "right")
# Joint-vector slices of each arm in the 14-D layout, and the 16-D MuJoCo qpos indices they map to.


class ArmKinematics:
    """Gripper positions from 14-D joint vectors, by MuJoCo's own kinematics on the ALOHA model."""

    # Tool point in the gripper link frame: between the fingers, near the fingertips (the mocap point).
    TOOL_OFFSET = np.array([0.1347, 0.0, 0.0])

    def __init__(self, xml: str = "bimanual_viperx_transfer_cube.xml", site: str = "gripper_link") -> None:
        from bikc.envs.gl import ensure_gl

        ensure_gl()
        from dm_control import mujoco

        self.physics = mujoco.Physics.from_xml_path(str(assets_dir() / xml))
        m = self.physics.model
        self._bodies = [m.name2id(f"vx300s_{a}/{site}", "body") for a in ARMS]

    def gripper_positions(self, joints: np.ndarray) -> np.ndarray:
        """(T, 14) joint vectors -> (T, 2, 3) world positions of the left and right tool points."""
        import mujoco as mj

        joints = np.asarray(joints, dtype=np.float64)
        out = np.zeros((len(joints), 2, 3))
        qpos = self.physics.data.qpos
        for t, q in enumerate(joints):
            qpos[0:6] = q[0:6]
            qpos[8:14] = q[7:13]
            finger = [GRIPPER_POS_CLOSE + g * (GRIPPER_POS_OPEN - GRIPPER_POS_CLOSE) for g in (q[6], q[13])]
            qpos[6], qpos[7], qpos[14], qpos[15] = finger[0], -finger[0], finger[1], -finger[1]
            mj.mj_kinematics(self.physics.model.ptr, self.physics.data.ptr)
            for k, b in enumerate(self._bodies):
                rot = self.physics.data.xmat[b].reshape(3, 3)
                out[t, k] = self.physics.data.xpos[b] + rot @ self.TOOL_OFFSET
        return out
