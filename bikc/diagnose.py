"""Offline diagnostics of a trained run on its held-out demonstrations (``tools/diagnose.py``).

Three questions a user tuning a task asks before looking at closed-loop rollouts:

* keypose predictor: how far are its samples from the labelled next keypose, per arm, for random draws
  (the paper's sampling) and for the deterministic sample (noise at its centre)? How much do random
  draws scatter around their own mean? How often is a draw within eps of the label, in the sense of the
  reach rule (coordination: both arms; otherwise either)?
* trajectory generator: the action error of random and deterministic chunks and the spread of random
  chunks for the same observation;
* the labels themselves: replaying a demonstration's own joint states against its labels, how often does
  the reach rule fire within a few steps of a sub-stage's start (a "micro sub-stage" that ends before it
  began), and how often does it never fire before the next keypose step?
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
import torch

from bikc.data.datamodule import DataSpec, EpisodeSamples, sub_stage_fields, substage_index
from bikc.data.shards import Episode
from bikc.policy.base import ModelInputs
from bikc.reach import coordination_from_probability, keypose_reached
from bikc.robot import ARM, ARM_JOINT_IDX


def _spec_for(module: torch.nn.Module, mode: str, folder: str, labels: str | None) -> DataSpec:
    inputs = ModelInputs.of(module)
    horizon = int(getattr(module, "horizon", 16))
    # a generator's sub-stages as it was trained on them (reach-aligned with trajectory.switch_eps)
    section = getattr(module, "section", None) if mode == "trajectory" else None
    switch = sub_stage_fields(section) if section is not None else {}
    return DataSpec(folder=folder, mode=mode, labels=labels, cameras=list(inputs.cameras) or None,
                    obs_horizon=inputs.obs_horizon, horizon=horizon, use_object_state=inputs.use_object_state, **switch)


def _batches(samples: Sequence[dict[str, Any]], keys: Iterable[str], size: int):
    keys = list(keys)
    for i in range(0, len(samples), size):
        part = samples[i : i + size]
        b = {k: torch.as_tensor(np.stack([s[k] for s in part])) for k in keys if k in part[0]}
        if "images" in part[0]:
            b["images"] = {c: torch.as_tensor(np.stack([s["images"][c] for s in part])) for c in part[0]["images"]}
        yield part, b


def _with_temperature(head: torch.nn.Module, temperature: float):
    """A context that sets a head's ``sample_temperature`` (None: the head has no such setting)."""
    cfg = getattr(head, "cfg", None)
    if cfg is None or not dataclasses.is_dataclass(cfg) or "sample_temperature" not in {f.name for f in dataclasses.fields(cfg)}:
        return None

    class _Ctx:
        def __enter__(self):
            head.cfg = dataclasses.replace(cfg, sample_temperature=temperature)

        def __exit__(self, *exc):
            head.cfg = cfg

    return _Ctx()


def _samples(episodes: Sequence[Episode], spec: DataSpec, labels: dict | None, stride: int) -> list[dict[str, Any]]:
    expand = EpisodeSamples(spec, labels)
    out = []
    for ep in episodes:
        j_of_t = substage_index(labels[ep.key]["steps"], ep.length)[0] if labels is not None else None
        for s in expand(ep):
            if s["t"] % stride == 0:
                if j_of_t is not None:
                    s["next_index"] = int(j_of_t[s["t"]]) + 1  # which labelled keypose is the target
                out.append(s)
    return out


