"""Gymnasium environments of the simulated tasks, in gym-aloha's observation layout.

``gymnasium.make("bikc/TransferCube-v0")`` and ``"bikc/Insertion-v0"`` (registered when this module is
imported, as gym-aloha's are when it is: ``import bikc.envs.gym``; or in one call,
``gymnasium.make("bikc.envs.gym:bikc/TransferCube-v0")``) wrap the same tasks bikc records and
evaluates on:

* observations as gym-aloha lays them out: ``obs_type="pixels"`` gives ``{"top": HxWx3 uint8}``,
  ``"pixels_agent_pos"`` (the default) ``{"pixels": {camera: image}, "agent_pos": (14,) float64}``, and
  ``"state"`` (which gym-aloha leaves unimplemented) ``{"agent_pos", "environment_state"}``, the joint
  state and the objects' poses, LeRobot's names for them;
* actions: 14 joint targets (6 joints and the normalized gripper per arm), float32, the layout of
  gym-aloha's action space; the bounds are the joints' (+-pi, gripper [0, 1]) instead of gym-aloha's
  [-1, 1], which its own scripted actions leave;
* ``reset(seed=s)`` places the objects exactly as bikc's recorder and runner do for seed ``s``;
* reward: the number of the task's stages reached so far (gym-aloha's staged reward); ``terminated``
  once the last stage's predicate has held for the task's ``stage_min_steps`` steps, where bikc's
  runner stops an episode; truncation at ``episode_len`` (400) steps by gymnasium's TimeLimit;
* ``info``: ``is_success`` and ``stages`` (each stage reached, cumulative: every earlier stage first,
  as the results tables count them), ``stage_flags`` (this step's raw predicates), ``seed``, ``t``;
* ``render()``: the top camera at the visualization size.

:class:`BikcPolicy` drives these environments (or anything with the same observations) from a plain
gymnasium loop with a trained run, or with any bikc policy.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from bikc.envs.aloha import FPS, TaskConfig
from bikc.robot import ARM, JOINTS

ENV_IDS = {"bikc/TransferCube-v0": "transfer_cube", "bikc/Insertion-v0": "insertion"}
OBS_TYPES = ("pixels", "pixels_agent_pos", "state")


def register_envs() -> None:
    """Register the bikc environments with gymnasium (done on import; again is harmless)."""
    for env_id, task in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(env_id, entry_point="bikc.envs.gym:BikcEnv", kwargs={"task": task},
                         max_episode_steps=TaskConfig.episode_len)


class BikcEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": FPS}

    def __init__(self, task: str = "transfer_cube", obs_type: str = "pixels_agent_pos", cameras: list[str] | None = None,
                 observation_height: int = 480, observation_width: int = 640, visualization_height: int = 480,
                 visualization_width: int = 640, render_mode: str | None = "rgb_array", render_quality: str = "fast") -> None:
        import bikc.envs  # noqa: F401  - registers the tasks
        from bikc.registry import TASKS

        if obs_type not in OBS_TYPES:
            raise ValueError(f"obs_type must be one of {list(OBS_TYPES)}, got '{obs_type}'")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be 'rgb_array' (or None), got '{render_mode}'")
        self.obs_type, self.render_mode = obs_type, render_mode
        self.cameras = [] if obs_type == "state" else list(cameras or ["top"])
        if obs_type == "pixels" and self.cameras != ["top"]:
            raise ValueError("obs_type 'pixels' is gym-aloha's top camera only; use 'pixels_agent_pos' for other cameras")
        self.visualization = (int(visualization_height), int(visualization_width))
        size = [int(observation_height), int(observation_width)]
        self._env = TASKS.build({"name": task, "cameras": self.cameras, "resolution": size, "render_quality": render_quality},
                                where="task")
        self.task, self.stage_names = task, tuple(self._env.stages)
        image = spaces.Box(0, 255, shape=(*size, 3), dtype=np.uint8)
        agent = spaces.Box(-1000.0, 1000.0, shape=(JOINTS,), dtype=np.float64)
        if obs_type == "pixels":
            self.observation_space = spaces.Dict({"top": image})
        elif obs_type == "pixels_agent_pos":
            self.observation_space = spaces.Dict({"pixels": spaces.Dict({c: image for c in self.cameras}), "agent_pos": agent})
        else:
            env_state = spaces.Box(-1000.0, 1000.0, shape=(self._env.object_dim,), dtype=np.float64)
            self.observation_space = spaces.Dict({"agent_pos": agent, "environment_state": env_state})
        arm_low, arm_high = [-math.pi] * (ARM - 1) + [0.0], [math.pi] * (ARM - 1) + [1.0]
        self.action_space = spaces.Box(np.array(arm_low * 2, dtype=np.float32), np.array(arm_high * 2, dtype=np.float32),
                                       dtype=np.float32)
        self._flags: list[np.ndarray] = []
        self._seed: int | None = None

    def _obs(self, raw: dict[str, Any]) -> dict[str, Any]:
        agent = np.asarray(raw["qpos"], dtype=np.float64)
        if self.obs_type == "pixels":
            return {"top": raw["images"]["top"].copy()}
        if self.obs_type == "pixels_agent_pos":
            return {"pixels": {c: raw["images"][c].copy() for c in self.cameras}, "agent_pos": agent}
        return {"agent_pos": agent, "environment_state": np.asarray(raw["object_state"], dtype=np.float64)}

    def _flag_array(self) -> np.ndarray:
        return np.asarray(self._flags, dtype=np.uint8).reshape(-1, len(self.stage_names))  # (t, stages)

    def _info(self, raw: dict[str, Any], flags: np.ndarray) -> dict[str, Any]:
        from bikc.envs.metrics import episode_stages

        st = episode_stages(flags, self._env.cfg.stage_min_steps)
        return {"is_success": bool(st.success), "stages": dict(zip(self.stage_names, map(bool, st.reached), strict=True)),
                "stage_flags": np.asarray(raw["stages"]).copy(), "seed": self._seed, "t": len(self._flags)}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if seed is None:  # reproducible once the env was seeded, as gymnasium's own envs are
            seed = int(self.np_random.integers(0, 2**31 - 1))
        self._seed, self._flags = int(seed), []
        raw = self._env.reset(self._seed)
        return self._obs(raw), self._info(raw, self._flag_array())

    def step(self, action):
        from bikc.envs.aloha import first_sustained

        if self._seed is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (JOINTS,):
            raise ValueError(f"action must have shape ({JOINTS},): 6 joints and the gripper per arm, got {action.shape}")
        if not np.all(np.isfinite(action)):
            raise ValueError("action holds NaN or inf")
        raw = self._env.step(action)
        self._flags.append(np.asarray(raw["stages"], dtype=np.uint8))
        flags = self._flag_array()
        info = self._info(raw, flags)
        terminated = first_sustained(flags[:, -1], self._env.cfg.stage_min_steps) >= 0  # where bikc's runner stops
        return self._obs(raw), float(sum(info["stages"].values())), bool(terminated), False, info

    def render(self):
        if self.render_mode is None:
            return None
        h, w = self.visualization
        return self._env.physics.render(height=h, width=w, camera_id="top")

    def close(self) -> None:
        self._env.close()


class BikcPolicy:
    """A bikc policy (a trained run's, or any object with bikc's ``reset(n)`` / ``act(batch)``) for one
    gymnasium environment: ``reset(seed)`` at every episode start, then ``action = policy(obs)``."""

    def __init__(self, policy: Any) -> None:
        self.policy = policy
        self.t = 0
        self.seed: int | None = None

    @classmethod
    def from_run(cls, run: str | Path, overrides: list[str] | tuple[str, ...] = ()) -> BikcPolicy:
        """The deployed policy of a run folder, as its evaluate stage builds it (``evaluate.*`` overrides apply)."""
        from bikc.pipeline import run_policy

        return cls(run_policy(run, overrides)[1])

    def reset(self, seed: int | None = None) -> None:
        """A new episode (``seed``: the env's, for policies that plan from it, such as the scripted expert)."""
        self.policy.reset(1)
        self.t, self.seed = 0, seed

    def __call__(self, obs: dict[str, Any]) -> np.ndarray:
        if "agent_pos" not in obs:
            raise ValueError("BikcPolicy needs the joint state: use obs_type 'pixels_agent_pos' or 'state'")
        from bikc.policy.base import one_env_batch

        batch = one_env_batch(obs["agent_pos"], self.t, obs.get("environment_state"), obs.get("pixels"),
                              seed=-1 if self.seed is None else self.seed)
        self.t += 1
        return np.asarray(self.policy.act(batch), dtype=np.float32)[0]


register_envs()
