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


StageFn = Callable[[RunContext], None]

# Stage name -> implementation. A stage that is listed in STAGE_ORDER but has no implementation yet
# fails loudly (never a silent success); each lands with the issue that builds it.
STAGES: dict[str, StageFn] = {}
PLANNED = {
    "record": "scripted demonstrations into shards (issue 3)",
    "label": "bimanual keyposes with coordination modes (issue 4)",
    "fit_keypose": "keypose predictor training (issue 5)",
    "fit_trajectory": "trajectory generator training (issue 5)",
    "evaluate": "closed-loop evaluation (issue 6)",
    "report": "results table and plots (issue 6)",
}


def make_run_dir(cfg: DictConfig) -> Path:
    name = cfg.run.name or time.strftime("%Y%m%d-%H%M%S")
    run_dir = Path(cfg.run.root) / cfg.method / name
    run_dir.mkdir(parents=True, exist_ok=True)
    return run_dir


def check_stages(cfg: DictConfig, force: set[str]) -> None:
    unknown = sorted(set(force) - set(STAGE_ORDER))
    if unknown:
        raise ConfigError(f"--force names unknown stage(s) {unknown}; stages are {list(STAGE_ORDER)}")
    missing = sorted(set(force) - set(cfg.stages))
    if missing:
        raise ConfigError(f"--force names stage(s) {missing} that this config does not run (stages: {list(cfg.stages)})")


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
