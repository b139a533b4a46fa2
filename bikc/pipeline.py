"""The stages ``tools/fit.py`` runs, in pipeline order, and the run folder they share."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from bikc.config import STAGE_ORDER, save_config, section
from bikc.data.record import LATER_TASK_KEYS
from bikc.errors import BikcError, ConfigError
from bikc.keyposes.settings import DEFAULT_BIMANUAL_MERGE, DEFAULT_KEYPOSE_VALUES
from bikc.registry import to_container

log = logging.getLogger("bikc")


@dataclass
class RunContext:
    cfg: DictConfig
    run_dir: Path
    force: frozenset[str] = frozenset()
    dataset: Path | None = None  # set by the record stage


StageFn = Callable[[RunContext], None]

def plugin_set(cfg: DictConfig, modules: Sequence[str] = ()):
    """The plugin loading step of a config (plus further plugin ``modules``), for spawned workers."""
    from bikc.plugins import PluginSet, plugin_dirs

    return PluginSet(tuple(str(d) for d in plugin_dirs(cfg.plugin_dirs)), tuple(dict.fromkeys([*cfg.plugins, *modules])))


def policy_plugin_set(cfg: DictConfig, policy):
    """:func:`plugin_set` plus the plugin modules a deployed policy's checkpoints were trained with (their
    hyper-parameters; no second read): what its rollout workers must load."""
    loaded = [policy.generator, *([policy.predictor] if hasattr(policy, "predictor") else [])]
    return plugin_set(cfg, [m for module in loaded for m in module.hparams.get("plugins") or []])


def make_run_dir(cfg: DictConfig) -> Path:
    name = cfg.run.name or time.strftime("%Y%m%d-%H%M%S")
    run_dir = Path(cfg.run.root) / cfg.task.name / cfg.method / name
    run_dir.mkdir(parents=True, exist_ok=True)
    return run_dir


def check_stages(cfg: DictConfig, force: set[str]) -> None:
    unknown = sorted(set(force) - set(STAGE_ORDER))
    if unknown:
        raise ConfigError(f"--force names unknown stage(s) {unknown}; stages are {list(STAGE_ORDER)}")
    missing = sorted(set(force) - set(cfg.stages))
    if missing:
        raise ConfigError(f"--force names stage(s) {missing} that this config does not run (stages: {list(cfg.stages)})")


def dataset_dir(cfg: DictConfig) -> Path:
    """The dataset folder a config trains on: ``data.path``, or one named by the recording settings."""
    if cfg.data.path:
        return Path(cfg.data.path)
    # perturbed recordings get their own folder (the plain names stay those of noise-free experts)
    extra = (f"_noise{cfg.data.noise:g}" if cfg.data.noise > 0 else "") + (
        f"_dart{cfg.data.dart:g}x{cfg.data.dart_steps}" if cfg.data.get("dart", 0) > 0 else "")
    from bikc.registry import TASKS

    cls = TASKS.get(cfg.task.name, where="task.name").cls
    ratio = cfg.task.get("mode_ratio", 0.5)
    if ratio != 0.5 and getattr(cls, "modes", None):
        extra += f"_modes{ratio:g}"  # a multi-modal task's other share of modes
    if hasattr(cls, "resolve_expert_revision"):  # a later revision of the task's scripted expert
        revision = cls.resolve_expert_revision(cfg.task.get("expert_revision"))
        extra += f"_expert{revision}" if revision > 1 else ""
    if not cfg.task.cameras:  # low-dim recordings: nothing rendered, so no resolution in the name
        return Path(cfg.data.root) / f"{cfg.task.name}_state{extra}"
    cams = "-".join(cfg.task.cameras)
    h, w = cfg.task.resolution
    return Path(cfg.data.root) / f"{cfg.task.name}_{cams}_{h}x{w}_{cfg.task.render_quality}{extra}"


def labels_name(cfg: DictConfig) -> str | None:
    """The keypose sidecar a config trains on (None: a config without keyposes)."""
    return section(cfg, "keyposes").sidecar_name() if cfg.keyposes is not None else None


def check_labels_current(cfg: DictConfig, folder: Path) -> dict:
    """Refuse to train on keypose labels written with other settings than this config's: datasets are shared
    between runs, and a run with other rules that labels the same folder later (or at the same time)
    rewrites the sidecar this run's label stage left. Returns the sidecar (read once)."""
    from bikc.data.shards import DataError
    from bikc.data.sidecar import read_sidecar, sidecar_path
    from bikc.keyposes.label import stored_settings, validate_section

    settings = validate_section(section(cfg, "keyposes"))
    name = settings.sidecar_name()
    stored = read_sidecar(folder, name)
    have = stored.get("settings")
    want = stored_settings(settings)
    if have != want:
        keys = sorted(k for k in set(want) | set(have or {}) if (have or {}).get(k) != want.get(k))
        raise DataError(f"keypose labels {sidecar_path(folder, name)} were written with other settings than this "
                        f"run's (keyposes.{', keyposes.'.join(keys)} differ): another run has labelled {folder} "
                        f"since; run this config's label stage again (tools/fit.py relabels by itself, or "
                        f"--force label), or give one of the two configs its own keyposes.name")
    return stored


