"""Simulated bimanual ALOHA tasks on gym-aloha's MJCF assets, through dm_control's MuJoCo bindings.

Conventions (ALOHA / ACT): 50 Hz control (10 physics steps of 2 ms), 400 steps an episode; a 14-D joint
vector per step [left arm 6, left gripper 1, right arm 6, right gripper 1] with grippers normalized to
[0, 1] (0 closed, 1 open). Actions are joint targets in the same layout.

Every env owns its physics and its random state: ``reset(seed)`` is deterministic and several envs in
one process never share pose state (gym-aloha's tasks read a module-global ``BOX_POSE``; we do not).
"""

from __future__ import annotations

import itertools
import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from bikc.envs.gl import ensure_gl
from bikc.errors import ConfigError
from bikc.robot import JOINTS

log = logging.getLogger(__name__)

FPS = 50
DT = 1.0 / FPS
CAMERAS = ("top", "angle", "front_close", "left_wrist", "right_wrist")

# The 16 actuated joints at reset: [waist, shoulder, elbow, forearm_roll, wrist_angle, wrist_rotate,
# left_finger, right_finger] per arm (gym-aloha's START_ARM_POSE).
START_ARM_POSE = np.array([0, -0.96, 1.16, 0, -0.3, 0, 0.02239, -0.02239] * 2, dtype=np.float64)

# Finger position range of the simulated (puppet) gripper, metres of finger travel.
GRIPPER_POS_CLOSE = 0.01844
GRIPPER_POS_OPEN = 0.05800
GRIPPER_CTRL_RANGE = (0.021, 0.057)  # the finger actuators' ctrlrange


def normalize_gripper_pos(x: np.ndarray | float) -> np.ndarray | float:
    return (x - GRIPPER_POS_CLOSE) / (GRIPPER_POS_OPEN - GRIPPER_POS_CLOSE)


def normalize_gripper_vel(v: np.ndarray | float) -> np.ndarray | float:
    return v / (GRIPPER_POS_OPEN - GRIPPER_POS_CLOSE)


def gripper_ctrl(a: np.ndarray | float) -> np.ndarray | float:
    """Normalized gripper command -> finger actuator target (ctrl = 0.01844 + a * 0.03956, clipped)."""
    return np.clip(GRIPPER_POS_CLOSE + np.asarray(a) * (GRIPPER_POS_OPEN - GRIPPER_POS_CLOSE), *GRIPPER_CTRL_RANGE)


def assets_dir() -> Path:
    import gym_aloha

    return Path(gym_aloha.__file__).resolve().parent / "assets"


@dataclass
class TaskConfig:
    """Settings shared by the simulated ALOHA tasks."""

    cameras: list[str] = field(default_factory=lambda: ["top"])
    resolution: list[int] = field(default_factory=lambda: [240, 320])  # [height, width]
    # "fast": shadows and multisampling off (about 9 ms a frame here); "full": the scene as shipped
    # (4096 shadow map, 4x multisampling; about 60 ms a frame). Train and evaluate with the same one.
    render_quality: Literal["fast", "full"] = "fast"
    episode_len: int = 400
    # A stage counts as reached once its predicate holds this many consecutive steps (robust to the
    # one-step contact flicker of a held object).
    stage_min_steps: int = 3
    # Evaluation-only generalization variants (bikc/envs/variants.py): any of colour, size, distractors
    variant: list[str] = field(default_factory=list)
    object_scale: float = 0.8  # the size variant's scale of the task's objects
    distractors: int = 3  # the distractors variant's number of objects
    # Multi-modal tasks (transfer_cube_modes): the share of demonstrations in the first behaviour mode
    mode_ratio: float = 0.5
    # The revision of the task's scripted expert that records demonstrations (its class attribute
    # expert_revisions lists them); null: the task's default. Transfer Cube: 1 = the earlier handover, 2 = the
    # current one and the default (bikc/envs/experts.py, HANDOVER). Insertion: 1 = the earlier expert, 2 =
    # the right arm servoed onto the socket's axis in the replay (InsertionServo) and the default. Recordings of another revision
    # get their own folder.
    expert_revision: int | None = None

    def __post_init__(self) -> None:
        bad = [c for c in self.cameras if c not in CAMERAS]
        if bad:
            raise ValueError(f"unknown camera(s) {bad}; the model has {list(CAMERAS)}")
        self.check_common()

    def check_common(self) -> None:
        from bikc.envs.variants import MAX_DISTRACTORS, VARIANTS

        bad_variant = [v for v in self.variant if v not in VARIANTS]
        if bad_variant:
            raise ValueError(f"unknown task.variant {bad_variant}; choose from {list(VARIANTS)}")
        if self.expert_revision is not None and (isinstance(self.expert_revision, bool) or not isinstance(self.expert_revision, int)
                                                 or self.expert_revision < 1):
            raise ValueError(f"task.expert_revision must be null (the task's default) or a revision number >= 1, got {self.expert_revision!r}")
        if not 0.0 <= self.mode_ratio <= 1.0:
            raise ValueError(f"task.mode_ratio must lie in [0, 1], got {self.mode_ratio}")
        if not 0.3 <= self.object_scale <= 2.0 or not 0 <= self.distractors <= MAX_DISTRACTORS:
            raise ValueError(f"task.object_scale must lie in [0.3, 2] and task.distractors in [0, {MAX_DISTRACTORS}], got "
                             f"{self.object_scale} / {self.distractors}")
        if len(self.resolution) != 2 or min(self.resolution) < 8:
            raise ValueError(f"resolution must be [height, width] with both >= 8, got {list(self.resolution)}")
        if self.episode_len < 1 or self.stage_min_steps < 1:
            raise ValueError("episode_len and stage_min_steps must be >= 1")


