"""Evaluation over seed blocks, the results files of a run, the paper-style tables and TensorBoard.

``results.json`` of a run holds, per evaluation seed block, the runner's summary, and their aggregate
(mean and standard deviation over blocks). Success rates divide by the number of evaluated rollouts.
Tables follow the paper's Tables I and IV: per-stage success, cumulative as the paper reports it (the
fraction of all rollouts that reached the stage; a column never increases downwards), overall success
with its 95% Wilson interval, inference latency (ms per network call) and task duration (s, control
time plus inference time, over the successful rollouts). The conditional rates (stage reached given the
previous one) are kept in results.json under ``aggregate.conditional``.
"""

from __future__ import annotations

import io
import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from bikc.config import EvaluateSection
from bikc.files import atomic_write_text


def _mean_std(values: Sequence[float | None]) -> dict[str, float | None]:
    vals = [v for v in values if v is not None]
    if not vals:
        return {"mean": None, "std": None}
    return {"mean": float(np.mean(vals)), "std": float(np.std(vals)) if len(vals) > 1 else 0.0}


def wilson_interval(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion (95% for the default z)."""
    if n <= 0:
        return (0.0, 1.0)
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def difference_interval(s1: int, n1: int, s2: int, n2: int, z: float = 1.959964) -> tuple[float, float]:
    """A 95% interval (default z) for the difference of two binomial proportions s1/n1 - s2/n2:
    Newcombe's hybrid score interval, built from the two Wilson intervals (it stays inside [-1, 1] and
    keeps its coverage near 0 and 1, where the Wald interval does not)."""
    p1, p2 = (s1 / n1 if n1 else 0.0), (s2 / n2 if n2 else 0.0)
    l1, u1 = wilson_interval(s1, n1, z)
    l2, u2 = wilson_interval(s2, n2, z)
    d = p1 - p2
    return (d - math.sqrt((p1 - l1) ** 2 + (u2 - p2) ** 2), d + math.sqrt((u1 - p1) ** 2 + (p2 - l2) ** 2))


def paired_difference_interval(runs: Sequence[dict[str, Any]], refs: Sequence[dict[str, Any]], level: float = 0.95,
                               draws: int = 10000, seed: int = 0) -> tuple[float, float] | None:
    """A ``level`` interval for (mean success of ``runs``) - (mean success of ``refs``), paired by environment seed.

    Each argument holds results.json dictionaries. When every run of both methods rolled out the same environment
    seeds (as the training seeds of a sweep do: each evaluates the same initial scenes), the difference is the mean
    over those seeds of d_k = (share of ``runs`` that succeeded from seed k) - (share of ``refs`` that did), and its
    interval is the percentile bootstrap over the seeds (``draws`` resamples, a fixed generator: the same table every
    time). Unlike Newcombe's interval over pooled rollouts, it holds that the rollouts from one scene are not
    independent, across training seeds and across methods. None when the runs do not share one set of seeds."""
    def outcomes(res: dict[str, Any]) -> dict[int, bool] | None:
        eps = res.get("episodes") or []
        out = {int(e["seed"]): bool(e["success"]) for e in eps if "seed" in e and "success" in e}
        return out if out and len(out) == len(eps) else None

    tables = [outcomes(r) for r in (*runs, *refs)]
    if not runs or not refs or any(t is None for t in tables) or len({frozenset(t) for t in tables}) != 1:
        return None
    seeds = sorted(tables[0])
    hits = np.array([[t[k] for k in seeds] for t in tables], dtype=float)
    d = hits[:len(runs)].mean(axis=0) - hits[len(runs):].mean(axis=0)
    picks = np.random.default_rng(seed).integers(0, len(d), size=(draws, len(d)))
    means = d[picks].mean(axis=1)
    tail = 100 * (1 - level) / 2
    return float(np.percentile(means, tail)), float(np.percentile(means, 100 - tail))


# the per-block figures that aggregate and seed_mean take the mean and std of
SUMMARY_FIGURES = ("overall", "latency_ms", "latency_p50_ms", "duration_s", "sim_seconds", "action_step_rad", "drop_rate")


def aggregate(blocks: Sequence[dict[str, Any]], stages: Sequence[str]) -> dict[str, Any]:
    """Mean and std over seed blocks of each block's summary figures; ``stages`` holds the cumulative
    rates (the paper's convention), ``conditional`` the rates given the previous stage."""
    out: dict[str, Any] = {"blocks": len(blocks), "rollouts": int(sum(b["n"] for b in blocks))}
    out["stages"] = {s: _mean_std([b["cumulative"][s] for b in blocks]) for s in stages}
    out["conditional"] = {s: _mean_std([b["conditional"][s] for b in blocks]) for s in stages}
    for key in SUMMARY_FIGURES:
        out[key] = _mean_std([b.get(key) for b in blocks])
    successes = int(sum(b["counts"][stages[-1]] for b in blocks)) if stages else 0
    out["successes"] = successes
    out["overall_ci95"] = list(wilson_interval(successes, out["rollouts"]))
    return out


def worker_threads(workers: int) -> int | None:
    """Torch threads per rollout worker: the cores shared out among several workers (None: one worker keeps
    torch's default)."""
    import os

    return max(1, (os.cpu_count() or 1) // workers) if workers > 1 else None


def evaluate_blocks(policy, task: dict[str, Any], ev: EvaluateSection, video_dir: Path | None, manifest: dict | None = None,
                    setup: Callable[[], Any] | None = None, advance: Callable[[int], Any] | None = None) -> dict[str, Any]:
    """``ev.seeds`` blocks of ``ev.episodes`` rollouts on evaluation seeds (never demo seeds);
    ``setup`` fills the registries of the rollout workers (a :class:`bikc.plugins.PluginSet`)."""
    from bikc.data.record import check_seeds_disjoint, eval_seeds
    from bikc.envs.runner import RolloutSpec, evaluate
    from bikc.registry import TASKS

    entry, _ = TASKS.validate(task, where="task")
    stages = list(entry.cls.stages)
    workers = ev.workers
    threads = worker_threads(workers)
    blocks, episodes = [], []
    for b in range(ev.seeds):
        seeds = eval_seeds(ev.episodes, offset=ev.seed_offset + b * ev.episodes, seed_set=ev.seed_set)
        if manifest is not None:
            check_seeds_disjoint(seeds, manifest)
        spec = RolloutSpec(task=task, seeds=seeds, workers=workers, batch_size=ev.batch_size,
                           video_first=ev.videos if b == 0 and video_dir else 0,
                           video_dir=str(video_dir) if video_dir else None,
                           video_resolution=tuple(ev.video_resolution), threads=threads, setup=setup)
        out = evaluate(policy, spec, advance=advance)
        blocks.append(out["summary"])
        episodes += [{**e, "block": b} for e in out["episodes"]]
    out = {"task": task["name"], "stages": stages, "aggregate": aggregate(blocks, stages), "blocks": blocks, "episodes": episodes,
           "seed_set": ev.seed_set}
    kp = keypose_summary(episodes)
    if kp:
        out["keyposes"] = kp
    modes = mode_summary(episodes, getattr(entry.cls, "modes", None))
    if modes:
        out["modes"] = modes
    return out


def mode_summary(episodes: Sequence[dict[str, Any]], modes: Sequence[str] | None) -> dict[str, Any] | None:
    """A multi-modal task's rollouts by the behaviour mode they took (the paper's Table III): per mode
    (and "none": neither arm touched the object) its share of all rollouts and the success rate of those
    rollouts. None for a task with one mode."""
    if not modes:
        return None
    n = len(episodes)
    out = {}
    for m in [*modes, None]:
        mine = [e for e in episodes if e.get("mode") == m]
        out[m or "none"] = {"rollouts": len(mine), "share": len(mine) / n if n else None,
                            "success": float(np.mean([e["success"] for e in mine])) if mine else None}
    return out


def modes_table(rows: Sequence[dict[str, Any]]) -> str:
    """Rows with ``results.modes``: per method, the share of rollouts in each mode and the success in it."""
    rows = [r for r in rows if r["results"].get("modes")]
    if not rows:
        return ""
    modes = list(rows[0]["results"]["modes"])
    head = ["method", *[f"{m} (% of rollouts)" for m in modes], *[f"success in {m} (%)" for m in modes if m != "none"]]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

    def pct(x: float | None) -> str:
        return "–" if x is None else f"{100 * x:.0f}"

    for r in rows:
        md = r["results"]["modes"]
        lines.append("| " + " | ".join([r["method"], *[pct(md[m]["share"]) for m in modes],
                                        *[pct(md[m]["success"]) for m in modes if m != "none"]]) + " |")
    return "\n".join(lines) + "\n"


def keypose_summary(episodes: Sequence[dict[str, Any]]) -> dict[str, Any] | None:
    """How many keyposes a hierarchical policy predicted and reached per episode (None for flat ones)."""
    infos = [e["policy"] for e in episodes if isinstance(e.get("policy"), dict) and "keyposes_predicted" in e["policy"]]
    if not infos:
        return None
    reached = [int(i["keyposes_reached"]) for i in infos]
    return {"predicted_mean": float(np.mean([i["keyposes_predicted"] for i in infos])),
            "reached_mean": float(np.mean(reached)),
            "reached_histogram": {int(k): int(v) for k, v in zip(*np.unique(reached, return_counts=True), strict=True)},
            "redraws_mean": float(np.mean([i.get("keypose_redraws", 0) for i in infos]))}


# -- tables ------------------------------------------------------------------------------------------
def _pct(ms: dict[str, float | None]) -> str:
    if ms["mean"] is None:
        return "–"
    return f"{100 * ms['mean']:.1f}" + (f" ± {100 * ms['std']:.1f}" if ms.get("std") else "")


def _num(ms: dict[str, float | None], fmt: str = "{:.1f}") -> str:
    return "–" if ms["mean"] is None else fmt.format(ms["mean"])


def markdown_table(rows: Sequence[dict[str, Any]]) -> str:
    """Rows: {'method', 'results' (a results.json), optional 'wall_minutes'} of one task."""
    if not rows:
        return "(no evaluated runs)\n"
    stages = rows[0]["results"]["stages"]
    head = ["method", *[f"{s} (%)" for s in stages], "overall (%)", "95% CI", "latency (ms)", "duration (s)", "rollouts", "wall (min)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        a = r["results"]["aggregate"]
        name = r["method"] + (" [tuning seeds]" if r["results"].get("seed_set") == "tuning" else "")
        cells = [name, *[_pct(a["stages"][s]) for s in stages], _pct(a["overall"]), _ci(a.get("overall_ci95")),
                 _num(a["latency_ms"]), _num(a["duration_s"], "{:.2f}"), str(a["rollouts"]),
                 "–" if r.get("wall_minutes") is None else f"{r['wall_minutes']:.1f}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def seed_mean(rows: Sequence[dict[str, Any]], method: str) -> dict[str, Any]:
    """One table row from runs of the same method with different training seeds: mean and std over the
    seeds of each run's figures (each run's own mean over its evaluation blocks); the 95% interval pools
    every rollout of every seed."""
    aggs = [r["results"]["aggregate"] for r in rows]
    stages = rows[0]["results"]["stages"]
    agg: dict[str, Any] = {"blocks": sum(a["blocks"] for a in aggs), "rollouts": sum(a["rollouts"] for a in aggs)}
    for group in ("stages", "conditional"):
        agg[group] = {s: _mean_std([a[group][s]["mean"] for a in aggs]) for s in stages}
    for key in SUMMARY_FIGURES:
        agg[key] = _mean_std([a.get(key, {}).get("mean") for a in aggs])
    successes = sum(int(a.get("successes", round(a["overall"]["mean"] * a["rollouts"]))) for a in aggs)
    agg["successes"] = successes
    agg["overall_ci95"] = list(wilson_interval(successes, agg["rollouts"]))
    walls = [r.get("wall_minutes") for r in rows if r.get("wall_minutes") is not None]
    results = {k: v for k, v in rows[0]["results"].items() if k not in ("modes", "keyposes")}  # per-run figures stay per run
    return {"method": method, "results": {**results, "aggregate": agg, "seeds": [r.get("seed") for r in rows]},
            "wall_minutes": float(np.mean(walls)) if walls else None}


def difference_table(rows: Sequence[dict[str, Any]], against: str) -> str:
    """Each method's overall success minus that of ``against``, in percentage points, for rows of one task.

    Rows are paired by variant and seed set: a row's variant is its label after its base method's name
    (``base``, e.g. "bikc_plus, temporal ensembling" -> ", temporal ensembling"), so "cp, temporal ensembling"
    is compared with "bikc_plus, temporal ensembling" and never with the chunked "bikc_plus". Seed-mean rows
    are skipped: the runs themselves are paired. The difference is that of the means over training seeds;
    per-seed differences are given where both methods have the seed, with their std; the interval is
    Newcombe's 95% interval over the pooled rollouts (it holds the rollouts' sampling error, not the
    spread between training seeds), and, where every run rolled out the same environment seeds, the bootstrap
    interval paired by environment seed (``paired_difference_interval``)."""
    groups: dict[tuple[str, str, str | None], list[dict[str, Any]]] = {}
    for r in rows:
        base = r.get("base")
        if base is None or "(mean of" in r["method"]:
            continue
        variant = r["method"][len(base):] if r["method"].startswith(base) else ", " + r["method"]
        groups.setdefault((base, variant, r["results"].get("seed_set")), []).append(r)
    lines = []
    for (base, variant, seed_set), group in groups.items():
        ref = groups.get((against, variant, seed_set))
        if base == against or not ref:
            continue
        a, b = seed_mean(group, base)["results"]["aggregate"], seed_mean(ref, against)["results"]["aggregate"]
        by_seed = {r.get("seed"): r["results"]["aggregate"]["overall"]["mean"] for r in ref if r.get("seed") is not None}
        paired = sorted((r["seed"], r["results"]["aggregate"]["overall"]["mean"] - by_seed[r["seed"]]) for r in group
                        if r.get("seed") in by_seed)
        distinct = bool(paired) and len({sd for sd, _ in paired}) == len(paired)
        per_seed = "/".join(f"{100 * d:+.1f}" for _, d in paired) if distinct else "–"
        spread = f"{100 * float(np.std([d for _, d in paired])):.1f}" if distinct and len(paired) > 1 else "–"
        lo, hi = difference_interval(a["successes"], a["rollouts"], b["successes"], b["rollouts"])
        diff = a["overall"]["mean"] - b["overall"]["mean"]
        by_scene = paired_difference_interval([r["results"] for r in group], [r["results"] for r in ref])
        scene = "–" if by_scene is None else f"{100 * by_scene[0]:+.1f} to {100 * by_scene[1]:+.1f}"
        name = f"{base} − {against}{variant}" + (" [tuning seeds]" if seed_set == "tuning" else "")
        lines.append(f"| {name} | {len(group)} / {len(ref)} | {per_seed} | {100 * diff:+.1f} | {spread} | "
                     f"{100 * lo:+.1f} to {100 * hi:+.1f} | {scene} |")
    if not lines:
        return ""
    head = ("| difference | runs | per training seed (points) | mean (points) | std over seeds | 95% interval (rollouts) "
            "| 95% interval (paired by environment seed) |\n|---|---|---|---|---|---|---|\n")
    return head + "\n".join(lines) + "\n"


def _ci(ci: Sequence[float] | None) -> str:
    return "–" if not ci else f"{100 * ci[0]:.0f}–{100 * ci[1]:.0f}"


TABLE_NOTE = (
    "Per-stage success is cumulative, as in the paper's Table I: the percentage of all rollouts that reached "
    "the stage (and every earlier one); overall = last stage. 95% CI: Wilson interval of the overall rate "
    "over all rollouts. Latency: mean wall time of one policy network call (the keypose predictor and "
    "the trajectory generator count as separate calls). Duration: control time to success plus the "
    "inference time spent in the episode, over successful rollouts. ± is the std over evaluation seed "
    "blocks (over training seeds in tools/compare.py's seed rows).\n"
)


def bar_chart(rows: Sequence[dict[str, Any]], path: Path, title: str) -> Path:
    """Grouped bars: per-stage and overall success for each method; written atomically as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    stages = rows[0]["results"]["stages"]
    groups = [*stages, "overall"]
    width = 0.8 / max(1, len(rows))
    fig, ax = plt.subplots(figsize=(2 + 1.6 * len(groups), 4))
    x = np.arange(len(groups))
    for i, r in enumerate(rows):
        a = r["results"]["aggregate"]
        vals = [a["stages"][s]["mean"] or 0.0 for s in stages] + [a["overall"]["mean"] or 0.0]
        errs = [a["stages"][s]["std"] or 0.0 for s in stages] + [a["overall"]["std"] or 0.0]
        bars = ax.bar(x + (i - (len(rows) - 1) / 2) * width, [100 * v for v in vals], width,
                      yerr=[100 * e for e in errs], label=r["method"], capsize=2, color=plt.cm.tab20(i % 20))
        ax.bar_label(bars, labels=[f"{100 * v:.0f}" for v in vals], fontsize=7, padding=1)
    ax.set_xticks(x, groups)
    ax.set_ylabel("success (%)")
    ax.set_ylim(0, 109)
    ax.set_title(title)
    ax.legend(fontsize=8, ncols=min(5, len(rows)), loc="upper center", bbox_to_anchor=(0.5, -0.08))
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120)
    plt.close(fig)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(buf.getvalue())
    tmp.replace(path)
    return path


def write_results(run_dir: Path, results: dict[str, Any]) -> Path:
    return atomic_write_text(run_dir / "results.json", json.dumps(results, indent=2) + "\n")


def read_results(run_dir: Path) -> dict[str, Any] | None:
    path = Path(run_dir) / "results.json"
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError:
        return None


# -- TensorBoard -------------------------------------------------------------------------------------
def _gif(frames: Sequence[np.ndarray], fps: int) -> bytes:
    from PIL import Image

    imgs = [Image.fromarray(f) for f in frames]
    buf = io.BytesIO()
    imgs[0].save(buf, format="GIF", save_all=True, append_images=imgs[1:], duration=max(20, int(1000 / fps)), loop=0)
    return buf.getvalue()


def log_video(writer, tag: str, video: Path, step: int, every: int = 4, size: int = 160) -> None:
    """An MP4 as an animated GIF in TensorBoard's Images tab (no moviepy needed)."""
    import cv2
    from tensorboard.compat.proto.summary_pb2 import Summary

    cap = cv2.VideoCapture(str(video))
    frames, k = [], 0
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        if k % every == 0:
            h, w = frame.shape[:2]
            scale = size / max(h, w)
            frames.append(cv2.resize(frame, (int(w * scale), int(h * scale)))[..., ::-1].copy())
        k += 1
    cap.release()
    if not frames:
        return
    h, w = frames[0].shape[:2]
    img = Summary.Image(height=h, width=w, colorspace=3, encoded_image_string=_gif(frames, fps=max(1, 50 // every)))
    writer._get_file_writer().add_summary(Summary(value=[Summary.Value(tag=tag, image=img)]), step)


def log_evaluation(log_dir: Path, results: dict[str, Any], step: int, hparams: dict[str, Any] | None = None) -> None:
    """Evaluation scalars under the same tags for every method, so runs overlay in TensorBoard:
    ``eval/success/<stage>``, ``eval/success/overall``, ``eval/latency_ms``, ``eval/duration_s``,
    ``eval/action_step_rad``, ``eval/drop_rate``; one event file in ``log_dir`` (an earlier evaluation's is replaced)."""

    a = results["aggregate"]
    writer = fresh_writer(log_dir)
    try:
        for s in results["stages"]:  # cumulative (the paper's convention); conditional beside it
            writer.add_scalar(f"eval/success/{s}", a["stages"][s]["mean"], step)
            writer.add_scalar(f"eval/success_conditional/{s}", a["conditional"][s]["mean"], step)
        writer.add_scalar("eval/success/overall", a["overall"]["mean"], step)
        for key in ("latency_ms", "duration_s", "action_step_rad", "drop_rate"):
            if a.get(key, {}).get("mean") is not None:
                writer.add_scalar(f"eval/{key}", a[key]["mean"], step)
        for e in results["episodes"]:
            if e.get("video") and Path(e["video"]).is_file():
                log_video(writer, f"eval/rollout/seed{e['seed']}", Path(e["video"]), step)
        if hparams:
            metrics = {"hparam/overall": a["overall"]["mean"]}
            if a["latency_ms"]["mean"] is not None:
                metrics["hparam/latency_ms"] = a["latency_ms"]["mean"]
            # into the same event file (SummaryWriter.add_hparams would open a second one)
            from torch.utils.tensorboard.summary import hparams as hparams_summary

            exp, ssi, sei = hparams_summary(hparams, metrics)
            for summary in (exp, ssi, sei):
                writer.file_writer.add_summary(summary)
            for k, v in metrics.items():
                writer.add_scalar(k, v, step)
    finally:
        writer.close()


def fresh_writer(log_dir: Path):
    """A SummaryWriter on ``log_dir`` after removing the event files already there: an evaluation (or a
    report) done again replaces the last one, so the folder holds one event file and one set of curves."""
    from torch.utils.tensorboard import SummaryWriter

    log_dir = Path(log_dir)
    for old in log_dir.glob("events.out.tfevents.*"):
        old.unlink()
    return SummaryWriter(str(log_dir))


def flat_hparams(cfg: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """A config flattened to the scalar values TensorBoard's hparams accepts."""
    out: dict[str, Any] = {}
    for k, v in cfg.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flat_hparams(v, key + "."))
        elif isinstance(v, bool | int | float | str) and not (isinstance(v, float) and math.isnan(v)):
            out[key] = v
        elif v is None:
            out[key] = "null"
        else:
            out[key] = json.dumps(v)
    return out