def check_dataset_matches(cfg: DictConfig, folder: Path, manifest: dict) -> None:
    """A given dataset (``data.path``) must show the config's task, at the size the policy will see, before
    anything trains on it: the keypose presets, the sim evaluation and the image size all follow the task."""
    task = manifest.get("task")
    if task != cfg.task.name:
        how = (f"import it with --task {cfg.task.name} (tools/import_aloha.py) if it shows that task"
               if task in (None, "aloha") else f"set task.name={task}, or use a dataset of {cfg.task.name}")
        raise BikcError(f"data.path {folder} holds episodes of task '{task}', but the config's task is "
                        f"'{cfg.task.name}': {how}")
    recorded = (manifest.get("spec") or {}).get("task") or {}  # a bikc recording keeps its task node
    cams = list(cfg.task.cameras or [])
    missing = [c for c in cams if c not in (manifest.get("cameras") or recorded.get("cameras") or [])]
    if missing:
        raise BikcError(f"data.path {folder} has no camera '{missing[0]}' (it has {manifest.get('cameras')}); "
                        f"set task.cameras to cameras it has")
    size = manifest.get("resolution") or recorded.get("resolution")
    if cams and size and list(size) != list(cfg.task.resolution) and not _simulated(cfg.task.name):
        h, w = cfg.task.resolution
        raise BikcError(f"data.path {folder} holds {size[0]}x{size[1]} frames, but task.resolution is {[h, w]}: import "
                        f"the episodes again with tools/import_aloha.py --resize {h}x{w} (or set task.resolution={list(size)})")
    if cams and size and list(size) != list(cfg.task.resolution):
        raise BikcError(f"data.path {folder} holds {size[0]}x{size[1]} frames, but task.resolution is "
                        f"{list(cfg.task.resolution)} (what the sim renders at evaluation): set task.resolution=[{size[0]},{size[1]}]")


def _simulated(task: str) -> bool:
    from bikc.registry import TASKS

    try:
        return bool(getattr(TASKS.get(task).cls, "simulated", True))
    except Exception:  # noqa: BLE001 - an unknown task is reported elsewhere, with its own message
        return True


def stage_record(ctx: RunContext) -> None:
    """Record scripted demonstrations (or check the given dataset); resumes and skips when complete."""
    import json

    from bikc.data.record import RecordSpec, record_dataset
    from bikc.data.shards import verify_dataset
    from bikc.files import atomic_write_text

    cfg = ctx.cfg
    out = dataset_dir(cfg)
    if cfg.data.path:
        manifest = verify_dataset(out)
        check_dataset_matches(cfg, out, manifest)
        log.info("record: using the dataset at %s (%d episodes of task %s)", out, manifest["episodes"], manifest.get("task"))
    else:
        from bikc.progress import progress_bar

        if not _simulated(cfg.task.name):
            raise BikcError(f"task '{cfg.task.name}' has no simulator to record demonstrations in: set data.path to its "
                            f"episodes (imported with tools/import_aloha.py --task {cfg.task.name})")
        task = to_container(cfg.task)
        spec = RecordSpec(
            task=task,
            episodes=cfg.data.episodes,
            episodes_per_shard=cfg.data.episodes_per_shard,
            noise=cfg.data.noise,
            dart=cfg.data.dart,
            dart_steps=cfg.data.dart_steps,
            jpeg_quality=cfg.data.jpeg_quality,
            workers=cfg.data.workers,
            setup=plugin_set(cfg),
        )
        with progress_bar(total=spec.episodes, desc=f"record {cfg.task.name}", unit="ep") as bar:
            manifest = record_dataset(spec, out, overwrite="record" in ctx.force, advance=bar.update)
        log.info(
            "record: %d episodes in %s (expert success %.1f%% over %d attempts)",
            manifest["episodes"], out, 100 * manifest["expert_success_rate"], manifest["expert_attempts"],
        )
    ctx.dataset = out
    summary = {k: manifest.get(k) for k in ("task", "episodes", "frames", "expert_success_rate", "expert_attempts")}
    atomic_write_text(ctx.run_dir / "record.json", json.dumps({"dataset": str(out), **summary}, indent=2) + "\n")


