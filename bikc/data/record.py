"""Record scripted demonstrations into episode shards, in parallel worker processes, resumably.

Seeds: shard ``i`` draws its candidate seeds from its own block ``[i * SEED_BLOCK, (i + 1) * SEED_BLOCK)``
and keeps the first successful ones in seed order, so a shard's content does not depend on the number of
workers, and a rerun rebuilds exactly the shards that are missing. Demonstration seeds stay below
``EVAL_SEED_BASE``; evaluation seeds start there, so the two never overlap.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bikc.data.shards import (
    FORMAT_VERSION,
    MANIFEST,
    DataError,
    Episode,
    encode_jpeg,
    read_manifest,
    sha256_file,
    shard_name,
    write_manifest,
    write_shard,
)

log = logging.getLogger(__name__)

SEED_BLOCK = 100_000  # candidate seeds per shard
EVAL_SEED_BASE = 1_000_000_000  # evaluation seeds are EVAL_SEED_BASE + i; demo seeds stay below
# Seeds for tuning (choosing a recipe or a setting by closed-loop success) lie below the evaluation seeds,
# so that the reported evaluation never ran on a seed anything was chosen on.
TUNE_SEED_BASE = 900_000_000


def eval_seeds(n: int, offset: int = 0, seed_set: str = "evaluation") -> list[int]:
    """The evaluation (or tuning) seeds: disjoint from every demonstration seed by construction."""
    base = EVAL_SEED_BASE if seed_set == "evaluation" else TUNE_SEED_BASE
    seeds = [base + offset + i for i in range(n)]
    if seed_set != "evaluation" and seeds and seeds[-1] >= EVAL_SEED_BASE:
        raise DataError(f"tuning seeds {seeds[0]}..{seeds[-1]} (evaluate.seed_offset={offset}) would reach the evaluation "
                        f"seeds from {EVAL_SEED_BASE}: keep seed_offset + rollouts below {EVAL_SEED_BASE - TUNE_SEED_BASE}")
    return seeds


def check_seeds_disjoint(eval_seed_list, manifest: dict[str, Any]) -> None:
    demo = {s for row in manifest.get("shards", []) for s in row.get("seeds", [])}
    overlap = sorted(demo.intersection(eval_seed_list))
    if overlap:
        raise DataError(f"evaluation seeds {overlap[:5]} were used to record demonstrations; pick others")


@dataclass
class RecordSpec:
    task: dict[str, Any]  # task node: {name: transfer_cube, cameras: [...], resolution: [...], ...}
    episodes: int = 50
    episodes_per_shard: int = 10
    noise: float = 0.0  # std (m) of waypoint jitter for demo diversity
    # DART-style perturbation: std (rad) of a smooth offset added to the arm joint targets the replay
    # executes, while the clean expert targets are what gets recorded as the action; 0 = off
    dart: float = 0.0
    dart_steps: int = 10  # correlation time of that offset, in control steps
    jpeg_quality: int = 90
    workers: int = 1
    # Run first in every spawned recording worker (they start with empty registries), e.g.
    # bikc.plugins.PluginSet(dirs, modules) for a plugin task, or bikc.plugins.load_builtins.
    setup: Callable[[], object] | None = None

    def shard_sizes(self) -> list[int]:
        full, rest = divmod(self.episodes, self.episodes_per_shard)
        return [self.episodes_per_shard] * full + ([rest] if rest else [])


# -- one episode (runs in a worker) -------------------------------------------------------------
_WORKER: dict[str, Any] = {}


def _worker_init(task_node: dict[str, Any], setup: Callable[[], object] | None = None) -> None:
    """Build this worker's env. A failure is kept and raised by the first job: an exception escaping a
    pool initializer would make the pool respawn workers forever instead of reporting it."""
    try:
        if setup is not None:  # registers the tasks in this (spawned) process
            setup()
        from bikc.envs.experts import EndEffectorSim
        from bikc.registry import TASKS

        env = TASKS.build(task_node, where="task")
        _WORKER["env"] = env
        _WORKER["ee"] = EndEffectorSim(type(env), render_quality=env.cfg.render_quality)
    except Exception as err:  # noqa: BLE001
        _WORKER["error"] = err


def dart_offsets(seed: int, length: int, std: float, steps: int) -> np.ndarray:
    """(length, 14) offsets for the executed joint targets: a stationary AR(1) process of standard
    deviation ``std`` and correlation time ``steps`` on the 12 arm joints, none on the grippers (a jittered
    gripper command drops the object; the point is to visit states beside the demonstrated path)."""
    from bikc.robot import ARM, JOINTS

    out = np.zeros((length, JOINTS), dtype=np.float32)
    if std <= 0:
        return out
    rng = np.random.default_rng([seed, 2])
    rho = float(np.exp(-1.0 / max(steps, 1)))
    arm = [j for j in range(JOINTS) if j % ARM != ARM - 1]
    x = rng.normal(0.0, std, size=len(arm))
    for t in range(length):
        out[t, arm] = x
        x = rho * x + np.sqrt(1 - rho**2) * rng.normal(0.0, std, size=len(arm))
    return out


def expert_version(env) -> str:
    """The scripted expert's version string: a later revision is named (Transfer's handover, Insertion's servo), revision 1 is not."""
    from bikc.envs.experts import EXPERT_VERSION

    revision = env.expert_revision()
    return EXPERT_VERSION + (f"-{env.expert_revision_name}{revision}" if revision > 1 else "")


