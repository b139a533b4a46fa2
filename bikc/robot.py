"""The bimanual ALOHA joint layout every part of bikc shares: per arm 6 joints and the gripper, left arm
first (``q[0:7]`` left, ``q[7:14]`` right); actions, joint states and keyposes all use it."""

from __future__ import annotations

ARM = 7  # joint values per arm: 6 joints + the (normalized) gripper
JOINTS = 2 * ARM  # the joint vector of both arms
ARM_SLICE = {"left": slice(0, ARM), "right": slice(ARM, JOINTS)}
ARM_JOINT_IDX = [i for i in range(JOINTS) if i % ARM != ARM - 1]  # the 12 arm joints, grippers left out