def stage_label(ctx: RunContext) -> None:
    """Label the dataset with keyposes (a sidecar); skipped when labels with these settings exist."""
    import json

    from bikc.data.shards import DataError, read_manifest
    from bikc.data.sidecar import read_sidecar, sidecar_path
    from bikc.files import atomic_write_text
    from bikc.keyposes.label import label_dataset, stored_settings, validate_section
    from bikc.progress import progress_bar

    cfg = ctx.cfg
    folder = ctx.dataset or dataset_dir(cfg)
    settings = validate_section(section(cfg, "keyposes"))
    path = sidecar_path(folder, settings.sidecar_name())
    manifest = read_manifest(folder)
    wanted = {"settings": stored_settings(settings), "shards": [r["sha256"] for r in manifest.get("shards", [])]}
    old: dict = {}
    if path.is_file() and "label" not in ctx.force:
        try:
            old = read_sidecar(folder, settings.sidecar_name())
        except DataError as err:
            log.warning("label: %s; labelling again", err)
    if old and {"settings": old.get("settings"), "shards": old.get("dataset", {}).get("shards")} == wanted:
        log.info("label: %s is up to date; skipping (--force label to redo)", path)
        summary = old["summary"]
    else:
        with progress_bar(total=manifest["episodes"], desc="label keyposes", unit="ep") as bar:
            path, summary = label_dataset(folder, settings, advance=bar.update)
        log.info(
            "label: keyposes per episode min %d / mean %.1f / max %d; %.1f%% of steps in coordination -> %s",
            summary["keyposes_min"], summary["keyposes_mean"], summary["keyposes_max"],
            100 * summary["coordination_fraction"], path,
        )
    atomic_write_text(ctx.run_dir / "label.json", json.dumps({"labels": str(path), **summary}, indent=2) + "\n")


MEMBER_SEED_STRIDE = 1000  # trajectory.members: member i trains with seed + 1000 i


def member_dir(run_dir: Path, member: int) -> Path:
    """Where trajectory generator ``member`` of a run lives: trajectory/ for member 0 (every run has it),
    trajectory/member-<i>/ for the others (trajectory.members > 1)."""
    return run_dir / "trajectory" if member == 0 else run_dir / "trajectory" / f"member-{member}"


def member_checkpoints(run_dir: Path, members: int, which: str) -> list[Path]:
    """The checkpoint ``which`` (last or best) of each of a run's ``members`` trajectory generators."""
    from bikc.policy.load import find_checkpoint

    return [find_checkpoint(member_dir(run_dir, i), which) for i in range(members)]


def level_max_steps(cfg: DictConfig, level: str) -> int:
    """How many steps a level trains: its own max_steps, else train.max_steps."""
    steps = section(cfg, level).max_steps or section(cfg, "train").max_steps
    if isinstance(steps, str):  # "task" outside a loaded run config (load_config resolves it to the task's number)
        raise ConfigError(f"{level}.max_steps is {steps!r}: 'task' is resolved to a number when a run config loads "
                          f"(bikc.config.load_config); give a number of steps")
    return int(steps)