def keypose_diagnostics(predictor, episodes: Sequence[Episode], labels: dict, folder: str, labels_name: str,
                        eps: float, draws: int = 8, stride: int = 4, seed: int = 0, mode_threshold: float = 0.5) -> dict[str, Any]:
    """Per-arm errors of random and deterministic keypose samples on ``episodes`` (every ``stride``-th step)."""
    samples = _samples(episodes, _spec_for(predictor, "keypose", folder, labels_name), labels, stride)
    gen = torch.Generator().manual_seed(seed)
    rand, det, target, modes, probs = [], [], [], [], []
    for part, b in _batches(samples, ("state", "keypose_cur"), 512):
        ks = []
        for _ in range(draws):
            k, p = predictor.predict(b, generator=gen)
            ks.append(k.numpy())
        rand.append(np.stack(ks, axis=1))  # (b, draws, 14)
        probs.append(p.numpy())
        ctx = _with_temperature(predictor.head, 0.0)
        if ctx is not None:
            with ctx:
                det.append(predictor.predict(b, generator=gen)[0].numpy())
        target.append(np.stack([s["keypose_next"] for s in part]))
        modes.append(np.array([s["mode_next"] for s in part]))
    rand_a, target_a, modes_a = np.concatenate(rand), np.concatenate(target), np.concatenate(modes).astype(bool)
    out: dict[str, Any] = {"samples": int(len(target_a)), "draws": draws, "eps": eps}
    out["random"] = _keypose_errors(rand_a, target_a, modes_a, eps)
    spread = rand_a - rand_a.mean(axis=1, keepdims=True)
    out["random"]["spread_left"] = float(np.linalg.norm(spread[..., :ARM], axis=-1).mean())
    out["random"]["spread_right"] = float(np.linalg.norm(spread[..., ARM:], axis=-1).mean())
    if det:
        out["deterministic"] = _keypose_errors(np.concatenate(det)[:, None], target_a, modes_a, eps)
    # the same errors split by which keypose of the episode is the target (1 = the first after the start)
    index = np.array([s["next_index"] for s in samples])
    det_a = np.concatenate(det)[:, None] if det else None
    out["by_keypose"] = {}
    for i in sorted(set(index.tolist())):
        m = index == i
        row = {"samples": int(m.sum()), "random": _keypose_errors(rand_a[m], target_a[m], modes_a[m], eps),
               # mean |error| of the random draws per joint value (left 0-6, right 7-13; 6 and 13: grippers)
               "abs_error_per_joint": np.abs(rand_a[m] - target_a[m][:, None]).mean(axis=(0, 1)).round(4).tolist()}
        if det_a is not None:
            row["deterministic"] = _keypose_errors(det_a[m], target_a[m], modes_a[m], eps)
        out["by_keypose"][str(i)] = row
    p = np.concatenate(probs)
    out["mode_accuracy"] = float((coordination_from_probability(p, mode_threshold) == modes_a).mean())
    return out


def _keypose_errors(pred: np.ndarray, target: np.ndarray, modes: np.ndarray, eps: float) -> dict[str, float]:
    """``pred`` (N, draws, 14) against ``target`` (N, 14)."""
    d_left = np.linalg.norm(pred[..., :ARM] - target[:, None, :ARM], axis=-1)  # (N, draws)
    d_right = np.linalg.norm(pred[..., ARM:] - target[:, None, ARM:], axis=-1)
    n, k = d_left.shape
    flat_pred, flat_target = pred.reshape(n * k, -1), np.repeat(target, k, axis=0)
    within = keypose_reached(flat_pred, flat_target, np.repeat(modes, k), eps)
    return {"l2_left": float(d_left.mean()), "l2_right": float(d_right.mean()),
            "within_eps_left": float((d_left < eps).mean()), "within_eps_right": float((d_right < eps).mean()),
            "within_eps_rule": float(within.mean())}


def trajectory_diagnostics(generator, episodes: Sequence[Episode], labels: dict | None, folder: str, labels_name: str | None,
                           draws: int = 4, stride: int = 4, seed: int = 0) -> dict[str, Any]:
    """Action error of random and deterministic chunks, the spread of random chunks (per joint, rad or
    normalized gripper units) and their roughness (mean |a_(i+1) - a_i| over the arm joints within a chunk,
    rad, beside the demonstrated chunks' own), over ``episodes``."""
    use_kp = bool(getattr(generator, "use_keypose", False))
    spec = _spec_for(generator, "trajectory", folder, labels_name if use_kp else None)
    samples = _samples(episodes, spec, labels if use_kp else None, stride)
    gen = torch.Generator().manual_seed(seed)
    rand, det, target = [], [], []
    keys = ("state", "keypose_next") if use_kp else ("state",)
    keys += ("stage_time",) if getattr(generator, "clock_steps", 0) else ()  # a sub-stage clock's input
    for part, b in _batches(samples, keys, 512):
        rand.append(np.stack([generator.predict_chunk(b, generator=gen).numpy() for _ in range(draws)], axis=1))
        ctx = _with_temperature(generator.head, 0.0)
        if ctx is not None:
            with ctx:
                det.append(generator.predict_chunk(b, generator=gen).numpy())
        target.append(np.stack([s["action"] for s in part]))
    rand_a, target_a = np.concatenate(rand), np.concatenate(target)  # (N, draws, H, 14), (N, H, 14)
    out: dict[str, Any] = {"samples": int(len(target_a)), "draws": draws}
    out["random"] = {"action_mse": float(((rand_a - target_a[:, None]) ** 2).mean()),
                     "first_action_abs": float(np.abs(rand_a[:, :, 0] - target_a[:, None, 0]).mean()),
                     "spread_std": float(rand_a.std(axis=1).mean()),
                     "step_abs": _step_abs(rand_a)}
    out["demonstrated_step_abs"] = _step_abs(target_a)
    if det:
        det_a = np.concatenate(det)
        out["deterministic"] = {"action_mse": float(((det_a - target_a) ** 2).mean()),
                                "first_action_abs": float(np.abs(det_a[:, 0] - target_a[:, 0]).mean())}
    return out