class ContactMap:
    """Maps MuJoCo geoms to task entities and turns the active contacts into an entity graph."""

    def __init__(self, physics: Any, entities: Sequence[str], geom_entity) -> None:
        self.entities = tuple(entities)
        self.pairs: tuple[tuple[str, str], ...] = tuple(itertools.combinations(self.entities, 2))
        self._pair_index = {frozenset(p): i for i, p in enumerate(self.pairs)}
        model = physics.model
        self.geom_names = [model.id2name(i, "geom") or "" for i in range(model.ngeom)]
        self.geom_to_entity = [geom_entity(n) for n in self.geom_names]

    def geom_pairs(self, physics: Any) -> set[frozenset[str]]:
        """Unordered pairs of geom names in contact now."""
        con = physics.data.contact
        n = physics.data.ncon
        return {frozenset((self.geom_names[a], self.geom_names[b])) for a, b in zip(con.geom1[:n], con.geom2[:n], strict=True)}

    def graph(self, physics: Any) -> np.ndarray:
        """A (P,) uint8 vector over ``pairs``: 1 where the two entities touch."""
        out = np.zeros(len(self.pairs), dtype=np.uint8)
        con = physics.data.contact
        n = physics.data.ncon
        for a, b in zip(con.geom1[:n], con.geom2[:n], strict=True):
            ea, eb = self.geom_to_entity[a], self.geom_to_entity[b]
            if ea is None or eb is None or ea == eb:
                continue
            out[self._pair_index[frozenset((ea, eb))]] = 1
        return out

    def edges(self, graph: np.ndarray) -> list[tuple[str, str]]:
        return [self.pairs[i] for i in np.flatnonzero(graph)]


def arm_entity(geom: str) -> str | None:
    """Gripper links (7_gripper .. 10_*_finger) of each arm are that arm's gripper entity; lower links
    are ignored (an elbow brushing the table is no contact of interest)."""
    for side in ("left", "right"):
        prefix = f"vx300s_{side}/"
        if geom.startswith(prefix):
            link = geom[len(prefix) :]
            num = link.split("_", 1)[0]
            return f"{side}_gripper" if num.isdigit() and int(num) >= 7 else None
    return None