def _fit(ctx: RunContext, level: str, member: int = 0) -> None:
    """Train one level (``keypose_predictor`` or ``trajectory``, or one member of an ensemble of
    generators); resume from its last checkpoint."""
    import dataclasses
    import json

    import lightning as L
    import torch

    from bikc.cpu import set_threads, warn_if_cores_busy
    from bikc.data.datamodule import BikcDataModule, DataSpec, sub_stage_fields
    from bikc.files import atomic_write_text
    from bikc.models.levels import LEVELS
    from bikc.models.training import make_trainer
    from bikc.policy.load import readable
    from bikc.progress import tidy_lightning_logging
    from bikc.registry import ENCODERS

    cfg = ctx.cfg
    cls = LEVELS[level]
    sec = section(cfg, level)
    train = section(cfg, "train")
    trajectory = level == "trajectory"
    seed = cfg.seed + MEMBER_SEED_STRIDE * member
    name = level if member == 0 else f"{level} member {member} (seed {seed})"
    labels = labels_name(cfg) if (not trajectory or sec.keypose != "none") else None
    if labels:
        check_labels_current(cfg, Path(ctx.dataset or dataset_dir(cfg)))
    encoder, encoder_cfg = ENCODERS.validate(sec.encoder, where=f"{level}.encoder")
    cameras = encoder.cls.cameras(encoder_cfg, list(cfg.task.cameras)) or None  # what the encoder reads
    spec = DataSpec(
        folder=str(ctx.dataset or dataset_dir(cfg)), mode=cls.data_mode, labels=labels, cameras=cameras,
        obs_horizon=sec.obs_horizon, horizon=sec.horizon if trajectory else DataSpec.horizon,
        use_object_state=sec.use_object_state, val_episodes=train.val_episodes, batch_size=train.batch_size,
        num_workers=train.num_workers, shuffle_buffer=train.shuffle_buffer, seed=seed,
        **(sub_stage_fields(sec) if trajectory else {}),
    )
    threads = set_threads(train.threads)
    if train.accelerator == "cpu" or (train.accelerator == "auto" and not torch.cuda.is_available()):
        log.info("%s: training on the CPU with %d torch threads", name, threads)
        warn_if_cores_busy()
    tidy_lightning_logging()  # before Lightning's first message: each printed once
    L.seed_everything(seed, workers=True)
    dm = BikcDataModule(spec)
    dm.setup()
    obs_spec = {"state_dim": dm.meta["state_dim"], "obs_horizon": spec.obs_horizon, "cameras": cameras or [],
                "image_shape": tuple(dm.meta["image_shape"])}
    max_steps = level_max_steps(ctx.cfg, level)
    # what the module's optimizer and schedule read (the checkpoint keeps them as its hyper-parameters)
    settings = {k: getattr(train, k) for k in ("lr", "weight_decay", "warmup_steps", "grad_clip", "state_noise",
                                               "channels_last", "compile")}
    settings["max_steps"] = max_steps
    model = cls(dataclasses.asdict(sec), obs_spec, dm.stats, settings, plugins=list(cfg.plugins))
    out = member_dir(ctx.run_dir, member) if trajectory else ctx.run_dir / level
    last = out / "checkpoints" / "last.ckpt"
    if train.precision == "16-mixed" and (train.accelerator == "cpu" or not torch.cuda.is_available()):
        raise ConfigError("train.precision=16-mixed needs a CUDA GPU (float16 autocast); on a CPU use bf16-mixed or 32")
    trainer = make_trainer(out, max_steps=max_steps, monitor=cls.monitor, devices=train.devices, accelerator=train.accelerator,
                           grad_clip=train.grad_clip, val_every_steps=train.val_every_steps, ema=train.ema,
                           precision=train.precision, snapshot_every_steps=train.snapshot_every_steps)
    resume = None
    if last.is_file():
        if readable(last):
            resume = last
        else:  # a crash while last.ckpt was written: keep the file aside, resume from the best one if it loads
            aside = last.with_name(f"last.ckpt.unreadable-{time.strftime('%Y%m%d-%H%M%S')}")
            last.rename(aside)
            bests = sorted(last.parent.glob("best-*.ckpt"), key=lambda p: p.stat().st_mtime)
            resume = next((b for b in reversed(bests) if readable(b)), None)
            log.warning("%s: last.ckpt is unreadable (kept as %s); %s", name, aside.name,
                        f"resuming from {resume.name}" if resume else "starting this level again")
    trainer.fit(model, datamodule=dm, ckpt_path=str(resume) if resume else None, weights_only=True)
    if trainer.is_global_zero:
        # the final weights (and EMA), whatever step the last validation ran at; the whole training state
        # (optimizer, callbacks), so a later, longer fit resumes from it. Said explicitly: Lightning otherwise
        # logs that weights_only defaults to False, which reads like an unrestricted load (it is a save).
        trainer.save_checkpoint(last, weights_only=False)
    metrics = {k: float(v) for k, v in trainer.callback_metrics.items()}
    atomic_write_text(out / "fit.json", json.dumps({"steps": trainer.global_step, "metrics": metrics,
                                                     "best": trainer.checkpoint_callback.best_model_path}, indent=2) + "\n")
    log.info("%s: %d steps; %s", name, trainer.global_step, ", ".join(f"{k} {v:.4g}" for k, v in metrics.items() if k.startswith("val/")) or "no validation")


def stage_fit_keypose(ctx: RunContext) -> None:
    _fit(ctx, "keypose_predictor")


def _finished(out: Path, max_steps: int) -> bool:
    """A level (or member) whose training ended: fit.json (written last) at max_steps, last.ckpt loading."""
    import json

    from bikc.policy.load import readable

    try:
        steps = json.loads((out / "fit.json").read_text()).get("steps")
    except (OSError, ValueError, AttributeError):
        return False
    return steps == max_steps and readable(out / "checkpoints" / "last.ckpt")


def stage_fit_trajectory(ctx: RunContext) -> None:
    sec = section(ctx.cfg, "trajectory")
    max_steps = level_max_steps(ctx.cfg, "trajectory")
    for member in range(sec.members):
        out = member_dir(ctx.run_dir, member)
        if sec.members > 1 and _finished(out, max_steps):  # an interrupted ensemble: the members it finished stay
            log.info("trajectory member %d: trained before (%s); kept", member, out)
            continue
        _fit(ctx, "trajectory", member)