def _step_abs(chunks: np.ndarray) -> float:
    """Mean |a_(i+1) - a_i| over the arm joints (grippers left out) along the horizon axis (-2)."""
    return float(np.abs(np.diff(chunks[..., ARM_JOINT_IDX], axis=-2)).mean())


def action_step(episodes: Sequence[Episode]) -> float | None:
    """The demonstrations' mean |a_t - a_(t-1)| over the arm joints, rad per control step: what a rollout's
    ``action_step_rad`` in results.json compares with."""
    steps = [_step_abs(ep.arrays["action"].astype(np.float64)) for ep in episodes if len(ep.arrays["action"]) > 1]
    return float(np.mean(steps)) if steps else None


def label_replay(episodes: Sequence[Episode], labels: dict, eps: float, early: int = 5) -> dict[str, Any]:
    """Replay each demonstration's observed joint states against its own labels with the reach rule.

    For sub-stage j (steps t_j .. t_{j+1}) the first step t >= t_j at which q_t reaches k_{j+1} (both
    arms in coordination mode, either arm otherwise): ``early`` counts sub-stages where that happens
    within ``early`` steps of t_j, ``never`` those where it does not happen before t_{j+1} + ``early``.
    """
    n_sub = n_early = n_never = 0
    lags: list[int] = []
    by_j: dict[int, list[int]] = {}
    counts: list[int] = []
    for ep in episodes:
        lab = labels.get(ep.key)
        if lab is None:
            continue
        q = ep.arrays["qpos"].astype(np.float32)
        steps, kp, modes = lab["steps"], np.asarray(lab["keyposes"], dtype=np.float32), np.asarray(lab["modes"], dtype=bool)
        counts.append(len(steps))
        for j in range(len(steps) - 1):
            lo, hi = steps[j], steps[j + 1]
            end = min(len(q), hi + early + 1)
            window = q[lo:end]
            fired = keypose_reached(window, np.repeat(kp[j + 1][None], len(window), 0), np.repeat(modes[j + 1], len(window)), eps)
            n_sub += 1
            hits = np.flatnonzero(fired)
            if not hits.size:
                n_never += 1
                continue
            first = lo + int(hits[0])
            lags.append(first - hi)
            by_j.setdefault(j + 1, []).append(first - hi)
            if first - lo <= early:
                n_early += 1
    hist = {int(k): int(v) for k, v in zip(*np.unique(counts, return_counts=True), strict=True)} if counts else {}
    return {"episodes": len(counts), "substages": n_sub, "fires_early": n_early, "never_fires": n_never, "eps": eps,
            "early_steps": early, "fire_minus_keypose_step_median": float(np.median(lags)) if lags else None,
            "fire_minus_keypose_step_by_keypose": {j: float(np.median(v)) for j, v in sorted(by_j.items())},
            "keyposes_per_episode": hist}


def _median(values: Sequence[float]) -> float | None:
    vals = [v for v in values if v is not None]
    return float(np.median(vals)) if vals else None


SLIDE_AFTER = 75  # steps after a lift at which ``_holds`` measures how far the object slid in the fingers


def _holds(state: np.ndarray, fingers: np.ndarray, objects: Sequence[str], lift_m: float, window: int,
           later: int = SLIDE_AFTER) -> dict[str, Any]:
    """For each object lifted ``lift_m`` above where it began: the gripper that lifted it (the nearer one
    over the first ``window`` steps of the lift), the step the lift began and how far the object's centre
    hung below that gripper's finger links then (mm, median over those steps). Where the trace runs long
    enough, also how far it slid down in the fingers by ``later`` steps on (``slid_mm``: the median over
    ``window`` steps from there, less the first; positive: it hangs lower)."""
    holds = {}
    for k, name in enumerate(objects):
        z = state[:, 7 * k + 2]
        up = np.flatnonzero(z > z[0] + lift_m)
        if not up.size:
            continue
        lo, hi = int(up[0]), min(len(z), int(up[0]) + window)
        pos = state[lo:hi, 7 * k : 7 * k + 3]
        dist = np.linalg.norm(fingers[lo:hi].astype(np.float64) - pos[:, None, :], axis=2)  # (steps, 2 grippers)
        g = int(np.argmin(dist.mean(axis=0)))
        below = 1000 * (fingers[:, g, 2].astype(np.float64) - state[:, 7 * k + 2])
        holds[name] = {"gripper": ("left", "right")[g], "lifted_at": lo, "below_fingers_mm": float(np.median(below[lo:hi]))}
        if lo + later + window <= len(z):
            holds[name]["slid_mm"] = float(np.median(below[lo + later : lo + later + window]) - np.median(below[lo:hi]))
    return holds


