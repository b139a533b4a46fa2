"""The hierarchical controller of the paper's Algorithm 1 (Sec. IV-F), batched over environments.

At the start of an episode the keypose predictor g_w gives (k_nxt, m_nxt) from the observation and the
start pose k_0 (the observed joint state). The trajectory generator pi_theta produces chunks of H_a
actions conditioned on k_nxt, of which ``n_action_steps`` are executed. After every step a reference
joint vector is compared with k_nxt (L2; the arms' 7 joint values each):

* coordination mode (m_nxt = 1): reached when both arms are within eps (``coordination_norm: per_arm``,
  as the authors' code does) or when the 14-value L2 over both arms is below eps (``joint``, as the
  paper's Algorithm 1 writes it);
* otherwise: reached when either arm is within eps.

The reference (``reach_on``) is the observed joint state q_t (``qpos``, the authors' code) or the action
a_t just executed (``action``, the paper's text); ``reach_joints: arm`` leaves the grippers out of the
L2 (beyond the paper: a grasping gripper stops where the object stops it). On reaching it, k_cur <- k_nxt, the predictor gives the
next (k_nxt, m_nxt) from the current observation and k_cur, and the rest of the queued chunk is
dropped: it was generated towards the keypose just reached and, as the training chunks are padded past
t_{j+1}, ends by holding it. A new chunk conditioned on the new keypose is generated at once.

Beyond the paper, ``repredict: chunk`` draws (k_nxt, m_nxt) again from the current observation and k_cur
before every new chunk while k_nxt is not reached, so one bad draw of the predictor does not persist
for the rest of the episode (the paper predicts only at switches: ``repredict: never``). Also beyond the
paper, ``execution: temporal_ensemble`` generates a chunk at every step and executes the weighted mean of
every chunk's action for the current step (ACT's temporal ensembling, weights exp(-m i), i = 0 the
oldest), over the chunks generated since the last switch only: each one-step draw carries its own noise,
and the mean of up to H_a draws is smoother (with ``repredict: chunk`` the keypose is then redrawn at every
step, since every step starts a chunk). Every env keeps its own keyposes and queue, and each keypose event
records the closest each arm came to that keypose (``closest``, by the reach test's L2; after a redraw, to
the latest draw).
"""

from __future__ import annotations

import typing
from collections import deque
from typing import Any

import numpy as np
import torch

from bikc.config import EvaluateSection, TrajectorySection
from bikc.policy.base import (
    ModelInputs,
    PolicyBase,
    check_state_layout,
    ensemble_action,
    history_for,
    smooth_chunks,
    smoothing_matrix,
)
from bikc.reach import arm_distances, coordination_from_probability, keypose_reached, reached_from_distances  # noqa: F401  - keypose_reached re-exported
from bikc.robot import ARM, JOINTS  # noqa: F401  - ARM re-exported

_EV = EvaluateSection  # the defaults below are the evaluate section's (one place)
REACH_ON = typing.get_args(typing.get_type_hints(_EV)["reach_on"])
COORDINATION_NORMS = typing.get_args(typing.get_type_hints(_EV)["coordination_norm"])
REPREDICT = typing.get_args(typing.get_type_hints(_EV)["repredict"])
REACH_JOINTS = typing.get_args(typing.get_type_hints(_EV)["reach_joints"])
EXECUTIONS = typing.get_args(typing.get_type_hints(_EV)["execution"])