def run_checkpoints(cfg: DictConfig, run_dir: Path) -> tuple[Path | list[Path], Path | None]:
    """The trajectory generator's (with ``trajectory.members`` > 1, every member's, a list) and
    (hierarchical runs) the keypose predictor's checkpoint that ``evaluate.checkpoint`` picks in a run folder."""
    from bikc.policy.load import find_checkpoint

    which = section(cfg, "evaluate").checkpoint
    kp = find_checkpoint(run_dir / "keypose_predictor", which) if cfg.trajectory.keypose != "none" else None
    generators = member_checkpoints(run_dir, section(cfg, "trajectory").members, which)
    return (generators[0] if len(generators) == 1 else generators), kp


def run_policy(run_dir: str | Path, overrides: Sequence[str] = ()) -> tuple[DictConfig, Any]:
    """A run folder's config (with ``overrides``) and its deployed policy, built as the evaluate stage
    builds it: for a gymnasium loop or the policy server."""
    from bikc.config import load_config
    from bikc.plugins import load_builtins
    from bikc.policy.load import build_policy

    run_dir = Path(run_dir)
    if not (run_dir / "config.yaml").is_file():
        raise BikcError(f"{run_dir} is not a run folder (no config.yaml)")
    load_builtins()
    cfg = load_config(run_dir / "config.yaml", list(overrides))
    trajectory, keypose = run_checkpoints(cfg, run_dir)
    return cfg, build_policy(section(cfg, "evaluate"), trajectory, keypose, n_action_steps=cfg.trajectory.n_action_steps,
                             seed=cfg.seed)


def _parse_sampling(assignments: Sequence[str], where: str) -> dict[str, Any]:
    import yaml

    out: dict[str, Any] = {}
    for text in assignments:
        if "=" not in text:
            raise ConfigError(f"--{where} '{text}' must look like key=value")
        key, raw = text.split("=", 1)
        try:
            out[key.strip()] = yaml.safe_load(raw)
        except yaml.YAMLError:
            out[key.strip()] = raw
    return out


def set_sampling(module, assignments: Sequence[str], where: str = "sampling") -> None:
    """Change sampling settings of a loaded module's head (``steps=2``) without retraining."""
    changes = _parse_sampling(assignments, where)
    if not changes:
        return
    try:
        module.head.configure_sampling(**changes)
    except KeyError as err:
        raise ConfigError(f"--{where}: {err.args[0]}") from None
    except (TypeError, ValueError) as err:
        raise ConfigError(f"--{where} {', '.join(assignments)}: {err}") from None


def evaluate_run(cfg: DictConfig, out: Path, trajectory: Path | list[Path], keypose: Path | None = None, *, run_dir: Path | None = None,
                 label: str | None = None, sampling: Sequence[str] = (), keypose_sampling: Sequence[str] = (),
                 video_dir: Path | None = None) -> dict[str, Any]:
    """Closed-loop evaluation of checkpoints with a config's task and ``evaluate`` settings: S blocks of N
    rollouts on evaluation (or tuning) seeds, never demonstration seeds; ``results.json`` in ``out``.
    The evaluate stage and tools/eval.py both run this. Rollout workers load the config's plugin
    folders and modules and those the checkpoints were trained with."""
    import dataclasses

    from bikc.data.shards import read_manifest
    from bikc.policy.load import build_policy, trajectory_paths
    from bikc.progress import progress_bar
    from bikc.results import evaluate_blocks, write_results

    ev = section(cfg, "evaluate")
    policy = build_policy(ev, trajectory, keypose, n_action_steps=cfg.trajectory.n_action_steps, seed=cfg.seed)
    set_sampling(policy.generator, sampling, "sampling")
    if keypose_sampling:
        if not hasattr(policy, "predictor"):
            raise BikcError("--keypose-sampling: this policy has no keypose predictor")
        set_sampling(policy.predictor, keypose_sampling, "keypose-sampling")
    setup = policy_plugin_set(cfg, policy)
    folder = dataset_dir(cfg)
    manifest = read_manifest(folder) if (Path(folder) / "manifest.json").is_file() else None
    start = time.time()
    with progress_bar(total=ev.episodes * ev.seeds, desc=f"evaluate {label or cfg.method}", unit="rollout") as bar:
        results = evaluate_blocks(policy, to_container(cfg.task), ev, video_dir if video_dir is not None else out / "videos",
                                  manifest, setup=setup, advance=bar.update)
    traj_paths = [str(p) for p in trajectory_paths(trajectory)]  # several: an ensemble
    results.update({"method": label or cfg.method, "run": str(run_dir or ""), "checkpoint_step": policy.generator.checkpoint_step,
                    "seed": int(cfg.seed), "checkpoint": ev.checkpoint,
                    "checkpoints": {"trajectory": traj_paths[0] if len(traj_paths) == 1 else traj_paths, "keypose_predictor": str(keypose) if keypose else None},
                    "sampling": {"trajectory": list(sampling), "keypose": list(keypose_sampling)}, "evaluate": dataclasses.asdict(ev),
                    "nfe": policy.generator.head.nfe, "eval_seconds": time.time() - start})
    if hasattr(policy.generator, "checkpoint_steps"):  # an ensemble: every member's step
        results["checkpoint_steps"] = policy.generator.checkpoint_steps
    write_results(out, results)
    return results


