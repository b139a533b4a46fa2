"""Parallel closed-loop rollouts of any policy on a simulated task.

A policy is any object with

* ``reset(n)``: start ``n`` new episodes (one per env of the batch);
* ``act(obs) -> (B, H, 14)``: an action chunk per env from batched observations ``obs`` (``qpos``,
  ``qvel``, ``object_state`` as (B, D) arrays, ``images`` as {camera: (B, H, W, 3)}, ``t`` and ``seed``
  as (B,)). The runner executes the whole chunk, then asks again, so a policy picks its own execution
  horizon (a chunk of 8 from a generated 16, or 1 for temporal ensembling).

Seeds are split over worker processes started with the spawn method; each builds its own env and GL
context and runs its seeds in batches. The result has per-stage success (conditional and cumulative),
episode durations (steps, seconds of sim time, wall seconds), policy latency, and optional MP4 videos of
the first rollouts.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from bikc.envs.aloha import FPS, first_sustained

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


def run_batch(policy: Policy, envs: list, seeds: Sequence[int], spec: RolloutSpec, video_seeds: set[int]) -> tuple[list[dict], list[float]]:
    """Roll out ``len(seeds)`` episodes in lockstep on ``envs[: len(seeds)]``."""
    n = len(seeds)
    envs = envs[:n]
    T = spec.max_steps or envs[0].cfg.episode_len
    min_steps = envs[0].cfg.stage_min_steps
    start = time.time()
    obs = [env.reset(s) for env, s in zip(envs, seeds, strict=True)]
    policy.reset(n)
    flags = [[] for _ in range(n)]
    done = np.zeros(n, dtype=bool)
    t = np.zeros(n, dtype=np.int64)
    ended_at = np.full(n, T)
    wall = np.zeros(n)
    frames: dict[int, list[np.ndarray]] = {i: [] for i, s in enumerate(seeds) if s in video_seeds}
    latencies: list[float] = []
    seeds_arr = np.asarray(seeds)

    def capture(i: int) -> None:
        if i in frames:
            h, w = spec.video_resolution
            frames[i].append(envs[i].physics.render(height=h, width=w, camera_id=spec.video_camera))

    for i in frames:
        capture(i)
    while not done.all():
        tic = time.perf_counter()
        chunk = np.asarray(policy.act(_stack_obs(obs, t.copy(), seeds_arr)))
        latencies.append((time.perf_counter() - tic) * 1000.0)
        if chunk.ndim != 3 or chunk.shape[0] != n or chunk.shape[2] != 14:
            raise ValueError(f"policy.act must return (B={n}, H, 14) action chunks, got shape {chunk.shape}")
        for h in range(chunk.shape[1]):
            for i in range(n):
                if done[i]:
                    continue
                obs[i] = envs[i].step(chunk[i, h])
                t[i] += 1
                flags[i].append(obs[i]["stages"])
                capture(i)
                last = np.asarray(flags[i])[:, -1]
                reached_last = spec.stop_on_success and first_sustained(last, min_steps) >= 0
                if t[i] >= T or reached_last:
                    done[i] = True
                    ended_at[i] = t[i]
                    wall[i] = time.time() - start
            if done.all():
                break
    from bikc.envs.metrics import episode_stages

    results = []
    for i, s in enumerate(seeds):
        st = episode_stages(np.asarray(flags[i]), min_steps)
        steps_to_success = st.first_step[-1] + min_steps if st.success else None
        results.append(
            {
                "seed": int(s),
                "reached": st.reached,
                "first_step": st.first_step,
                "success": st.success,
                "steps": int(ended_at[i]),
                "steps_to_success": steps_to_success,
                "sim_seconds": (steps_to_success if st.success else int(ended_at[i])) / FPS,
                "wall_seconds": float(wall[i]),
            }
        )
        if i in frames and spec.video_dir:
            path = Path(spec.video_dir) / f"rollout_seed{s}.mp4"
            path.parent.mkdir(parents=True, exist_ok=True)
            _write_video(path, frames[i])
            results[-1]["video"] = str(path)
    return results, latencies


def _worker(args: tuple[Any, RolloutSpec, list[int]]) -> tuple[list[dict], list[float]]:
    policy, spec, seeds = args
    import bikc.builtins  # noqa: F401  - spawned processes start empty
    from bikc.registry import TASKS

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


def evaluate(policy: Policy, spec: RolloutSpec) -> dict[str, Any]:
    """Roll ``policy`` out on every seed of ``spec``; return per-episode results and the summary."""
    from bikc.envs.metrics import EpisodeStages, summarize
    from bikc.registry import TASKS

    if not spec.seeds:
        raise ValueError("no seeds to evaluate")
    from bikc.envs.gl import ensure_gl

    entry, _ = TASKS.validate(spec.task, where="task")
    ensure_gl()  # fail once here; spawned workers inherit the chosen MUJOCO_GL
    workers = max(1, min(spec.workers, len(spec.seeds)))
    parts = [spec.seeds[i::workers] for i in range(workers)]
    start = time.time()
    if workers == 1:
        outs = [_worker((policy, spec, parts[0]))]
    else:
        ctx = mp.get_context("spawn")
        with ctx.Pool(workers) as pool:
            outs = pool.map(_worker, [(policy, spec, p) for p in parts])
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
            "duration_s": float(np.mean([e["sim_seconds"] for e in ok])) if ok else None,
            "wall_seconds": time.time() - start,
        }
    )
    return {"summary": summary, "episodes": episodes}


class ExpertPolicy:
    """The scripted expert as a policy: plans in end-effector space for each episode's seed and plays
    the joint trajectory back in chunks. A reference row for tables and a runner check."""

    def __init__(self, task: dict[str, Any], chunk: int = 8) -> None:
        self.task = dict(task)
        self.chunk = chunk
        self._plans: dict[int, np.ndarray] = {}
        self._env = None

    def __getstate__(self) -> dict[str, Any]:
        return {"task": self.task, "chunk": self.chunk, "_plans": {}, "_env": None}

    def reset(self, n: int) -> None:
        self._plans = {}

    def act(self, obs: dict[str, Any]) -> np.ndarray:
        from bikc.envs.experts import plan_episode
        from bikc.registry import TASKS

        if self._env is None:
            self._env = TASKS.build({**self.task, "cameras": []})
        out = []
        for seed, t in zip(obs["seed"], obs["t"], strict=True):
            seed = int(seed)
            if seed not in self._plans:
                self._plans[seed] = plan_episode(self._env, seed).actions
            acts = self._plans[seed]
            idx = np.clip(np.arange(t, t + self.chunk), 0, len(acts) - 1)
            out.append(acts[idx])
        return np.stack(out)