class HierarchicalPolicy(PolicyBase):
    def __init__(
        self,
        predictor: torch.nn.Module,  # KeyposePredictor
        generator: torch.nn.Module,  # TrajectoryGenerator (keypose-conditioned)
        n_action_steps: int = TrajectorySection.n_action_steps,
        eps: float = _EV.eps,  # paper Sec. V: 0.06 in simulation, 0.2 on the real robot
        mode_threshold: float = _EV.mode_threshold,  # P(m = 1) above which a keypose is in coordination mode
        reach_on: str = _EV.reach_on,  # "qpos": observed joint state (authors' code); "action": a_t (paper's text)
        coordination_norm: str = _EV.coordination_norm,  # "per_arm" (authors' code) or "joint" (paper's text)
        repredict: str = _EV.repredict,  # "never" (paper) or "chunk": redraw the keypose before every new chunk
        reach_joints: str = _EV.reach_joints,  # "all": 7 values per arm; "arm": without the gripper
        execution: str = _EV.execution,  # "chunk" (the paper) or "temporal_ensemble" (a chunk every step, averaged)
        ensemble_m: float = _EV.ensemble_m,  # temporal ensembling weight exp(-m i) (ACT: 0.01)
        chunk_smoothing: int = _EV.chunk_smoothing,  # 1 (the paper): chunks as generated; odd W > 1: arm joints smoothed over W steps
        seed: int = 0,
        device: str | torch.device = "cpu",
    ) -> None:
        if not getattr(generator, "use_keypose", False):
            raise ValueError("the hierarchical policy needs a keypose-conditioned trajectory generator (trajectory.keypose: next)")
        self.device = torch.device(device)
        self.predictor = predictor.to(self.device).eval()
        self.generator = generator.to(self.device).eval()
        check_state_layout([predictor, generator])
        self.in_pred, self.in_gen = ModelInputs.of(predictor), ModelInputs.of(generator)
        self.n_action_steps, self.eps, self.mode_threshold, self.seed = int(n_action_steps), float(eps), float(mode_threshold), int(seed)
        for name, value, allowed in (("reach_on", reach_on, REACH_ON), ("coordination_norm", coordination_norm, COORDINATION_NORMS),
                                     ("repredict", repredict, REPREDICT), ("reach_joints", reach_joints, REACH_JOINTS),
                                     ("execution", execution, EXECUTIONS)):
            if value not in allowed:
                raise ValueError(f"{name} must be one of {list(allowed)}, got '{value}'")
        self.reach_on, self.coordination_norm, self.repredict, self.reach_joints = reach_on, coordination_norm, repredict, reach_joints
        self.execution, self.ensemble_m = execution, float(ensemble_m)
        self.smoothing = None if chunk_smoothing == 1 else smoothing_matrix(generator.horizon, chunk_smoothing)
        if not 1 <= self.n_action_steps <= generator.horizon:
            raise ValueError(f"n_action_steps must lie in [1, {generator.horizon}], got {n_action_steps}")
        self.history = history_for(predictor, generator)
        self.reset(0)

    def reset(self, n: int) -> None:
        self.n = n
        self.history.reset()
        self.k_cur = np.zeros((n, JOINTS), dtype=np.float32)
        self.k_nxt = np.zeros((n, JOINTS), dtype=np.float32)
        self.m_nxt = np.zeros(n, dtype=bool)
        self.t_switch = np.zeros(n, dtype=np.int64)  # the step the current sub-stage began (trajectory.clock_steps)
        self.last_action = np.zeros((n, JOINTS), dtype=np.float32)
        self.queues: list[deque[np.ndarray]] = [deque() for _ in range(n)]
        self.past: list[deque[tuple[int, np.ndarray]]] = [deque(maxlen=self.generator.horizon) for _ in range(n)]
        self.started = np.zeros(n, dtype=bool)
        self.events: list[list[dict[str, Any]]] = [[] for _ in range(n)]
        self._new_rng()
        self._start_log(n)

    # -- the two networks ---------------------------------------------------------------------------
    def _coordination(self, p: np.ndarray) -> np.ndarray:
        """Which keyposes are in coordination mode, from the predictor's P(m = 1) (``coordination_from_probability``)."""
        return coordination_from_probability(p, self.mode_threshold)

    def _predict_keyposes(self, rows: np.ndarray, t: np.ndarray, redraw: bool = False) -> None:
        batch = self.history.batch(rows, self.in_pred, self.device)
        batch["keypose_cur"] = torch.as_tensor(self.k_cur[rows], device=self.device)
        k, p = self._timed(rows, self.predictor.predict, batch, generator=self.rng)
        self.k_nxt[rows] = k.cpu().numpy()
        self.m_nxt[rows] = self._coordination(p.cpu().numpy())
        for i, pi in zip(rows, p.cpu().numpy(), strict=True):
            event = {"t": int(t[i]), "keypose": self.k_nxt[i].tolist(), "p_coordination": float(pi)}
            if redraw:  # the same sub-stage's keypose drawn again: it replaces the last one
                event = {**event, "first_t": self.events[i][-1].get("first_t", self.events[i][-1]["t"]),
                         "redraws": self.events[i][-1].get("redraws", 0) + 1}
                self.events[i][-1] = event
            else:
                self.events[i].append(event)

    def _generate(self, rows: np.ndarray, t: np.ndarray) -> None:
        batch = self.history.batch(rows, self.in_gen, self.device)
        batch["keypose_next"] = torch.as_tensor(self.k_nxt[rows], device=self.device)
        batch["stage_time"] = torch.as_tensor(np.asarray(t)[rows] - self.t_switch[rows], device=self.device)
        chunks = smooth_chunks(self._timed(rows, self.generator.predict_chunk, batch, generator=self.rng).cpu().numpy(), self.smoothing)
        for i, chunk in zip(rows, chunks, strict=True):
            self.queues[i].clear()
            if self.execution == "temporal_ensemble":  # one action: the mean of every chunk's one for step t
                self.past[i].append((int(t[i]), chunk))
                self.queues[i].append(ensemble_action(self.past[i], int(t[i]), self.ensemble_m))
            else:
                self.queues[i].extend(chunk[: self.n_action_steps])

    # -- one control step -------------------------------------------------------------------------
    def act(self, obs: dict[str, Any]) -> np.ndarray:
        self._seed_from_episodes(obs)
        active = np.asarray(obs.get("active", np.ones(self.n, dtype=bool)))
        t = np.asarray(obs["t"])
        qpos = np.asarray(obs["qpos"], dtype=np.float32)
        self.history.push(obs)
        new = active & ~self.started  # first step of an episode: k_0 is the start pose
        self.k_cur[new] = qpos[new]
        ref = qpos if self.reach_on == "qpos" else self.last_action
        d_left, d_right = arm_distances(ref, self.k_nxt, self.reach_joints)
        reached = active & self.started & reached_from_distances(d_left, d_right, self.m_nxt, self.eps, self.coordination_norm)
        self._note_closest(active & self.started, d_left, d_right)
        for i in np.flatnonzero(reached):
            self.events[i][-1]["reached_at"] = int(t[i])
        self.k_cur[reached] = self.k_nxt[reached]
        switch = np.flatnonzero(new | reached)
        self.t_switch[switch] = t[switch]
        for i in switch:  # chunks generated towards the keypose just reached are not averaged in
            self.past[i].clear()
        if switch.size:
            self._predict_keyposes(switch, t)
        empty = np.array([not q for q in self.queues], dtype=bool)
        if self.repredict == "chunk":
            redraw = np.flatnonzero(active & self.started & empty & ~new & ~reached)
            if redraw.size:
                self._predict_keyposes(redraw, t, redraw=True)
        self.started |= active
        gen = np.flatnonzero(active & (empty | new | reached))
        if gen.size:
            self._generate(gen, t)
        out = self._pop(active)
        self.last_action[active] = out[active]
        return out

    def _note_closest(self, rows: np.ndarray, d_left: np.ndarray, d_right: np.ndarray) -> None:
        """Keep, in each env's current keypose event, the closest each arm has come to that keypose so far
        (the reach test's L2, ``closest: [left, right]``): a rollout that never reaches a keypose shows here
        whether it passed just outside eps or stopped far from it."""
        for i in np.flatnonzero(rows):
            event = self.events[i][-1]
            old = event.get("closest", (np.inf, np.inf))
            event["closest"] = [round(min(float(old[0]), float(d_left[i])), 4), round(min(float(old[1]), float(d_right[i])), 4)]

    def episode_info(self, i: int) -> dict[str, Any]:
        ev = self.events[i]
        return {"keyposes_predicted": len(ev), "keyposes_reached": sum("reached_at" in e for e in ev),
                "coordination_keyposes": int(self._coordination(np.array([e["p_coordination"] for e in ev])).sum()),
                "keypose_redraws": sum(e.get("redraws", 0) for e in ev), "events": ev}