def record_episode(env, seed: int, noise: float = 0.0, jpeg_quality: int = 90, ee=None, dart: float = 0.0,
                   dart_steps: int = 10) -> tuple[Episode, bool]:
    """Plan the expert in end-effector space, replay it in joint space, record what the replay saw.

    With ``dart`` > 0 the replay executes the expert's joint targets plus a smooth random offset
    (:func:`dart_offsets`), and the recorded action stays the expert's own target: from the displaced
    states the demonstration shows the targets that lead back to the expert's path (DART, Laskey et al.
    2017), which a policy needs once its own errors take it off that path."""
    from bikc.envs.experts import plan_episode
    from bikc.envs.metrics import episode_stages

    plan = plan_episode(env, seed, noise=noise, ee=ee)
    obs = env.reset(seed)
    T = len(plan.actions)
    offsets = dart_offsets(seed, T, dart, dart_steps)
    targets = np.zeros(plan.actions.shape, dtype=np.float64)  # the expert's own targets (a servo corrects them)
    keys = ("qpos", "qvel", "object_state", "contacts", "stages")
    arrays = {k: [] for k in keys}
    frames: dict[str, list[bytes]] = {c: [] for c in env.cfg.cameras}
    for t in range(T):
        for k in keys:
            arrays[k].append(obs[k])
        for c in env.cfg.cameras:
            frames[c].append(encode_jpeg(obs["images"][c], jpeg_quality))
        targets[t] = plan.target(t, env.physics, obs["object_state"])
        obs = env.step(targets[t] + offsets[t])
    stacked = {k: np.stack(v) for k, v in arrays.items()}
    stacked["action"] = targets.astype(np.float32)
    if dart > 0:  # what was added to the executed targets: keyposes are read without it (bikc.keyposes.label)
        stacked["dart_offset"] = offsets
    # Success judged on the states after each action (o_1 .. o_T), the final state included.
    after = np.concatenate([stacked["stages"][1:], obs["stages"][None]], axis=0)
    result = episode_stages(after, env.cfg.stage_min_steps)
    mode = env.demo_mode(seed)
    ok = bool(result.success) and (mode is None or env.behaviour_mode() == mode)  # a multi-modal demo shows its mode
    meta = {
        "task": env.name,
        "seed": int(seed),
        "fps": 50,
        "episode_len": T,
        "cameras": list(env.cfg.cameras),
        "resolution": list(env.cfg.resolution),
        "render_quality": env.cfg.render_quality,
        "jpeg_quality": int(jpeg_quality),
        "success": bool(result.success),
        "stages": list(env.stages),
        "stages_reached": result.reached,
        "stages_first_step": result.first_step,
        "entities": list(env.entities),
        "contact_pairs": [list(p) for p in env.contacts.pairs],
        "source": "scripted",
        "expert_version": expert_version(env),
        "noise": float(noise),
        **({"dart": float(dart), "dart_steps": int(dart_steps)} if dart > 0 else {}),
        **({"mode": mode} if mode is not None else {}),  # a multi-modal task's
        "mujoco": _mujoco_version(),
    }
    key = f"{env.name}_{seed:09d}"
    return Episode(key=key, arrays=stacked, frames=frames, meta=meta), ok


def _mujoco_version() -> str:
    import mujoco

    return mujoco.__version__


def _record_job(args: tuple[int, float, int, float, int]) -> tuple[int, Episode | None, bool]:
    seed, noise, quality, dart, dart_steps = args
    if "error" in _WORKER:
        raise _WORKER["error"]
    ep, ok = record_episode(_WORKER["env"], seed, noise, quality, ee=_WORKER["ee"], dart=dart, dart_steps=dart_steps)
    return seed, (ep if ok else None), ok


