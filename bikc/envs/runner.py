"""Parallel closed-loop rollouts of any policy on a simulated task.

A policy is any object with

* ``reset(n)``: start ``n`` new episodes (one per env of the batch);
* ``act(obs) -> (B, 14)``: the next action of every env from batched observations ``obs`` (``qpos``,
  ``qvel``, ``object_state`` as (B, D) arrays, ``images`` as {camera: (B, H, W, 3)}, ``t``, ``seed`` and
  ``active`` as (B,); envs whose episode has ended are inactive and their action is ignored). The
  runner calls it every control step (50 Hz); a policy keeps its own queue of actions (8 of a generated
  chunk of 16, say) and runs its networks only when it needs a new chunk.

Optional: ``inference_log() -> (calls_ms, per_env_seconds)``, the wall time of each network call and
the inference seconds spent on each env of the batch (what latency and duration are measured from; a
policy without it is timed around ``act``), and ``episode_info(i) -> dict`` (kept in the results, e.g.
the keyposes a hierarchical policy predicted).

Seeds are split over worker processes started with the spawn method; each builds its own env and GL
context and runs its seeds in batches. The result has per-stage success (conditional and cumulative),
episode durations (steps, seconds of sim time, wall seconds), policy latency, how much the executed arm
actions change from one step to the next (``action_step_rad``: a rough, shaking policy shows here before
it shows in the success rate), which lifted objects came back down (``drops``, ``drop_rate``: a
peg shaken out of a gripper shows here, not as a stage), and optional MP4 videos of the first rollouts.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from bikc.envs.aloha import FPS, first_sustained
from bikc.robot import ARM_JOINT_IDX, JOINTS

log = logging.getLogger(__name__)


class Policy(Protocol):
    def reset(self, n: int) -> None: ...

    def act(self, obs: dict[str, Any]) -> np.ndarray: ...


@dataclass
class RolloutSpec:
    task: dict[str, Any]  # task node, as in the config
    seeds: list[int]
    workers: int = 1
    batch_size: int = 4  # envs stepped together in one worker (batched policy calls)
    max_steps: int | None = None  # default: the task's episode_len
    stop_on_success: bool = True  # end an episode once its last stage is reached
    video_first: int = 0  # record MP4s of the first k rollouts
    video_dir: str | None = None
    video_camera: str = "top"
    video_resolution: tuple[int, int] = (240, 320)
    threads: int | None = None  # torch threads per worker (None: leave torch's default)
    # Run first in every worker, before the policy is unpickled and the envs are built: spawned processes
    # start with empty registries (e.g. bikc.plugins.PluginSet(dirs, modules), or bikc.plugins.load_builtins).
    setup: Callable[[], Any] | None = None
    # record each rollout's steps in its result's "trace" (numpy arrays, one row per control step): the
    # observed qpos and object_state the action was chosen from, the action, the grippers' finger positions
    # (when the env has them) and whether the policy started a new chunk there (when it keeps action queues)
    trace: bool = False


def _mean_or_none(values: Sequence[float | None]) -> float | None:
    vals = [v for v in values if v is not None]
    return float(np.mean(vals)) if vals else None


def _stack_obs(obs_list: list[dict[str, Any]], t: np.ndarray, seeds: np.ndarray) -> dict[str, Any]:
    out: dict[str, Any] = {k: np.stack([o[k] for o in obs_list]) for k in ("qpos", "qvel", "object_state")}
    out["images"] = {c: np.stack([o["images"][c] for o in obs_list]) for c in obs_list[0]["images"]}
    out["t"] = t
    out["seed"] = seeds
    return out


def _write_video(path: Path, frames: list[np.ndarray]) -> None:
    import cv2

    h, w = frames[0].shape[:2]
    tmp = path.with_name(path.stem + ".partial.mp4")
    writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), FPS, (w, h))
    for f in frames:
        writer.write(np.ascontiguousarray(f[..., ::-1]))
    writer.release()
    tmp.replace(path)


def object_names(env: Any, obs: dict[str, Any]) -> list[str]:
    """The task's objects whose heights the runner follows: one per 7-value pose (position + quaternion) in
    the observed object state, named after ``env.object_bodies`` where it lists one per pose."""
    state = np.asarray(obs.get("object_state", ()))
    n = state.size // 7 if state.ndim == 1 and state.size % 7 == 0 else 0
    names = list(getattr(env, "object_bodies", ()))
    return names if len(names) == n else [f"object_{k}" for k in range(n)]


def _heights(obs: dict[str, Any], n: int) -> np.ndarray:
    return np.asarray(obs["object_state"], dtype=np.float64)[2 : 7 * n : 7] if n else np.zeros(0)


def run_batch(policy: Policy, envs: list, seeds: Sequence[int], spec: RolloutSpec, video_seeds: set[int]) -> tuple[list[dict], list[float]]:
    """Roll out ``len(seeds)`` episodes in lockstep on ``envs[: len(seeds)]``."""
    from dm_control.rl.control import PhysicsError

    from bikc.envs.metrics import episode_stages, object_drops

    n = len(seeds)
    envs = envs[:n]
    T = spec.max_steps or envs[0].cfg.episode_len
    min_steps = envs[0].cfg.stage_min_steps
    start = time.time()
    obs = [env.reset(s) for env, s in zip(envs, seeds, strict=True)]
    objects = object_names(envs[0], obs[0])
    heights: list[list[np.ndarray]] = [[_heights(o, len(objects))] for o in obs]
    policy.reset(n)
    flags: list[list[np.ndarray]] = [[] for _ in range(n)]
    done = np.zeros(n, dtype=bool)
    t = np.zeros(n, dtype=np.int64)
    ended_at = np.full(n, T)
    wall = np.zeros(n)
    frames: dict[int, list[np.ndarray]] = {i: [] for i, s in enumerate(seeds) if s in video_seeds}
    call_ms: list[float] = []
    env_infer_s = np.zeros(n)
    unstable = np.zeros(n, dtype=bool)
    prev_action = np.zeros((n, JOINTS))
    step_sum = np.zeros(n)  # sum over executed steps t >= 1 of the mean |a_t - a_(t-1)| over the arm joints
    seeds_arr = np.asarray(seeds)
    logs_itself = hasattr(policy, "inference_log")
    traces = [{"qpos": [], "object_state": [], "action": [], "fingers": [], "new_chunk": []} for _ in range(n)] if spec.trace else None
    queued = traces is not None and isinstance(getattr(policy, "queues", None), list)

    def capture(i: int) -> None:
        if i in frames:
            h, w = spec.video_resolution
            frames[i].append(envs[i].physics.render(height=h, width=w, camera_id=spec.video_camera))

    for i in frames:
        capture(i)
    while not done.all():
        batch = _stack_obs(obs, t.copy(), seeds_arr)
        batch["active"] = ~done
        before = [len(q) for q in policy.queues] if queued else None
        tic = time.perf_counter()
        action = np.asarray(policy.act(batch))
        if not logs_itself:
            call_ms.append((time.perf_counter() - tic) * 1000.0)
            env_infer_s[~done] += call_ms[-1] / 1000.0
        if action.shape != (n, JOINTS):
            raise ValueError(f"policy.act must return (B={n}, {JOINTS}) actions, one per env, got shape {action.shape}")
        for i in range(n):
            if done[i]:
                continue
            if traces is not None:
                _record_step(traces[i], envs[i], obs[i], action[i], before[i] if queued else None,
                             len(policy.queues[i]) if queued else None)
            try:
                obs[i] = envs[i].step(action[i])
            except PhysicsError as err:  # the policy drove the sim unstable: a failed episode, not a crash
                log.warning("seed %d: physics became unstable at step %d (%s); episode counted as failed", seeds[i], t[i], err)
                unstable[i] = True
                done[i] = True
                ended_at[i] = t[i]
                wall[i] = time.time() - start
                continue
            if t[i]:
                step_sum[i] += float(np.abs(action[i] - prev_action[i])[ARM_JOINT_IDX].mean())
            prev_action[i] = action[i]
            t[i] += 1
            flags[i].append(obs[i]["stages"])
            heights[i].append(_heights(obs[i], len(objects)))
            capture(i)
            last = np.asarray(flags[i])[:, -1]
            reached_last = spec.stop_on_success and first_sustained(last, min_steps) >= 0
            if t[i] >= T or reached_last:
                done[i] = True
                ended_at[i] = t[i]
                wall[i] = time.time() - start
    if logs_itself:
        call_ms, env_infer_s = policy.inference_log()
    results = []
    for i, s in enumerate(seeds):
        st = episode_stages(np.asarray(flags[i]).reshape(-1, len(obs[i]["stages"])), min_steps)
        steps_to_success = st.first_step[-1] + min_steps if st.success else None
        sim_seconds = (steps_to_success if st.success else int(ended_at[i])) / FPS
        results.append(
            {
                "seed": int(s),
                "reached": st.reached,
                "first_step": st.first_step,
                "success": st.success,
                "steps": int(ended_at[i]),
                "steps_to_success": steps_to_success,
                "sim_seconds": sim_seconds,
                # what the episode would take on a robot that waits for the policy: control time plus
                # the inference time spent on this env (the simulation pauses while the policy thinks)
                "inference_seconds": float(env_infer_s[i]),
                "duration_seconds": sim_seconds + float(env_infer_s[i]),
                "wall_seconds": float(wall[i]),
                "physics_error": bool(unstable[i]),
                # mean |a_t - a_(t-1)| over the 12 arm joints (grippers left out), rad per control step
                "action_step_rad": float(step_sum[i] / (t[i] - 1)) if t[i] > 1 else None,
            }
        )
        if objects:  # each lifted object that came back down to where it started: a drop, and the step it landed
            results[-1]["drops"] = [{"object": objects[k], "t": t_}
                                    for k, t_ in object_drops(np.asarray(heights[i]), min_steps)]
        if hasattr(policy, "episode_info"):
            results[-1]["policy"] = policy.episode_info(i)
        if traces is not None:
            results[-1]["trace"] = {k: np.asarray(v, dtype=np.float32 if k != "new_chunk" else bool)
                                    for k, v in traces[i].items() if v}
            results[-1]["trace_objects"] = objects
        if hasattr(envs[i], "behaviour_mode"):  # multi-modal tasks: the mode this rollout took
            results[-1]["mode"] = envs[i].behaviour_mode()
        if i in frames and spec.video_dir:
            path = Path(spec.video_dir) / f"rollout_seed{s}.mp4"
            path.parent.mkdir(parents=True, exist_ok=True)
            _write_video(path, frames[i])
            results[-1]["video"] = str(path)
    return results, list(call_ms)


def _record_step(trace: dict[str, list], env, obs: dict[str, Any], action: np.ndarray, queued_before: int | None,
                 queued_after: int | None) -> None:
    """One control step of a traced rollout. A policy that pops one queued action a step started a new chunk
    when its queue did not shrink: it was refilled (bikc's policies refill a queue with n_action_steps and pop
    one at once, so a queue holds at most n_action_steps - 1 between steps and every refill shows)."""
    trace["qpos"].append(np.asarray(obs["qpos"], dtype=np.float32))
    trace["object_state"].append(np.asarray(obs["object_state"], dtype=np.float32))
    trace["action"].append(np.asarray(action, dtype=np.float32))
    if hasattr(env, "finger_positions"):
        trace["fingers"].append(env.finger_positions())
    if queued_before is not None:
        trace["new_chunk"].append(queued_after >= queued_before)


def _worker(args: tuple[bytes, RolloutSpec, list[int]]) -> tuple[list[dict], list[float]]:
    import pickle

    blob, spec, seeds = args
    from bikc.errors import BikcError
    from bikc.registry import TASKS

    if spec.setup is not None:  # a policy built from plugin components unpickles only after them
        spec.setup()
    name = spec.task.get("name")
    if name not in TASKS:
        raise BikcError(f"task '{name}' is not registered in the rollout worker: give RolloutSpec a setup step that "
                        f"registers it (setup=bikc.plugins.PluginSet(dirs, modules))")
    policy = pickle.loads(blob)
    if spec.threads:
        import torch

        torch.set_num_threads(spec.threads)
    video_seeds = set(spec.seeds[: spec.video_first])
    envs = [TASKS.build(spec.task, where="task") for _ in range(min(spec.batch_size, len(seeds)))]
    results, lat = [], []
    try:
        for k in range(0, len(seeds), spec.batch_size):
            r, l_ = run_batch(policy, envs, seeds[k : k + spec.batch_size], spec, video_seeds)
            results += r
            lat += l_
    finally:
        for env in envs:
            env.close()
    return results, lat


def evaluate(policy: Policy, spec: RolloutSpec, advance: Callable[[int], Any] | None = None) -> dict[str, Any]:
    """Roll ``policy`` out on every seed of ``spec``; return per-episode results and the summary.
    ``advance(k)`` is called as every k episodes finish (a progress bar)."""
    import math
    import pickle

    from bikc.envs.metrics import EpisodeStages, summarize
    from bikc.registry import TASKS

    if not spec.seeds:
        raise ValueError("no seeds to evaluate")
    from bikc.envs.gl import ensure_gl

    entry, _ = TASKS.validate(spec.task, where="task")
    ensure_gl()  # fail once here; spawned workers inherit the chosen MUJOCO_GL
    workers = max(1, min(spec.workers, len(spec.seeds)))
    # a few parts per worker, so progress moves; each part is whole batches
    size = max(spec.batch_size, math.ceil(len(spec.seeds) / (4 * workers) / spec.batch_size) * spec.batch_size)
    parts = [spec.seeds[i : i + size] for i in range(0, len(spec.seeds), size)]
    blob = pickle.dumps(policy)
    start = time.time()
    outs = []
    if workers == 1:
        for p in parts:
            outs.append(_worker((blob, spec, p)))
            if advance:
                advance(len(p))
    else:
        ctx = mp.get_context("spawn")
        with ctx.Pool(workers) as pool:
            for out in pool.imap_unordered(_worker, [(blob, spec, p) for p in parts]):
                outs.append(out)
                if advance:
                    advance(len(out[0]))
    episodes = sorted((r for rs, _ in outs for r in rs), key=lambda r: spec.seeds.index(r["seed"]))
    latencies = [x for _, ls in outs for x in ls]
    stage_names = list(entry.cls.stages)
    summary = summarize(stage_names, [EpisodeStages(e["reached"], e["first_step"]) for e in episodes])
    ok = [e for e in episodes if e["success"]]
    summary.update(
        {
            "task": spec.task["name"],
            "seeds": list(spec.seeds),
            "latency_ms": float(np.mean(latencies)) if latencies else None,
            "policy_calls": len(latencies),
            "sim_seconds": float(np.mean([e["sim_seconds"] for e in ok])) if ok else None,
            # task duration of the successful episodes: control time plus inference time
            "duration_s": float(np.mean([e["duration_seconds"] for e in ok])) if ok else None,
            "latency_p50_ms": float(np.median(latencies)) if latencies else None,
            "action_step_rad": _mean_or_none([e.get("action_step_rad") for e in episodes]),
            # the fraction of rollouts in which an object was lifted and came back down (None: no objects followed)
            "drop_rate": (float(np.mean([bool(e["drops"]) for e in episodes]))
                          if episodes and all("drops" in e for e in episodes) else None),
            "wall_seconds": time.time() - start,
        }
    )
    return {"summary": summary, "episodes": episodes}


class ExpertPolicy:
    """The scripted expert as a policy: plans in end-effector space for each episode's seed and plays
    the joint trajectory back step by step. A reference row for tables and a runner check."""

    def __init__(self, task: dict[str, Any]) -> None:
        self.task = dict(task)
        self._plans: dict[int, Any] = {}  # seed -> its ExpertEpisode
        self._env = None

    def __getstate__(self) -> dict[str, Any]:
        return {"task": self.task, "_plans": {}, "_env": None}

    def reset(self, n: int) -> None:
        self._plans = {}

    def act(self, obs: dict[str, Any]) -> np.ndarray:
        from bikc.envs.experts import plan_episode
        from bikc.registry import TASKS

        if self._env is None:
            self._env = TASKS.build({**self.task, "cameras": []})
        out = []
        for i, (seed, t) in enumerate(zip(obs["seed"], obs["t"], strict=True)):
            seed = int(seed)
            if seed not in self._plans:
                self._plans[seed] = plan_episode(self._env, seed)
            plan = self._plans[seed]
            t = min(int(t), len(plan.actions) - 1)
            if plan.servo is None:
                out.append(plan.actions[t])
                continue
            self._env.pose_arms(obs["qpos"][i])  # a self-correcting revision (InsertionServo) reads the arm's pose
            out.append(plan.target(t, self._env.physics, np.asarray(obs["object_state"][i])).astype(np.float32))
        return np.stack(out)