def demonstration_hold_details(episodes: Sequence[Episode], env: Any, objects: Sequence[str], lift_m: float = 0.03,
                               window: int = 25) -> list[dict[str, dict[str, Any]]]:
    """Each demonstration's holds, measured as the traced rollouts' (``_holds``: gripper, lift step, how far
    below the fingers, how far it slid), the fingers placed by forward kinematics of the recorded joint
    states with ``env.fingers_for``."""
    return [_holds(ep.arrays["object_state"].astype(np.float64), env.fingers_for(ep.arrays["qpos"]), objects, lift_m, window)
            for ep in episodes]


def demonstration_holds(episodes: Sequence[Episode], env: Any, objects: Sequence[str], lift_m: float = 0.03,
                        window: int = 25) -> list[dict[str, float]]:
    """How far below the fingers each lifted object hung in the demonstrations themselves (mm, per episode;
    the traced rollouts' measure, the fingers placed by forward kinematics of the recorded joint states
    with ``env.fingers_for``)."""
    return hold_values(demonstration_hold_details(episodes, env, objects, lift_m, window))


def hold_values(details: Sequence[dict[str, dict[str, Any]]], key: str = "below_fingers_mm") -> list[dict[str, float]]:
    """One figure of each episode's holds (``demonstration_hold_details``), per object: ``below_fingers_mm``
    or ``slid_mm`` (objects without it left out)."""
    return [{name: h[key] for name, h in d.items() if key in h} for d in details]


def holds_against_demonstrations(rows: Sequence[dict[str, Any]], demos: Sequence[dict[str, float]],
                                 low: float = 10.0, high: float = 90.0) -> dict[str, Any]:
    """Traced rollouts (``rollout_diagnostics``'s per-rollout rows) sorted by how each object hung below the
    fingers against the demonstrations' own range (their ``low``-``high`` percentiles): per object, the
    rollouts held closer to the fingers than that range, within it, and farther, and how many of each
    succeeded. Failures bunched outside the range say the policy grasps where the expert rarely did;
    failures inside it say the grasp is not the cause."""
    out: dict[str, Any] = {}
    for name in sorted({n for d in demos for n in d}):
        vals = np.asarray([d[name] for d in demos if name in d])
        lo, hi = (float(v) for v in np.percentile(vals, [low, high]))
        bands = {"closer": [], "within": [], "farther": []}
        for r in rows:
            mm = r["holds"].get(name, {}).get("below_fingers_mm")
            if mm is not None:
                bands["closer" if mm < lo else "farther" if mm > hi else "within"].append(bool(r["success"]))
        out[name] = {"demonstrations": int(vals.size), "percentiles": [low, high], "range_mm": [lo, hi],
                     "median_mm": float(np.median(vals)),
                     **{b: {"rollouts": len(v), "successes": int(sum(v))} for b, v in bands.items()}}
    return out