# -- the whole dataset --------------------------------------------------------------------------
def remove_recording(out: Path) -> list[str]:
    """Delete what a recording wrote in ``out`` and nothing else: the shards its manifest lists (or that
    carry bikc's shard names), their partial files and row files, the manifest and the resume state.
    The user's own files stay, and so do keypose sidecars (a fit relabels when they no longer match)."""
    import re

    listed: set[str] = set()
    if (out / MANIFEST).is_file():
        try:
            listed = {r["name"] for r in read_manifest(out)["shards"]}
        except DataError:
            listed = set()
    ours = re.compile(r"^\.?shard-\d{6}\.tar(\.partial|\.json)?$")
    removed = []
    for p in out.iterdir():
        if p.is_file() and (p.name in listed or ours.match(p.name) or p.name in (MANIFEST, ".record.json")):
            p.unlink()
            removed.append(p.name)
    return removed


def check_out_dir(out: Path, overwrite: bool) -> dict[str, Any] | None:
    """Refuse a non-empty folder that is not a resumable recording of the same spec."""
    if not out.exists():
        return None
    if not out.is_dir():
        raise DataError(f"--out {out} exists and is not a folder")
    entries = [p for p in out.iterdir() if not p.name.startswith(".")]
    if not entries:
        return None
    if overwrite:
        remove_recording(out)
        return None
    state = out / ".record.json"
    if state.is_file():
        import json

        return json.loads(state.read_text())
    raise DataError(
        f"--out {out} is not empty ({len(entries)} entries) and holds no unfinished recording; "
        f"choose an empty folder or pass --overwrite to replace its shards"
    )


# Task settings added after recordings existed, left out of a recording's spec at these values (the
# evaluation-only variants are refused while recording; mode_ratio only matters to multi-modal tasks), so
# older datasets still match the spec of the same recording made now.
# expert_revision is stored resolved (null -> the task's latest); 1, every task's first expert, is what every
# recording made before the option had.
LATER_TASK_KEYS = {"variant": [], "object_scale": 0.8, "distractors": 3, "mode_ratio": 0.5, "expert_revision": 1}


def recorded_task(task: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in task.items() if not (k in LATER_TASK_KEYS and v == LATER_TASK_KEYS[k])}


def _same_spec(stored: dict[str, Any] | None, spec: dict[str, Any]) -> bool:
    if not isinstance(stored, dict):
        return False
    stored = {**stored, "task": recorded_task(stored.get("task") or {})}
    return stored == spec