def stage_evaluate(ctx: RunContext) -> None:
    """Closed-loop rollouts on evaluation seeds (S blocks of N), logged to TensorBoard; results.json."""
    from bikc.results import flat_hparams, log_evaluation

    cfg = ctx.cfg
    trajectory, keypose = run_checkpoints(cfg, ctx.run_dir)
    results = evaluate_run(cfg, ctx.run_dir, trajectory, keypose, run_dir=ctx.run_dir, video_dir=ctx.run_dir / "eval" / "videos")
    log_evaluation(ctx.run_dir / "eval", results, results["checkpoint_step"],
                   hparams=flat_hparams({k: to_container(cfg[k]) if k != "method" else cfg.method
                                         for k in ("method", "trajectory", "train", "evaluate")}))
    a = results["aggregate"]
    log.info("evaluate: overall %.1f%% (95%% CI %.0f-%.0f%%) over %d rollouts; cumulative %s; latency %.1f ms; %.0f s",
             100 * a["overall"]["mean"], 100 * a["overall_ci95"][0], 100 * a["overall_ci95"][1], a["rollouts"],
             ", ".join(f"{k} {100 * v['mean']:.0f}%" for k, v in a["stages"].items()),
             a["latency_ms"]["mean"] or float("nan"), results["eval_seconds"])
    if results.get("keyposes"):
        k = results["keyposes"]
        log.info("evaluate: keyposes per episode: %.2f predicted, %.2f reached (episodes by keyposes reached: %s)",
                 k["predicted_mean"], k["reached_mean"], k["reached_histogram"])


def stage_report(ctx: RunContext) -> None:
    """results.md (the paper-style table of this run) and plots of predicted against labelled keyposes."""
    from bikc.files import atomic_write_text
    from bikc.results import TABLE_NOTE, markdown_table, read_results

    cfg = ctx.cfg
    results = read_results(ctx.run_dir)
    if results is None:
        raise BikcError(f"{ctx.run_dir}/results.json is missing: run the evaluate stage first")
    stamps = read_stamps(ctx.run_dir)
    wall = sum(v.get("seconds", 0.0) for k, v in stamps.items() if k != "report") / 60.0
    title = f"# {cfg.method} on {cfg.task.name}\n\nRun: `{ctx.run_dir}`; trajectory generator at step {results.get('checkpoint_step')}.\n\n"
    text = title + markdown_table([{"method": cfg.method, "results": results, "wall_minutes": wall}]) + "\n" + TABLE_NOTE
    if results.get("keyposes"):
        k = results["keyposes"]
        text += (f"\nKeyposes per episode: {k['predicted_mean']:.2f} predicted, {k['reached_mean']:.2f} reached; "
                 f"episodes by the number of keyposes reached: {k['reached_histogram']}.\n")
    label = ctx.run_dir / "label.json"
    if label.is_file():
        import json

        lab = json.loads(label.read_text())
        if "keyposes_min" in lab:
            text += (f"\nLabelled keyposes per demonstration: min {lab['keyposes_min']} / mean {lab['keyposes_mean']:.1f} / "
                     f"max {lab['keyposes_max']}; {100 * lab['coordination_fraction']:.1f}% of steps in coordination.\n")
    if cfg.trajectory.keypose != "none":
        from bikc.results_plots import plot_predicted_keyposes

        png = plot_predicted_keyposes(ctx.run_dir, ctx.dataset or dataset_dir(cfg), labels_name(cfg), cfg.train.val_episodes,
                                      section(cfg, "evaluate"))
        text += f"\nPredicted against labelled keyposes on a held-out demonstration: `{png.relative_to(ctx.run_dir)}`\n"
    atomic_write_text(ctx.run_dir / "results.md", text)
    log.info("report: %s", ctx.run_dir / "results.md")
    print(markdown_table([{"method": cfg.method, "results": results, "wall_minutes": wall}]), end="")


@dataclass(frozen=True)
class Stage:
    """One stage of the pipeline, declared once: its function, the config sections its output depends
    on (its own and everything upstream; none: it checks its outputs itself, as record and label do in
    the dataset folder), the settings inside those sections that change how it runs but not what it
    makes, the stages whose outputs it reads (when one of them ran, it runs again too), and what it
    writes in the run folder (moved aside, never deleted, when its inputs change)."""

    name: str
    run: StageFn
    inputs: tuple[str, ...] = ()
    ignore: tuple[str, ...] = ()  # dotted keys left out of its key
    depends: tuple[str, ...] = ()
    outputs: tuple[str, ...] = ()


