"""Scripted experts for the simulated tasks (our own waypoints).

An expert plans waypoints for both grippers in end-effector (mocap) space from the object poses, rolls
them out on the task's end-effector model (mocap bodies welded to the grippers), records the joint
trajectory, and that trajectory is then replayed in joint space on the task's joint-position model.
Only episodes whose joint replay succeeds are kept as demonstrations.

MuJoCo facts this rests on (measured with mujoco 4.0.1):

* Since MuJoCo 3.0 the weld constraint's rotational part is much weaker (weld scaling changed; mujoco
  issue #1483): with the shipped torquescale of 1 the grippers do not follow the mocap orientation
  (15 degrees off at a 60 degree tilt) and the experts mostly fail. We raise each weld's torquescale
  (``eq_data[10]``) at load.
* The weld's relative pose puts the mocap point about 2 cm inside the fingertips. At reset we place the
  mocap where the weld is already satisfied, so the arm does not jump at t = 0.
* Joint replay sags a few millimetres under load (weak wrist actuators) against the end-effector
  rollout, so the scripts approach slowly, settle before closing, approach slightly low and overlap
  the fingers generously at the handover.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from bikc.envs.aloha import (
    AlohaTask,
    ContactMap,
    assets_dir,
    configure_rendering,
    gripper_ctrl,
    joint_qpos,
    place_robot_and_objects,
)
from bikc.envs.aloha import joint_action_to_ctrl as joint_action_ctrl
from bikc.envs.rotations import quat_conj, quat_from_axis_angle, quat_mul, quat_rotate, quat_slerp
from bikc.robot import JOINTS

EXPERT_VERSION = "bikc-expert-1"  # episodes of a handover revision > 1 say bikc-expert-1-handover<revision>
# The Transfer experts' receiver at the handover: its mocap (dx, dz) from the meet point, dx along the
# picker's side (finger overlap), dz down (the cube hangs about 1.3 cm under the picker's mocap in the
# end-effector rollout and sags a few mm more in joint replay). Revision 1 centred the cube between the
# receiver's fingers; in closed loop the learned policies grasp the cube a few mm higher or lower than the
# expert (it hangs up to 1.5 cm lower), and revision 1's handover loses a cube hanging 5 mm lower in 3 of
# 12 joint replays (10 mm: 7 of 12). Revision 2 (5 mm less overlap, 6 mm lower) keeps all 12 from a cube
# 10 mm higher to 5 mm lower and 6 of 12 at 10 mm lower (the grasp's cube_dz moved -0.002 .. 0.018 around
# its 0.008, seeds 100-111), and BiKC+ trained on its demonstrations drops the cube far less (README).
HANDOVER = {1: (-0.028, -0.022), 2: (-0.023, -0.028)}
HANDOVER_REVISION = max(HANDOVER)  # the current one (task.expert_revision: null)
OPEN, CLOSED = 1.0, 0.0
WELD_TORQUESCALE = 10  # index into a weld constraint's eq_data


@dataclass
class Waypoint:
    t: int
    xyz: np.ndarray
    quat: np.ndarray
    gripper: float


def interpolate(waypoints: Sequence[Waypoint], t: int) -> tuple[np.ndarray, np.ndarray, float]:
    """Piecewise-linear position and gripper, slerped orientation, held after the last waypoint."""
    if t <= waypoints[0].t:
        w = waypoints[0]
        return w.xyz, w.quat, w.gripper
    for a, b in zip(waypoints[:-1], waypoints[1:], strict=True):
        if a.t <= t <= b.t:
            f = (t - a.t) / max(b.t - a.t, 1)
            return (
                a.xyz + f * (b.xyz - a.xyz),
                quat_slerp(a.quat, b.quat, f),
                a.gripper + f * (b.gripper - a.gripper),
            )
    w = waypoints[-1]
    return w.xyz, w.quat, w.gripper


class EndEffectorSim:
    """The task's end-effector model: grippers follow two mocap bodies through weld constraints."""

    def __init__(self, task: type[AlohaTask], torquescale: float = 20.0, render_quality: str = "fast",
                 roll_stiffness: float = 1.0) -> None:
        from dm_control import mujoco

        self.physics = mujoco.Physics.from_xml_path(str(assets_dir() / task.ee_xml))
        configure_rendering(self.physics, render_quality)
        # Stiffen the welds' rotation (see the module docstring). A weld's eq_data is anchor (3),
        # relative pose (3 + 4), torquescale (1) and, in MuJoCo 4, one more entry: index 10 is the
        # torquescale (measured: setting index 11 leaves a 15 degree orientation error, index 10 removes it).
        self.physics.model.eq_data[:, WELD_TORQUESCALE] = torquescale
        self.n_substeps = int(round(0.02 / self.physics.model.opt.timestep))
        m = self.physics.model
        # With the wrist straight, forearm roll and wrist rotation turn about nearly the same axis: the
        # weld fixes their sum, not their difference, which drifted freely and in ~1 episode of 7 wound
        # both to their +-pi limits (the same gripper pose, far away in joint space: a needless mode in the
        # demonstrations). A weak spring towards 0 on these two joints (of the end-effector model only)
        # removes that drift: 0 of 64 seeds wind up, and the joint replays still all succeed.
        rolls = [m.name2id(f"vx300s_{s}/{j}", "joint") for s in ("left", "right") for j in ("forearm_roll", "wrist_rotate")]
        m.jnt_stiffness[rolls] = roll_stiffness
        self._gripper_body = [m.name2id(f"vx300s_{s}/gripper_link", "body") for s in ("left", "right")]
        self.contacts = ContactMap(self.physics, task.entities, task.geom_entity)

    def reset(self, object_pose: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """Place robot and objects; put each mocap where its weld holds. Returns the mocap poses."""
        place_robot_and_objects(self.physics, object_pose)
        d, m = self.physics.data, self.physics.model
        poses = []
        for k, body in enumerate(self._gripper_body):
            g_pos, g_quat = d.xpos[body].copy(), d.xquat[body].copy()
            rel_pos, rel_quat = m.eq_data[k, 3:6], m.eq_data[k, 6:10]
            # The weld holds when gripper = mocap * relpose, so mocap = gripper * relpose^-1.
            q = quat_mul(g_quat, quat_conj(rel_quat))
            p = g_pos - quat_rotate(q, rel_pos)
            d.mocap_pos[k], d.mocap_quat[k] = p, q
            poses.append((p.copy(), q.copy()))
        d.ctrl[:] = [gripper_ctrl(OPEN), -gripper_ctrl(OPEN)] * 2
        return poses

    def step(self, left: tuple[np.ndarray, np.ndarray, float], right: tuple[np.ndarray, np.ndarray, float]) -> None:
        d = self.physics.data
        for k, (xyz, quat, grip) in enumerate((left, right)):
            d.mocap_pos[k] = xyz
            d.mocap_quat[k] = quat
            g = gripper_ctrl(grip)
            d.ctrl[2 * k : 2 * k + 2] = [g, -g]
        self.physics.step(self.n_substeps)


@dataclass
class ExpertPlan:
    left: list[Waypoint]
    right: list[Waypoint]


def _wp(t, xyz, quat, g):
    return Waypoint(int(t), np.asarray(xyz, dtype=float), np.asarray(quat, dtype=float), float(g))


# Shoulder positions (x, y) of the two arms in the ALOHA scenes; each arm faces the table centre.
SHOULDER_XY = {"left": (-0.469, 0.5), "right": (0.469, 0.5)}


def facing(quat: np.ndarray, target: np.ndarray, arm: str) -> np.ndarray:
    """``quat`` turned about the world z axis by the arm's yaw towards ``target``.

    A grasp orientation fixed in the world (as in ACT's scripted policy) makes the arm's waist yaw show up
    as forearm-roll and wrist-rotate motions of up to ~1.5 rad that depend on the object's position in a
    way that is hard to learn from 50 demonstrations; turning the gripper with the waist keeps those two
    joints within ~0.2 rad (measured over 20 seeds) and leaves the grasps as reliable.
    """
    bx, by = SHOULDER_XY[arm]
    forward = -1.0 if arm == "right" else 1.0
    psi = np.degrees(np.arctan2(target[1] - by, forward * (target[0] - bx))) * forward
    return quat_mul(quat_from_axis_angle([0, 0, 1], psi), quat)


def _pick(obj_xyz: np.ndarray, grasp: np.ndarray, quat: np.ndarray, jitter) -> list[Waypoint]:
    """Approach from 9 cm above (jittered), descend slowly, settle, close, hold: t = 90 .. 175."""
    return [
        _wp(90, obj_xyz + [0, 0, 0.09] + jitter(), quat, OPEN),
        _wp(130, grasp + [0, 0, 0.01], quat, OPEN),
        _wp(145, grasp, quat, OPEN),
        _wp(165, grasp, quat, CLOSED),
        _wp(175, grasp, quat, CLOSED),
    ]


def transfer_cube_plan(obj: np.ndarray, start: list[tuple[np.ndarray, np.ndarray]], rng: np.random.Generator | None, noise: float,
                       revision: int = HANDOVER_REVISION) -> ExpertPlan:
    """Right gripper picks the cube from above (tilted), meets the left gripper mid-air, hands over."""
    return _handover_plan(obj, start, _jitter(rng, noise), picker="right", revision=revision)


def transfer_cube_left_plan(obj: np.ndarray, start: list[tuple[np.ndarray, np.ndarray]], rng: np.random.Generator | None, noise: float,
                            revision: int = HANDOVER_REVISION) -> ExpertPlan:
    """Transfer Cube mirrored: the left gripper picks the cube and hands it over to the right one."""
    return _handover_plan(obj, start, _jitter(rng, noise), picker="left", revision=revision)


def _handover_plan(obj: np.ndarray, start: list[tuple[np.ndarray, np.ndarray]], jitter, picker: str,
                   revision: int = HANDOVER_REVISION) -> ExpertPlan:
    """The picker gripper takes the cube from above (tilted 60 degrees), meets the other one mid-air with the
    cube, and lets go once the receiver (fingers closing vertically) holds it; both retreat. ``s`` is the
    picker's side (+1 right, -1 left): the two modes are mirror images in x. ``revision`` picks the
    receiver's place at the handover (:data:`HANDOVER`)."""
    if revision not in HANDOVER:
        raise ValueError(f"no handover expert revision {revision}; the revisions are {sorted(HANDOVER)}")
    hand_dx, hand_dz = HANDOVER[revision]
    cube = obj[:3].copy()
    (l0, lq0), (r0, rq0) = start
    s = 1.0 if picker == "right" else -1.0
    p0, pq0, q0, qq0 = (r0, rq0, l0, lq0) if picker == "right" else (l0, lq0, r0, rq0)
    meet = np.array([0.0, 0.5, 0.25]) + jitter()
    pick = quat_mul(quat_from_axis_angle([0, 1, 0], -60.0 * s), pq0)  # tilt the picker down
    receive = quat_mul(quat_from_axis_angle([1, 0, 0], 90.0), qq0)  # the receiver's fingers close vertically
    grasp = cube + np.array([0.0, 0.0, P["cube_dz"]])
    picker_wps = [
        _wp(0, p0, pq0, OPEN),
        *_pick(cube, grasp, facing(pick, cube, picker), jitter),
        _wp(230, meet, pick, CLOSED),
        _wp(300, meet, pick, CLOSED),
        _wp(315, meet, pick, OPEN),
        _wp(350, meet + [0.12 * s, 0, 0.02], pick, OPEN),
        _wp(400, meet + [0.12 * s, 0, 0.02], pick, OPEN),
    ]
    hand = meet + np.array([s * hand_dx, 0.0, hand_dz])
    receiver_wps = [
        _wp(0, q0, qq0, OPEN),
        _wp(140, meet + [-0.12 * s, 0, 0.0] + jitter(), receive, OPEN),
        _wp(240, meet + [-0.10 * s, 0, 0.0], receive, OPEN),
        _wp(270, hand, receive, OPEN),
        _wp(280, hand, receive, OPEN),
        _wp(300, hand, receive, CLOSED),
        _wp(330, hand, receive, CLOSED),
        _wp(370, hand + [-0.08 * s, 0, 0.0], receive, CLOSED),
        _wp(400, hand + [-0.08 * s, 0, 0.0], receive, CLOSED),
    ]
    if picker == "right":
        return ExpertPlan(left=receiver_wps, right=picker_wps)
    return ExpertPlan(left=picker_wps, right=receiver_wps)


def insertion_plan(obj: np.ndarray, start: list[tuple[np.ndarray, np.ndarray]], rng: np.random.Generator | None, noise: float) -> ExpertPlan:
    """Left gripper picks the socket, right gripper the peg; both lift, meet, and the peg goes in."""
    peg, socket = obj[:3].copy(), obj[7:10].copy()
    (l0, lq0), (r0, rq0) = start
    jitter = _jitter(rng, noise)
    meet = np.array([0.0, 0.5, 0.15]) + jitter()
    r_pick = quat_mul(quat_from_axis_angle([0, 1, 0], -60.0), rq0)
    l_pick = quat_mul(quat_from_axis_angle([0, 1, 0], 60.0), lq0)
    peg_grasp = peg + np.array([0.0, 0.0, -0.002])
    sock_grasp = socket + np.array([0.0, 0.0, -0.002])
    right = [
        _wp(0, r0, rq0, OPEN),
        *_pick(peg, peg_grasp, facing(r_pick, peg, "right"), jitter),
        _wp(230, meet + [0.12, 0, P["ins_dz"]], r_pick, CLOSED),
        _wp(250, meet + [0.12, 0, P["ins_dz"]], r_pick, CLOSED),
        _wp(330, meet + [P["ins_dx"], 0, P["ins_dz"]], r_pick, CLOSED),
        _wp(400, meet + [P["ins_dx"], 0, P["ins_dz"]], r_pick, CLOSED),
    ]
    left = [
        _wp(0, l0, lq0, OPEN),
        *_pick(socket, sock_grasp, facing(l_pick, socket, "left"), jitter),
        _wp(230, meet + [-0.12, 0, 0.0], l_pick, CLOSED),
        _wp(250, meet + [-0.12, 0, 0.0], l_pick, CLOSED),
        _wp(330, meet + [-0.06, 0, 0.0], l_pick, CLOSED),
        _wp(400, meet + [-0.06, 0, 0.0], l_pick, CLOSED),
    ]
    return ExpertPlan(left=left, right=right)


# Offsets (m) tuned on joint replay with mujoco 4.0.1 (100 seeds each, see tests and the README):
# cube_dz: mocap height over the cube centre at the grasp; ins_dx / ins_dz: right mocap at the end of the
# insertion, relative to the meet point (ins_dz lifts the peg to the socket's axis: the socket hangs lower
# in its gripper).
P = {"cube_dz": 0.008, "ins_dx": 0.0, "ins_dz": 0.005}

def _jitter(rng: np.random.Generator | None, noise: float):
    def draw() -> np.ndarray:
        if rng is None or noise <= 0:
            return np.zeros(3)
        return rng.normal(0.0, noise, size=3)

    return draw


class InsertionServo:
    """Insertion's expert revision 2: while the peg approaches the socket, the right arm's joint targets are
    corrected so that the peg's tip meets the socket's axis.

    The end-effector plan is open-loop in the grippers' poses, but in the joint replay peg and socket hang
    and swing in the fingers (the tip's offset across the socket's axis moves by up to 3 cm between steps
    250 and 300), and revision 1's replays miss the sleeve in about 4 of 10 seeds. From step ``start`` to
    ``stop`` the servo integrates the tip's offset across the socket's axis, measured in the replay's own
    state (``gain`` of it a step), into a displacement of the right gripper, held after ``stop``, and maps
    it to the right arm's six joints through the arm's position Jacobian (least squares). Measured on 60
    seeds from 8 x 10^8 with DART 0.01: 33 of 60 replays succeed without it, 52 with gain 0.02 or 0.05.
    One servo per episode (it keeps the integral)."""

    ARM_JOINTS = ("waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate")
    RIGHT_ARM = slice(7, 13)  # the right arm's joints in the 14-value action

    def __init__(self, start: int = 255, stop: int = 330, gain: float = 0.02) -> None:
        self.start, self.stop, self.gain = int(start), int(stop), float(gain)
        self.displacement = np.zeros(3)
        self._ids: tuple[object, int, list[int]] | None = None  # (model, gripper body id, arm dof addresses)

    @staticmethod
    def tip_offset(object_state: np.ndarray) -> np.ndarray:
        """World vector from the socket's axis to the peg's tip nearest the socket, across the axis (3,)."""
        o = np.asarray(object_state, dtype=np.float64)
        peg, peg_q, sock, sock_q = o[0:3], o[3:7], o[7:10], o[10:14]
        u = quat_rotate(peg_q, np.array([1.0, 0.0, 0.0]))
        tip = min((peg + 0.06 * u, peg - 0.06 * u), key=lambda p: float(np.linalg.norm(p - sock)))  # the peg is 12 cm long
        local = quat_rotate(quat_conj(sock_q), tip - sock)
        return quat_rotate(sock_q, np.array([0.0, local[1], local[2]]))

    def __call__(self, t: int, physics, object_state: np.ndarray) -> np.ndarray:
        """The correction (14,) to add to the expert's joint target at step ``t``; ``physics`` holds the
        replay's current state (its right arm's Jacobian is read from it)."""
        out = np.zeros(JOINTS)
        if t < self.start:
            return out
        if t < self.stop:
            self.displacement -= self.gain * self.tip_offset(object_state)
        if not self.displacement.any():
            return out
        import mujoco

        m, d = physics.model, physics.data
        mujoco.mj_kinematics(m.ptr, d.ptr)
        mujoco.mj_comPos(m.ptr, d.ptr)
        if self._ids is None or self._ids[0] is not m.ptr:  # looked up once per model, not every step
            self._ids = (m.ptr, m.name2id("vx300s_right/gripper_link", "body"),
                         [int(m.jnt_dofadr[m.name2id(f"vx300s_right/{j}", "joint")]) for j in self.ARM_JOINTS])
        _, body, dofs = self._ids
        jac = np.zeros((3, m.nv))
        mujoco.mj_jacBody(m.ptr, d.ptr, jac, None, body)
        out[self.RIGHT_ARM] = np.linalg.lstsq(jac[:, dofs], self.displacement, rcond=None)[0]
        return out


@dataclass
class ExpertEpisode:
    actions: np.ndarray  # (T, 14) joint targets with normalized gripper commands
    ee_stage_flags: np.ndarray  # (T, S) stage predicates during the end-effector rollout
    # a revision whose replay corrects itself (InsertionServo): called each replay step with (t, physics,
    # object_state), it gives what to add to actions[t]; None: the replay plays ``actions`` as they are
    servo: object | None = None

    def target(self, t: int, physics, object_state: np.ndarray) -> np.ndarray:
        """The expert's joint target at replay step ``t`` (``actions[t]``, corrected by the servo if any)."""
        a = self.actions[t].astype(np.float64)
        return a if self.servo is None else a + self.servo(t, physics, object_state)


def plan_episode(task: AlohaTask, seed: int, noise: float = 0.0, ee: EndEffectorSim | None = None) -> ExpertEpisode:
    """Roll the scripted expert out in end-effector space; return the joint trajectory to replay.

    The action at step t is the joint configuration the end-effector rollout reached after step t
    (arm joints) with the commanded, normalized gripper values.
    """
    ee = ee or EndEffectorSim(type(task), render_quality=task.cfg.render_quality)
    task.new_episode()  # the rollout below reads the task's stage predicates
    obj = task.object_pose_for_seed(seed)
    start = ee.reset(obj)
    rng = np.random.default_rng([seed, 1]) if noise > 0 else None
    mode = task.demo_mode(seed)  # a multi-modal task's expert picks its behaviour mode by the seed
    kw = ({} if mode is None else {"mode": mode}) | ({"revision": task.expert_revision()} if len(task.expert_revisions) > 1 else {})
    plan = task.expert_plan(obj, start, rng, noise, **kw)
    T = task.cfg.episode_len
    actions = np.zeros((T, JOINTS), dtype=np.float32)
    flags = np.zeros((T, len(task.stages)), dtype=np.uint8)
    for t in range(T):
        left = interpolate(plan.left, t + 1)
        right = interpolate(plan.right, t + 1)
        ee.step(left, right)
        q = joint_qpos(ee.physics)
        actions[t] = q
        actions[t, 6], actions[t, 13] = left[2], right[2]
        flags[t] = task.stage_flags(ee.contacts.geom_pairs(ee.physics))
    return ExpertEpisode(actions=actions, ee_stage_flags=flags, servo=task.expert_servo())


def check_seed(task: AlohaTask, seed: int, ee: EndEffectorSim, noise: float = 0.0) -> tuple[bool, bool]:
    """(end-effector rollout succeeded, joint replay succeeded) for one seed, without rendering."""
    from bikc.envs.metrics import episode_stages

    plan = plan_episode(task, seed, noise=noise, ee=ee)
    ee_ok = episode_stages(plan.ee_stage_flags, task.cfg.stage_min_steps).success
    task.reset(seed)
    flags = []
    for t in range(len(plan.actions)):
        a = plan.target(t, task.physics, task.object_state())
        task.physics.data.ctrl[:] = joint_action_ctrl(a)
        task.physics.step(task.n_substeps)
        flags.append(task.stage_flags(task.contacts.geom_pairs(task.physics)))
    joint_ok = episode_stages(np.stack(flags), task.cfg.stage_min_steps).success
    return ee_ok, joint_ok