def record_dataset(
    spec: RecordSpec,
    out: str | Path,
    overwrite: bool = False,
    advance: Callable[[int], object] | None = None,
) -> dict[str, Any]:
    """Record ``spec.episodes`` successful demonstrations into ``out``; resume an interrupted run.

    ``advance(n)`` is called as episodes are kept (with the resumed count first), for progress bars.
    """
    advance = advance or (lambda n: None)
    import dataclasses
    import json

    from bikc.files import atomic_write_text
    from bikc.registry import TASKS

    out = Path(out)
    entry, task_cfg = TASKS.validate(spec.task, where="task")
    if getattr(task_cfg, "variant", None):
        raise DataError(f"task.variant {list(task_cfg.variant)} is for evaluation only (tools/eval.py --run RUN "
                        f"task.variant=[...]); demonstrations are recorded without it")
    revision = entry.cls.resolve_expert_revision(task_cfg.expert_revision)
    # every setting that applies, the expert's revision resolved (the workers record with this task)
    spec.task = {"name": entry.name, **dataclasses.asdict(task_cfg), "expert_revision": revision}
    spec_dict = {
        "task": recorded_task(spec.task),
        "episodes": spec.episodes,
        "episodes_per_shard": spec.episodes_per_shard,
        "noise": spec.noise,
        "jpeg_quality": spec.jpeg_quality,
        "format_version": FORMAT_VERSION,
        # only when on, so recordings made before the option existed still match their spec
        **({"dart": spec.dart, "dart_steps": spec.dart_steps} if spec.dart > 0 else {}),
    }
    if (out / MANIFEST).is_file() and not overwrite:
        manifest = read_manifest(out)
        if _same_spec(manifest.get("spec"), spec_dict):
            log.info("%s is already complete (%d episodes); nothing to record", out, manifest["episodes"])
            advance(manifest["episodes"])
            return manifest
        old = manifest.get("spec") or {}
        diff = {k: (old.get(k), v) for k, v in spec_dict.items() if old.get(k) != v}
        raise DataError(
            f"--out {out} holds a finished recording with other settings (recorded, asked: {diff}); "
            f"choose another folder or pass --overwrite to replace it"
        )
    previous = check_out_dir(out, overwrite)
    if previous is not None and not _same_spec(previous.get("spec"), spec_dict):
        raise DataError(
            f"--out {out} holds an unfinished recording with other settings ({previous.get('spec')}); "
            f"rerun with those settings to resume, or pass --overwrite"
        )
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / ".record.json", json.dumps({"spec": spec_dict}, sort_keys=True))

    sizes = spec.shard_sizes()
    rows: list[dict[str, Any] | None] = [None] * len(sizes)
    attempts = successes = 0
    todo = []
    for i in range(len(sizes)):
        row_path = out / f".{shard_name(i)}.json"
        if (out / shard_name(i)).is_file() and row_path.is_file():
            row = json.loads(row_path.read_text())
            if row.get("sha256") == sha256_file(out / shard_name(i)):
                rows[i] = row
                attempts += row.get("attempts", row["episodes"])
                successes += row["episodes"]
                continue
        todo.append(i)
    done_eps = sum(r["episodes"] for r in rows if r)
    if done_eps:
        log.info("resuming: %d of %d shards already complete", len(sizes) - len(todo), len(sizes))
    advance(done_eps)
    start = time.time()
    with _pool(spec) as run:
        for i in todo:
            episodes, tried = _collect_shard(run, i, sizes[i], spec, lambda: advance(1))
            row = write_shard(out / shard_name(i), episodes)
            row["attempts"] = tried
            atomic_write_text(out / f".{shard_name(i)}.json", json.dumps(row, sort_keys=True))
            rows[i] = row
            attempts += tried
            successes += len(episodes)
    elapsed = time.time() - start
    manifest = {
        "format_version": FORMAT_VERSION,
        "task": spec.task["name"],
        "spec": spec_dict,
        "episodes": sum(r["episodes"] for r in rows),
        "frames": sum(r["frames"] for r in rows),
        "shards": rows,
        "expert_attempts": attempts,
        "expert_success_rate": successes / attempts if attempts else None,
        "source": "scripted",
        "record_seconds": round(elapsed, 2),
    }
    write_manifest(out, manifest)
    for p in out.glob(".shard-*.json"):
        p.unlink()
    (out / ".record.json").unlink(missing_ok=True)
    return manifest


class _pool:
    """A spawn-context process pool (each worker builds its own env and GL context), or in-process."""

    def __init__(self, spec: RecordSpec) -> None:
        self.spec = spec
        self.pool = None

    def __enter__(self) -> Callable[[list[tuple[int, float, int]]], Iterator]:
        from bikc.envs.gl import ensure_gl

        ensure_gl()  # fail here, once, and let the spawned workers inherit the chosen MUJOCO_GL
        if self.spec.workers > 1:
            ctx = mp.get_context("spawn")
            self.pool = ctx.Pool(self.spec.workers, initializer=_worker_init, initargs=(self.spec.task, self.spec.setup))
            return lambda jobs: self.pool.imap(_record_job, jobs)
        _worker_init(self.spec.task, self.spec.setup)
        if "error" in _WORKER:
            raise _WORKER.pop("error")
        return lambda jobs: map(_record_job, jobs)

    def __exit__(self, *exc: object) -> None:
        if self.pool is not None:
            if exc[0] is None:
                self.pool.close()
            else:
                self.pool.terminate()
            self.pool.join()


def _collect_shard(run, index: int, needed: int, spec: RecordSpec, tick) -> tuple[list[Episode], int]:
    """The first ``needed`` successful episodes of shard ``index``'s seed block, in seed order."""
    base = index * SEED_BLOCK
    kept: list[Episode] = []
    tried = 0
    next_seed = base
    while len(kept) < needed:
        batch = max(needed - len(kept), spec.workers)
        if next_seed + batch > base + SEED_BLOCK:
            raise DataError(f"shard {index}: the expert failed on too many seeds of its block; check the task setup")
        jobs = [(s, spec.noise, spec.jpeg_quality, spec.dart, spec.dart_steps) for s in range(next_seed, next_seed + batch)]
        next_seed += batch
        for _seed, ep, ok in run(jobs):
            if len(kept) >= needed:  # a speculative attempt of a parallel batch, not needed: not counted
                continue
            tried += 1
            if ok:
                kept.append(ep)
                tick()
    return kept, tried