_HOW_TRAINING_RUNS = ("train.num_workers", "train.devices", "train.accelerator", "train.val_every_steps", "train.threads",
                      "train.channels_last", "train.compile", "train.snapshot_every_steps")
_UPSTREAM = ("seed", "task", "data", "keyposes")
STAGES: dict[str, Stage] = {s.name: s for s in (
    Stage("record", stage_record),
    Stage("label", stage_label),
    # sample_average (the mean of K draws), DDIM's timestep_spacing and the chunk execution are deployment
    # settings: no retraining;
    # trajectory.members neither: a larger ensemble trains only the members it lacks (_missing_members)
    Stage("fit_keypose", stage_fit_keypose, inputs=(*_UPSTREAM, "keypose_predictor", "train"),
          ignore=(*_HOW_TRAINING_RUNS, "keypose_predictor.head.sample_average", "keypose_predictor.head.timestep_spacing"),
          outputs=("keypose_predictor",)),
    Stage("fit_trajectory", stage_fit_trajectory, inputs=(*_UPSTREAM, "trajectory", "train"),
          ignore=(*_HOW_TRAINING_RUNS, "trajectory.n_action_steps", "trajectory.head.sample_average", "trajectory.head.timestep_spacing",
                  "trajectory.members"),
          outputs=("trajectory",)),
    Stage("evaluate", stage_evaluate, inputs=(*_UPSTREAM, "keypose_predictor", "trajectory", "train", "evaluate"),
          ignore=(*_HOW_TRAINING_RUNS, "evaluate.workers"), depends=("fit_keypose", "fit_trajectory"), outputs=("eval", "results.json")),
    Stage("report", stage_report, inputs=(*_UPSTREAM, "keypose_predictor", "trajectory", "train", "evaluate"),
          ignore=(*_HOW_TRAINING_RUNS, "evaluate.workers"), depends=("evaluate",), outputs=("results.md", "report")),
)}
if tuple(STAGES) != STAGE_ORDER:  # pragma: no cover - the config's stage names are these
    raise RuntimeError(f"bikc.pipeline.STAGES {tuple(STAGES)} and bikc.config.STAGE_ORDER {STAGE_ORDER} disagree")


# -- skipping and invalidation -------------------------------------------------------------------
_LATER_KEYS = (("trajectory", "switch_joints", "all"), ("evaluate", "reach_joints", "all"), ("keyposes", "bimanual_merge", DEFAULT_BIMANUAL_MERGE), ("keyposes", "values", DEFAULT_KEYPOSE_VALUES),
               *(("task", k, v) for k, v in LATER_TASK_KEYS.items()), ("train", "precision", "32"),
               ("keypose_predictor", "network.smooth_basis", 0), ("trajectory", "network.smooth_basis", 0),
               ("trajectory", "clock_steps", 0), ("trajectory", "members", 1), ("keypose_predictor", "head.sample_average", 1), ("trajectory", "head.sample_average", 1),
               ("keypose_predictor", "head.timestep_spacing", "leading"), ("trajectory", "head.timestep_spacing", "leading"))


def stage_key(cfg: DictConfig, stage: str) -> str | None:
    """A hash of the config sections ``stage`` depends on (None: the stage checks its outputs itself)."""
    import hashlib
    import json

    decl = STAGES[stage]
    if not decl.inputs:
        return None
    parts = {k: to_container(cfg[k]) if hasattr(cfg[k], "keys") else cfg[k] for k in decl.inputs}
    for dotted in decl.ignore:  # nested keys too (trajectory.head.sample_average)
        head, *path, key = dotted.split(".")
        node = parts.get(head)
        for name in path:
            node = node.get(name) if isinstance(node, dict) else None
        if isinstance(node, dict):
            node.pop(key, None)
    if isinstance(parts.get("task"), dict):  # the dataset folder below names the expert's revision (or data.path the data)
        parts["task"].pop("expert_revision", None)
    if stage == "fit_trajectory" and cfg.trajectory.keypose == "none":
        parts.pop("keyposes")  # a flat policy trains without keypose labels
    if isinstance(parts.get("trajectory"), dict) and parts["trajectory"].get("switch_eps") is None:
        parts["trajectory"].pop("switch_eps", None)  # the default keeps the keys of runs made before it
        parts["trajectory"].pop("switch_pad", None)
    for head, dotted, default in _LATER_KEYS:  # settings added later: at their default, the keys of older runs stay
        *path, key = dotted.split(".")
        node = parts.get(head)
        for name in path:  # a nested setting (network.smooth_basis)
            node = node.get(name) if isinstance(node, dict) else None
        if isinstance(node, dict) and node.get(key, default) == default:
            node.pop(key, None)
    parts["data"] = str(dataset_dir(cfg))
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()[:16]