class AlohaTask:
    """Base class of the simulated bimanual tasks (joint-position control).

    Subclasses set ``name``, ``xml``, ``ee_xml``, ``entities``, ``stages`` and implement
    ``sample_objects``, ``geom_entity`` and ``stage_flags``; a task with a scripted expert (what the
    record stage plays) implements ``expert_plan``.
    """

    name: str = ""
    xml: str = ""
    ee_xml: str = ""
    entities: tuple[str, ...] = ()
    stages: tuple[str, ...] = ()
    object_dim: int = 0  # length of the object-state vector (7 per free body: position + quaternion)
    object_bodies: tuple[str, ...] = ()  # the bodies of the task's objects (what the size variant scales)
    variant_colours: dict[str, list[float]] = {}  # geom -> rgba under the colour variant
    # keyposes.bimanual_merge: task resolves to this: "next" (an arm's keypose merged into the other arm's
    # later one heads for its next keypose) or "share" (bikc/keyposes/settings.py)
    bimanual_merge: str = "next"  # bikc.keyposes.settings.DEFAULT_BIMANUAL_MERGE (not imported: an import cycle)
    # keyposes.min_gap: task and a gripper_event rule's closing: task resolve to these (bikc/keyposes/settings.py;
    # not imported: an import cycle)
    keypose_min_gap: int = 10
    gripper_closing: str = "stop"
    # data.dart: task resolves to this: the std (rad) of the DART-style offset on the expert's replay
    dart: float = 0.0
    # trajectory.clock_steps: task resolves to this (0: no sub-stage clock for the trajectory generator)
    generator_clock_steps: int = 0
    # trajectory.max_steps: task (train.max_steps: task for a flat policy) resolves to this: the state configs'
    # training steps of the trajectory generator
    generator_max_steps: int = 20000
    # the revisions of the scripted expert (task.expert_revision picks one; default_expert_revision, or the
    # last, is the default); a task with more than one takes ``revision=`` in expert_plan; a recording of a
    # revision > 1 names it in its expert version (``-<expert_revision_name><revision>``)
    expert_revisions: tuple[int, ...] = (1,)
    default_expert_revision: int | None = None
    expert_revision_name: str = "handover"

    def __init__(self, cfg: TaskConfig | None = None, **_: Any) -> None:
        self.cfg = cfg or TaskConfig()
        ensure_gl()
        from dm_control import mujoco  # after ensure_gl: MuJoCo reads MUJOCO_GL on import

        if self.cfg.variant:
            from bikc.envs.variants import build_physics

            missing = [v for v, need in (("size", self.object_bodies), ("colour", self.variant_colours)) if v in self.cfg.variant and not need]
            if missing:
                raise ConfigError(f"task '{self.name}' does not support task.variant {missing} (it declares no "
                                  f"{'object_bodies' if 'size' in missing else 'variant_colours'})")
            self.physics = build_physics(str(assets_dir() / self.xml), list(self.cfg.variant), self.variant_colours,
                                         self.object_bodies, self.cfg.object_scale, self.cfg.distractors)
        else:
            self.physics = mujoco.Physics.from_xml_path(str(assets_dir() / self.xml))
        configure_rendering(self.physics, self.cfg.render_quality)
        self.n_substeps = int(round(DT / self.physics.model.opt.timestep))
        self.contacts = ContactMap(self.physics, self.entities, self.geom_entity)
        self.t = 0
        self.seed: int | None = None

    # -- task specifics ---------------------------------------------------------------------------
    @staticmethod
    def sample_objects(rng: np.random.Generator) -> np.ndarray:
        """Object free-joint poses (object_dim,) for a new episode."""
        raise NotImplementedError

    @staticmethod
    def geom_entity(geom: str) -> str | None:
        raise NotImplementedError

    def stage_flags(self, geom_pairs: set[frozenset[str]]) -> np.ndarray:
        """(S,) uint8: which stage predicates hold at this step."""
        raise NotImplementedError

    @classmethod
    def resolve_expert_revision(cls, value: int | None) -> int:
        """The expert revision ``task.expert_revision: value`` names (null: the task's default, the latest
        unless the task says otherwise); a clear error for one this task does not have."""
        default = cls.default_expert_revision or cls.expert_revisions[-1]
        if value is None:
            return default
        if value not in cls.expert_revisions:
            raise ConfigError(f"task.expert_revision={value}: task '{cls.name}' has scripted expert revision(s) "
                              f"{list(cls.expert_revisions)}; give one of them or null (the default, {default})")
        return int(value)

    def expert_revision(self) -> int:
        return self.resolve_expert_revision(self.cfg.expert_revision)

    @classmethod
    def expert_plan(cls, obj: np.ndarray, start: list, rng: np.random.Generator | None, noise: float):
        """The scripted expert's end-effector waypoints (a :class:`bikc.envs.experts.ExpertPlan`) for the
        object poses ``obj`` from the arms' start poses ``start``; ``noise`` (m) jitters the waypoints."""
        from bikc.errors import BikcError

        raise BikcError(f"task '{cls.name}' has no scripted expert to record demonstrations with: give data.path "
                        f"(e.g. episodes imported with tools/import_aloha.py), or implement {cls.__name__}.expert_plan")

    def expert_servo(self):
        """A fresh corrector for one joint replay of the expert (a revision whose replay corrects itself, as
        :class:`bikc.envs.experts.InsertionServo`), or None: the replay plays the planned targets as they are."""
        return None

    def new_episode(self) -> None:
        """Forget what a stateful task tracks over an episode (called by ``reset`` and before an expert's
        end-effector rollout, which reads the same stage predicates)."""

    def demo_mode(self, seed: int) -> str | None:
        """The behaviour mode the scripted expert shows for ``seed`` (multi-modal tasks; None: one mode)."""
        return None

    def touching(self, geom_pairs: set[frozenset[str]]) -> set[tuple[str, str]]:
        """Sorted entity pairs in contact, from unordered geom-name pairs."""
        out = set()
        for pair in geom_pairs:
            a, b = tuple(pair) if len(pair) == 2 else (next(iter(pair)),) * 2
            ea, eb = self.geom_entity(a), self.geom_entity(b)
            if ea and eb and ea != eb:
                out.add(tuple(sorted((ea, eb))))
        return out

    # -- episode ------------------------------------------------------------------------------
    def object_pose_for_seed(self, seed: int) -> np.ndarray:
        pose = self.sample_objects(np.random.default_rng(seed))
        if "size" in self.cfg.variant:  # the same positions, resting at the scaled objects' height
            pose = pose.copy()
            pose[2::7] *= self.cfg.object_scale
        return pose

    def reset(self, seed: int) -> dict[str, Any]:
        self.seed = int(seed)
        self.t = 0
        self.new_episode()
        pose = self.object_pose_for_seed(seed)
        if "distractors" in self.cfg.variant and self.cfg.distractors:  # their free joints follow the objects'
            pose = np.concatenate([pose, self._distractor_poses(seed).reshape(-1)])
        place_robot_and_objects(self.physics, pose)
        self.physics.data.ctrl[:] = START_ARM_POSE
        # One 2 ms physics step lets resting objects register their table contacts (at exactly zero
        # distance MuJoCo reports none), so the first contact graph is the true initial one.
        self.physics.step(1)
        return self.observe()

    def _distractor_poses(self, seed: int) -> np.ndarray:
        from bikc.envs.variants import distractor_poses

        model = self.physics.model
        first = model.jnt_qposadr[model.name2id("distractor_0_joint", "joint")]
        if first != 16 + self.object_dim:  # reset writes their poses right after the task's objects
            raise RuntimeError(f"{self.name}: distractor joints start at qpos {first}, expected {16 + self.object_dim}")
        heights = []
        for i in range(self.cfg.distractors):
            g = model.name2id(f"distractor_{i}", "geom")
            heights.append(model.geom_size[g][2] if model.geom_type[g] == 6 else model.geom_size[g][1])  # 6: box
        return distractor_poses(seed, self.cfg.distractors, np.asarray(heights))

    def step(self, action: np.ndarray) -> dict[str, Any]:
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (JOINTS,):
            raise ValueError(f"{self.name}: action must have shape ({JOINTS},), got {action.shape}")
        self.physics.data.ctrl[:] = joint_action_to_ctrl(action)
        self.physics.step(self.n_substeps)
        self.t += 1
        return self.observe()

    def observe(self, render: bool = True) -> dict[str, Any]:
        obs = {
            "qpos": joint_qpos(self.physics),
            "qvel": joint_qvel(self.physics),
            "object_state": self.object_state(),
            "contacts": self.contacts.graph(self.physics),
            "stages": self.stage_flags(self.contacts.geom_pairs(self.physics)),
        }
        obs["images"] = {c: self.render(c) for c in self.cfg.cameras} if render else {}
        return obs

    def object_state(self) -> np.ndarray:
        return self.physics.data.qpos[16 : 16 + self.object_dim].astype(np.float32).copy()

    def finger_positions(self) -> np.ndarray:
        """World position (m) of the point between each gripper's two finger links: (2, 3), left arm first."""
        xpos = self.physics.named.data.xpos
        return np.stack([(xpos[f"vx300s_{side}/left_finger_link"] + xpos[f"vx300s_{side}/right_finger_link"]) / 2
                         for side in ("left", "right")]).astype(np.float32)

    def pose_arms(self, q: np.ndarray) -> None:
        """Write the six arm joints of each arm of a joint state (14 values, the observation's layout) into
        this env's physics state; fingers, objects and derived quantities are left as they are."""
        q = np.asarray(q)
        for arm, base in ((0, 0), (1, 8)):  # physics: 6 arm joints, then the two finger slides, per arm
            self.physics.data.qpos[base : base + 6] = q[7 * arm : 7 * arm + 6]

    def fingers_for(self, qpos: np.ndarray) -> np.ndarray:
        """Finger positions (T, 2, 3), as :meth:`finger_positions` gives them, of recorded joint states
        (T, 14): each state posed by forward kinematics, nothing simulated; the env's own state is put back. A
        recorded state keeps one finger slide of each gripper (normalized); the other is mirrored, so while a
        gripper closes on an object that pushes its fingers apart unevenly the midpoint can be off by a few mm."""
        qpos = np.asarray(qpos, dtype=np.float64)
        if qpos.ndim != 2 or qpos.shape[1] != JOINTS:
            raise ValueError(f"{self.name}: joint states must have shape (T, {JOINTS}), got {qpos.shape}")
        from dm_control.mujoco.wrapper.mjbindings import mjlib

        data = self.physics.data
        saved = data.qpos.copy()
        out = np.zeros((len(qpos), 2, 3), dtype=np.float32)
        try:
            for t, q in enumerate(qpos):
                self.pose_arms(q)
                for arm, base in ((0, 0), (1, 8)):
                    finger = GRIPPER_POS_CLOSE + q[7 * arm + 6] * (GRIPPER_POS_OPEN - GRIPPER_POS_CLOSE)
                    data.qpos[base + 6 : base + 8] = (finger, -finger)
                mjlib.mj_kinematics(self.physics.model.ptr, data.ptr)  # body poses only: no contacts, no dynamics
                out[t] = self.finger_positions()
        finally:
            data.qpos[:] = saved
            mjlib.mj_kinematics(self.physics.model.ptr, data.ptr)  # the body poses of the env's own state again
        return out

    def render(self, camera: str) -> np.ndarray:
        h, w = self.cfg.resolution
        return self.physics.render(height=h, width=w, camera_id=camera)

    def close(self) -> None:
        free = getattr(self.physics, "free", None)
        if callable(free):
            free()


