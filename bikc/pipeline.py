"""The stages ``tools/fit.py`` runs, in pipeline order, and the run folder they share."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from omegaconf import DictConfig

from bikc.config import STAGE_ORDER, save_config
from bikc.errors import ConfigError, NotImplementedStageError
from bikc.registry import to_container

log = logging.getLogger("bikc")


@dataclass
class RunContext:
    cfg: DictConfig
    run_dir: Path
    force: frozenset[str] = frozenset()
    dataset: Path | None = None  # set by the record stage


StageFn = Callable[[RunContext], None]

# Stage name -> implementation. A stage that is listed in STAGE_ORDER but has no implementation yet
# fails loudly (never a silent success); each lands with the issue that builds it.
PLANNED = {
    "evaluate": "closed-loop evaluation (issue 6)",
    "report": "results table and plots (issue 6)",
}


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
    cams = "-".join(cfg.task.cameras) or "state"
    h, w = cfg.task.resolution
    return Path(cfg.data.root) / f"{cfg.task.name}_{cams}_{h}x{w}_{cfg.task.render_quality}"


def stage_record(ctx: RunContext) -> None:
    """Record scripted demonstrations (or check the given dataset); resumes and skips when complete."""
    import json

    from bikc.config import atomic_write_text
    from bikc.data.record import RecordSpec, record_dataset
    from bikc.data.shards import verify_dataset

    cfg = ctx.cfg
    out = dataset_dir(cfg)
    if cfg.data.path:
        manifest = verify_dataset(out)
        log.info("record: using the dataset at %s (%d episodes)", out, manifest["episodes"])
    else:
        from tqdm import tqdm

        task = to_container(cfg.task)
        spec = RecordSpec(
            task=task,
            episodes=cfg.data.episodes,
            episodes_per_shard=cfg.data.episodes_per_shard,
            noise=cfg.data.noise,
            jpeg_quality=cfg.data.jpeg_quality,
            workers=cfg.data.workers,
        )
        with tqdm(total=spec.episodes, desc=f"record {cfg.task.name}", unit="ep") as bar:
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
    import dataclasses
    import json

    from tqdm import tqdm

    from bikc.config import atomic_write_text
    from bikc.data.shards import read_manifest
    from bikc.keyposes.label import label_dataset, read_sidecar, sidecar_path, validate_section

    cfg = ctx.cfg
    folder = ctx.dataset or dataset_dir(cfg)
    section = validate_section(to_container(cfg.keyposes))
    path = sidecar_path(folder, section.sidecar_name())
    manifest = read_manifest(folder)
    wanted = {"settings": dataclasses.asdict(section), "shards": [r["sha256"] for r in manifest.get("shards", [])]}
    old = read_sidecar(folder, section.sidecar_name()) if path.is_file() and "label" not in ctx.force else {}
    if old and {"settings": old.get("settings"), "shards": old.get("dataset", {}).get("shards")} == wanted:
        log.info("label: %s is up to date; skipping (--force label to redo)", path)
        summary = old["summary"]
    else:
        with tqdm(total=manifest["episodes"], desc="label keyposes", unit="ep") as bar:
            path, summary = label_dataset(folder, section, advance=bar.update)
        log.info(
            "label: keyposes per episode min %d / mean %.1f / max %d; %.1f%% of steps in coordination -> %s",
            summary["keyposes_min"], summary["keyposes_mean"], summary["keyposes_max"],
            100 * summary["coordination_fraction"], path,
        )
    atomic_write_text(ctx.run_dir / "label.json", json.dumps({"labels": str(path), **summary}, indent=2) + "\n")


def _fit(ctx: RunContext, level: str) -> None:
    """Train one level (``keypose_predictor`` or ``trajectory``); resume from its last checkpoint."""
    import json

    import lightning as L

    from bikc.config import atomic_write_text
    from bikc.data.datamodule import BikcDataModule, DataSpec
    from bikc.keyposes.label import validate_section
    from bikc.models.keypose_predictor import KeyposePredictor
    from bikc.models.training import make_trainer
    from bikc.models.trajectory_generator import TrajectoryGenerator

    cfg = ctx.cfg
    section = to_container(cfg[level])
    train = to_container(cfg.train)
    folder = ctx.dataset or dataset_dir(cfg)
    labels = validate_section(to_container(cfg.keyposes)).sidecar_name() if cfg.keyposes is not None else None
    keyposes = level == "keypose_predictor" or section.get("keypose", "next") != "none"
    cameras = list(cfg.task.cameras) if section["encoder"]["name"] != "state" else None
    spec = DataSpec(
        folder=str(folder), mode="keypose" if level == "keypose_predictor" else "trajectory",
        labels=labels if keyposes else None, cameras=cameras, obs_horizon=section.get("obs_horizon", 2),
        horizon=section.get("horizon", 16), use_object_state=section.get("use_object_state", False),
        val_episodes=train["val_episodes"], batch_size=train["batch_size"], num_workers=train["num_workers"],
        shuffle_buffer=train["shuffle_buffer"], seed=cfg.seed,
    )
    L.seed_everything(cfg.seed, workers=True)
    dm = BikcDataModule(spec)
    dm.setup()
    obs_spec = {"state_dim": dm.meta["state_dim"], "obs_horizon": spec.obs_horizon, "cameras": cameras or [],
                "image_shape": tuple(dm.meta["image_shape"])}
    settings = {k: train[k] for k in ("lr", "weight_decay", "warmup_steps", "max_steps", "grad_clip")}
    cls, monitor = (KeyposePredictor, "val/keypose_l2") if level == "keypose_predictor" else (TrajectoryGenerator, "val/action_mse")
    model = cls(section, obs_spec, dm.stats, settings, plugins=list(cfg.plugins))
    out = ctx.run_dir / level
    last = out / "checkpoints" / "last.ckpt"
    trainer = make_trainer(out, max_steps=train["max_steps"], monitor=monitor, devices=train["devices"],
                           accelerator=train["accelerator"], grad_clip=train["grad_clip"],
                           val_every_steps=train["val_every_steps"], ema=train["ema"])
    trainer.fit(model, datamodule=dm, ckpt_path=str(last) if last.is_file() and level not in ctx.force else None)
    metrics = {k: float(v) for k, v in trainer.callback_metrics.items()}
    atomic_write_text(out / "fit.json", json.dumps({"steps": trainer.global_step, "metrics": metrics,
                                                     "best": trainer.checkpoint_callback.best_model_path}, indent=2) + "\n")
    log.info("%s: %d steps; %s", level, trainer.global_step, {k: round(v, 4) for k, v in metrics.items() if k.startswith("val/")})


def stage_fit_keypose(ctx: RunContext) -> None:
    _fit(ctx, "keypose_predictor")


def stage_fit_trajectory(ctx: RunContext) -> None:
    _fit(ctx, "trajectory")


STAGES: dict[str, StageFn] = {
    "record": stage_record,
    "label": stage_label,
    "fit_keypose": stage_fit_keypose,
    "fit_trajectory": stage_fit_trajectory,
}


def run_stages(cfg: DictConfig, force: set[str] | None = None) -> Path:
    """Create the run folder, save the resolved config, run each stage of ``cfg.stages`` in order."""
    force = set(force or ())
    check_stages(cfg, force)
    run_dir = make_run_dir(cfg)
    save_config(cfg, run_dir)
    log.info("run folder: %s (resolved config saved as config.yaml)", run_dir)
    ctx = RunContext(cfg=cfg, run_dir=run_dir, force=frozenset(force))
    for stage in cfg.stages:
        fn = STAGES.get(stage)
        if fn is None:
            raise NotImplementedStageError(
                f"not implemented yet: {stage} ({PLANNED.get(stage, 'no issue filed')}). "
                f"Run the stages that exist by listing them: stages=[...]"
            )
        log.info("stage %s", stage)
        fn(ctx)
    return run_dir
