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
    "fit_keypose": "keypose predictor training (issue 5)",
    "fit_trajectory": "trajectory generator training (issue 5)",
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

        task = to_plain(cfg.task)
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


def to_plain(node):
    from omegaconf import OmegaConf

    return OmegaConf.to_container(node, resolve=True) if OmegaConf.is_config(node) else node


def stage_label(ctx: RunContext) -> None:
    """Label the dataset with keyposes (a sidecar); skipped when labels with these settings exist."""
    import json

    from bikc.config import atomic_write_text
    from bikc.data.shards import read_manifest
    from bikc.keyposes.label import label_dataset, read_sidecar, sidecar_path, validate_section

    cfg = ctx.cfg
    folder = ctx.dataset or dataset_dir(cfg)
    section = validate_section(to_plain(cfg.keyposes))
    name = section.sidecar_name()
    path = sidecar_path(folder, name)
    manifest = read_manifest(folder)
    shards = [r["sha256"] for r in manifest.get("shards", [])]
    import dataclasses

    if path.is_file() and "label" not in ctx.force:
        old = read_sidecar(folder, name)
        if old.get("settings") == dataclasses.asdict(section) and old.get("dataset", {}).get("shards") == shards:
            log.info("label: %s is up to date; skipping (--force label to redo)", path)
            summary = old["summary"]
        else:
            path = None
    else:
        path = None
    if path is None:
        from tqdm import tqdm

        with tqdm(total=manifest["episodes"], desc="label keyposes", unit="ep") as bar:
            path, summary = label_dataset(folder, section, advance=bar.update)
        log.info(
            "label: keyposes per episode min %d / mean %.1f / max %d; %.1f%% of steps in coordination -> %s",
            summary["keyposes_min"], summary["keyposes_mean"], summary["keyposes_max"],
            100 * summary["coordination_fraction"], path,
        )
    atomic_write_text(ctx.run_dir / "label.json", json.dumps({"labels": str(path), **summary}, indent=2) + "\n")


STAGES: dict[str, StageFn] = {"record": stage_record, "label": stage_label}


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