# -- shared physics helpers (used by both the joint-space env and the end-effector expert) ------------
def configure_rendering(physics: Any, quality: str) -> None:
    if quality == "fast":
        physics.model.vis.quality.shadowsize = 0
        physics.model.vis.quality.offsamples = 0


def place_robot_and_objects(physics: Any, object_pose: np.ndarray) -> None:
    with physics.reset_context():
        physics.data.qpos[:16] = START_ARM_POSE
        physics.data.qpos[16 : 16 + len(object_pose)] = object_pose


def joint_qpos(physics: Any) -> np.ndarray:
    q = physics.data.qpos
    return np.concatenate(
        [q[0:6], [normalize_gripper_pos(q[6])], q[8:14], [normalize_gripper_pos(q[14])]]
    ).astype(np.float32)


def joint_qvel(physics: Any) -> np.ndarray:
    v = physics.data.qvel
    return np.concatenate(
        [v[0:6], [normalize_gripper_vel(v[6])], v[8:14], [normalize_gripper_vel(v[14])]]
    ).astype(np.float32)


def joint_action_to_ctrl(action: np.ndarray) -> np.ndarray:
    gl, gr = gripper_ctrl(action[6]), gripper_ctrl(action[13])
    return np.concatenate([action[0:6], [gl, -gl], action[7:13], [gr, -gr]])


def first_sustained(flags: np.ndarray, min_steps: int) -> int:
    """Index of the first step that starts a run of ``min_steps`` consecutive true flags, or -1."""
    run = 0
    for i, f in enumerate(np.asarray(flags, dtype=bool)):
        run = run + 1 if f else 0
        if run >= min_steps:
            return i - min_steps + 1
    return -1


def check_cameras(cameras: Sequence[str]) -> None:
    bad = [c for c in cameras if c not in CAMERAS]
    if bad:
        raise ConfigError(f"unknown camera(s) {bad}; the ALOHA model has {list(CAMERAS)}")