def _rollout_row(e: dict[str, Any], lift_m: float, fall_m: float, window: int) -> dict[str, Any]:
    tr = e["trace"]
    a = tr["action"].astype(np.float64)
    step = np.abs(np.diff(a[:, ARM_JOINT_IDX], axis=0)).mean(axis=1) if len(a) > 1 else np.zeros(0)  # step[t-1]: into t
    row: dict[str, Any] = {"seed": e["seed"], "success": bool(e["success"]), "stages": int(sum(e["reached"])),
                           "steps": len(a), "action_step": float(step.mean()) if step.size else None}
    new = tr.get("new_chunk")
    if new is not None and step.size:
        at = np.asarray(new[1:], dtype=bool)
        row["step_at_new_chunk"] = float(step[at].mean()) if at.any() else None
        row["step_within_chunk"] = float(step[~at].mean()) if (~at).any() else None
    objects = list(e.get("trace_objects", ()))
    state = tr["object_state"].astype(np.float64)
    fingers = tr.get("fingers")
    holds = _holds(state, fingers, objects, lift_m, window) if fingers is not None else {}
    row["holds"] = holds
    falls = []
    for d in e.get("drops", []):
        if d["object"] not in objects:
            continue
        k = objects.index(d["object"])
        z = state[: d["t"] + 1, 7 * k + 2]
        top = int(np.argmax(z))
        below = np.flatnonzero(z[top:] < z[top] - fall_m)
        onset = top + int(below[0]) if below.size else int(d["t"])
        before = step[max(0, onset - 1 - window) : max(0, onset - 1)]
        falls.append({"object": d["object"], "landed_at": int(d["t"]), "fall_onset": onset,
                      "action_step_before": float(before.mean()) if before.size else None})
        held = holds.get(d["object"])
        if held is not None and "slid_mm" in held and onset < held["lifted_at"] + SLIDE_AFTER + window:
            # it fell out of the fingers before the slide's window ended: that drop is not a slide
            del held["slid_mm"]
            held["fell_at"] = onset
    row["falls"] = falls
    return row


def rollout_diagnostics(episodes: Sequence[dict[str, Any]], stages: Sequence[str], lift_m: float = 0.03,
                        fall_m: float = 0.02, window: int = 25,
                        demonstrations: Sequence[dict[str, float]] | None = None,
                        demonstration_slides: Sequence[dict[str, float]] | None = None) -> dict[str, Any]:
    """What traced closed-loop rollouts (``RolloutSpec(trace=True)``) say about their failures.

    Per rollout: the executed arm actions' change per step (rad, mean over the 12 arm joints), split into
    the steps where the policy started a new chunk and those inside one; for each object lifted (``lift_m``
    above its start), which gripper holds it and how far below that gripper's finger links it hangs over the
    first ``window`` steps of the lift and how far it slid down them later (``slid_mm``, left out for an object
    that fell before that measure's window ended: ``fell_at`` instead); for each drop, the step the fall began (``fall_m`` below the object's
    highest point) and the action change over the ``window`` steps before it. Summaries compare successes
    with failures: a rougher stretch before the falls, or objects held lower in failures, point at the cause.
    With ``demonstrations`` (``demonstration_holds``), the holds are also set against the demonstrations' own
    (``holds_against_demonstrations``); with ``demonstration_slides`` (``hold_values(..., "slid_mm")``), how
    far the objects slid in the fingers of the demonstrations (median per object): a policy whose objects
    slide where the demonstrations' do not shakes them loose (its executed actions jitter, say).
    """
    rows = [_rollout_row(e, lift_m, fall_m, window) for e in episodes]
    ok, bad = [r for r in rows if r["success"]], [r for r in rows if not r["success"]]

    def side(group: list[dict[str, Any]]) -> dict[str, Any]:
        out: dict[str, Any] = {"rollouts": len(group),
                               "with_a_drop": sum(bool(r["falls"]) for r in group),
                               "action_step": _median([r["action_step"] for r in group]),
                               "step_at_new_chunk": _median([r.get("step_at_new_chunk") for r in group]),
                               "step_within_chunk": _median([r.get("step_within_chunk") for r in group])}
        names = sorted({n for r in group for n in r["holds"]})
        out["below_fingers_mm"] = {n: _median([r["holds"][n]["below_fingers_mm"] for r in group if n in r["holds"]]) for n in names}
        out["slid_mm"] = {n: _median([r["holds"][n].get("slid_mm") for r in group if n in r["holds"]]) for n in names}
        return out

    last_stage = [0] * (len(stages) + 1)
    for r in bad:
        last_stage[min(r["stages"], len(stages))] += 1
    falls = [f for r in bad for f in r["falls"]]
    return {"rollouts": len(rows), "successes": len(ok), "successes_summary": side(ok), "failures_summary": side(bad),
            "failures_by_stages_reached": {("none" if j == 0 else stages[j - 1]): c for j, c in enumerate(last_stage) if c},
            "fall_onset_median": _median([f["fall_onset"] for f in falls]),
            "action_step_before_falls": _median([f["action_step_before"] for f in falls]),
            "window": window, "per_rollout": rows,
            **({"holds_against_demonstrations": holds_against_demonstrations(rows, demonstrations)} if demonstrations else {}),
            **({"slid_in_demonstrations_mm": {n: _median([d[n] for d in demonstration_slides if n in d])
                                              for n in sorted({n for d in demonstration_slides for n in d})}}
               if demonstration_slides else {})}