def read_stamps(run_dir: Path) -> dict[str, dict]:
    import json

    path = run_dir / "stages.json"
    if not path.is_file():
        return {}
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError:
        return {}


def _write_stamps(run_dir: Path, stamps: dict[str, dict]) -> None:
    import json

    from bikc.files import atomic_write_text

    atomic_write_text(run_dir / "stages.json", json.dumps(stamps, indent=2) + "\n")


def _unreadable_output(cfg: DictConfig, run_dir: Path, stage: str) -> Path | None:
    """A fit stage's final checkpoint (each member's, for the generator) that exists but does not load (else None)."""
    from bikc.policy.load import readable

    if stage == "fit_keypose":
        lasts = [run_dir / "keypose_predictor" / "checkpoints" / "last.ckpt"]
    elif stage == "fit_trajectory":  # every member of an ensemble (trajectory.members > 1)
        lasts = [member_dir(run_dir, i) / "checkpoints" / "last.ckpt" for i in range(section(cfg, "trajectory").members)]
    else:
        return None
    return next((last for last in lasts if last.is_file() and not readable(last)), None)


def _missing_members(cfg: DictConfig, run_dir: Path, stage: str) -> list[int]:
    """The generator members a finished fit_trajectory lacks: the ensemble was made larger since (members 1..K-1)."""
    if stage != "fit_trajectory":
        return []
    max_steps = level_max_steps(cfg, "trajectory")
    return [i for i in range(1, section(cfg, "trajectory").members) if not _finished(member_dir(run_dir, i), max_steps)]


def _move_aside(run_dir: Path, stage: str) -> list[str]:
    """Rename a stage's outputs to <name>.replaced-<time> (nothing is deleted)."""
    moved = []
    tag = time.strftime("%Y%m%d-%H%M%S")
    for name in STAGES[stage].outputs:
        path = run_dir / name
        if path.exists():
            path.rename(run_dir / f"{name}.replaced-{tag}")
            moved.append(name)
    return moved


def run_stages(cfg: DictConfig, force: set[str] | None = None) -> Path:
    """Create (or reopen) the run folder, save the resolved config, run each stage of ``cfg.stages``.

    In a reopened run folder (``run.name=<existing>``) a fit, evaluate or report stage that finished with
    the same inputs is skipped (``--force STAGE`` redoes it); one whose inputs changed is redone after
    its old outputs are moved aside; an interrupted fit resumes from its last checkpoint.
    """
    force = set(force or ())
    check_stages(cfg, force)
    run_dir = make_run_dir(cfg)
    save_config(cfg, run_dir)
    log.info("run folder: %s (resolved config saved as config.yaml)", run_dir)
    ctx = RunContext(cfg=cfg, run_dir=run_dir, force=frozenset(force))
    stamps = read_stamps(run_dir)
    ran: set[str] = set()
    for stage in cfg.stages:
        key = stage_key(cfg, stage)
        old = stamps.get(stage)
        upstream = [d for d in STAGES[stage].depends if d in ran]
        if key is not None and old is not None:
            finished = "finished" in old
            if old.get("key") == key and stage not in force and not upstream:
                broken = _unreadable_output(cfg, run_dir, stage) if finished else None
                missing = _missing_members(cfg, run_dir, stage) if finished and broken is None else []
                if finished and broken is None and not missing:
                    log.info("stage %s: done with this config (%s); skipping (--force %s to redo)", stage, old["finished"], stage)
                    continue
                if broken is not None:
                    log.warning("stage %s: finished before, but %s is unreadable (truncated?); running it again", stage, broken)
                if missing:
                    log.info("stage %s: finished before with fewer members; training member(s) %s", stage, ", ".join(map(str, missing)))
                log.info("stage %s: resuming an interrupted run with the same config", stage)
            else:
                reason = "forced" if stage in force else f"{', '.join(upstream)} was redone" if upstream else "its config changed"
                moved = _move_aside(run_dir, stage)
                kept = f"; the old outputs are kept as {', '.join(m + '.replaced-*' for m in moved)}" if moved else ""
                log.info("stage %s: redoing it (%s)%s", stage, reason, kept)
        log.info("stage %s", stage)
        tic = time.time()
        if key is not None:
            stamps[stage] = {"key": key, "started": time.strftime("%Y-%m-%d %H:%M:%S")}
            _write_stamps(run_dir, stamps)
        STAGES[stage].run(ctx)
        ran.add(stage)
        if key is not None:
            stamps[stage].update({"finished": time.strftime("%Y-%m-%d %H:%M:%S"), "seconds": round(time.time() - tic, 1)})
            _write_stamps(run_dir, stamps)
    return run_dir
