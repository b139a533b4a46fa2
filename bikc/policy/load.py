"""Rebuild trained modules from their checkpoints and assemble the policy a config describes."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import torch

from bikc.config import EvaluateSection
from bikc.errors import BikcError

log = logging.getLogger("bikc")


def pick_device(name: str = "auto") -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def checkpoint_plugins(path: str | Path) -> list[str]:
    """The plugin modules a checkpoint's components came from (load them before ``load_module``)."""
    ckpt = read_checkpoint(path)
    return list(ckpt.get("hyper_parameters", {}).get("plugins") or [])


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """A checkpoint's contents, loaded with ``weights_only=True``: torch's restricted unpickler accepts
    tensors and plain containers only (all a bikc checkpoint holds), so a crafted file cannot run code."""
    path = Path(path)
    if not path.is_file():
        raise BikcError(f"checkpoint not found: {path}")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # truncated, foreign, or holding objects other than tensors and containers
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise BikcError(f"cannot read checkpoint {path} (it is truncated, not a checkpoint, or holds objects a "
                        f"weights-only load refuses): {first[:300]}") from None
    if not isinstance(ckpt, dict):
        raise BikcError(f"{path} is not a bikc checkpoint (it holds a {type(ckpt).__name__}, not a dict)")
    return ckpt



def readable(path: Path) -> bool:
    """Whether a checkpoint file loads (weights only)."""
    try:
        read_checkpoint(path)
    except BikcError:
        return False
    return True


def find_checkpoint(level_dir: Path, which: str) -> Path:
    """``last.ckpt`` or the best checkpoint of a fit stage (the one its fit.json names, else the
    ``best-step=N.ckpt`` in its checkpoints folder). An unreadable ``last.ckpt`` (a crash while it was
    written) gives way to a readable best checkpoint, with a warning."""
    import json

    ckpts = level_dir / "checkpoints"
    fit = level_dir / "fit.json"
    best = None
    if fit.is_file():
        try:
            named = json.loads(fit.read_text()).get("best")
        except json.JSONDecodeError:
            named = None
        if named:
            best = Path(named) if Path(named).is_file() else ckpts / Path(named).name  # also after the run folder moved
    if best is None or not best.is_file():
        found = sorted(ckpts.glob("best-*.ckpt"), key=lambda p: p.stat().st_mtime) if ckpts.is_dir() else []
        best = found[-1] if found else None
    last = ckpts / "last.ckpt"
    if which == "best":
        if best is None:
            raise BikcError(f"no best checkpoint in {ckpts} (evaluate.checkpoint=best): use evaluate.checkpoint=last")
        return best
    if not last.is_file():
        raise BikcError(f"no checkpoint at {last}: run the fit stages first (stages=[..., fit_trajectory, evaluate])")
    if not readable(last):
        if best is not None and readable(best):
            log.warning("%s is unreadable (truncated?); using %s instead", last, best)
            return best
        raise BikcError(f"{last} is unreadable (truncated?) and there is no readable best checkpoint beside it: "
                        f"retrain this level (tools/fit.py --force {'fit_keypose' if level_dir.name == 'keypose_predictor' else 'fit_trajectory'})")
    return last


def load_module(path: str | Path, ema: bool = True, device: str | torch.device = "cpu") -> torch.nn.Module:
    """A KeyposePredictor or TrajectoryGenerator from a Lightning checkpoint, with its EMA weights when
    the checkpoint has them (what validation used), in eval mode."""
    from bikc.errors import ConfigError, RegistryError
    from bikc.models.levels import LEVELS, checkpoint_level

    ckpt = read_checkpoint(path)
    hp = ckpt.get("hyper_parameters")
    if not hp or "model" not in hp or "state_dict" not in ckpt:
        raise BikcError(f"{path} is not a bikc checkpoint (no saved model hyper-parameters)")
    level = checkpoint_level(ckpt)
    if level not in LEVELS:
        raise BikcError(f"{path} records the model level '{level}', which this bikc does not know (known: {', '.join(LEVELS)})")
    cls = LEVELS[level]

    try:
        module = cls(**{k: hp[k] for k in ("model", "obs_spec", "stats", "train", "plugins") if k in hp})
    except ConfigError as err:  # its saved settings no longer validate
        raise BikcError(f"{path}: the settings saved in this checkpoint do not validate: {err}") from None
    except RegistryError as err:
        plugins = {k: m for k, m in (hp.get("components") or {}).items() if not m.startswith("bikc.")}
        listed = list(hp.get("plugins") or [])
        hint = ""
        if plugins:
            hint = "; this checkpoint's " + ", ".join(f"{k} came from plugin module {m}" for k, m in plugins.items())
            hint += (" (bikc_plugins.<name> is a file <name>.py in a plugin folder: put it in plugins/ or list its folder"
                     " under plugin_dirs)") if any(m.startswith("bikc_plugins.") for m in plugins.values()) else ""
        if listed:
            hint += f"; it was trained with the plugin modules {listed}"
        raise BikcError(f"{path}: {err}{hint}") from None
    state = ckpt.get("ema_state_dict") if ema and ckpt.get("ema_state_dict") else ckpt["state_dict"]
    bad = [k for k, v in state.items() if torch.is_tensor(v) and v.is_floating_point() and not torch.isfinite(v).all()]
    if bad:
        raise BikcError(f"{path} holds non-finite weights (NaN or inf in {len(bad)} tensors, e.g. {bad[0]}): training "
                        f"diverged; refusing to evaluate it (retrain, e.g. with a lower train.lr)")
    module.load_state_dict(state)
    module.checkpoint_step = int(ckpt.get("global_step", 0))
    return module.to(device).eval()


def trajectory_paths(trajectory_ckpt: str | Path | list[str | Path]) -> list[Path]:
    """One trajectory checkpoint or several (an ensemble), as a list."""
    return [Path(trajectory_ckpt)] if isinstance(trajectory_ckpt, (str, Path)) else [Path(p) for p in trajectory_ckpt]


def load_generator(trajectory_ckpt: str | Path | list[str | Path], ema: bool = True) -> torch.nn.Module:
    """A trajectory generator, or with several checkpoints their ensemble (the mean of their chunks,
    beyond the paper: :mod:`bikc.policy.ensemble`)."""
    paths = trajectory_paths(trajectory_ckpt)
    if len(paths) == 1:
        return load_module(paths[0], ema=ema)
    from bikc.policy.ensemble import GeneratorEnsemble

    try:
        return GeneratorEnsemble([load_module(p, ema=ema) for p in paths], names=[str(p) for p in paths])
    except ValueError as err:
        raise BikcError(f"these trajectory generators cannot be deployed as one ensemble: {err}") from None


def build_policy(evaluate: EvaluateSection, trajectory_ckpt: str | Path | list[str | Path], keypose_ckpt: str | Path | None,
                 n_action_steps: int, seed: int = 0):
    """The deployed policy: hierarchical (Algorithm 1) when there is a keypose predictor, else a flat
    policy executing chunks or ACT's temporal ensemble (``evaluate.execution``). Several trajectory
    checkpoints deploy as one ensemble."""
    from bikc.policy.flat import ChunkPolicy, TemporalEnsemblePolicy
    from bikc.policy.hierarchical import HierarchicalPolicy

    ev = evaluate
    device = pick_device(ev.device)
    generator = load_generator(trajectory_ckpt, ema=ev.ema)
    if generator.use_keypose:
        if keypose_ckpt is None:
            named = ", ".join(map(str, trajectory_paths(trajectory_ckpt)))
            raise BikcError(f"{named} is keypose-conditioned: give the keypose predictor's checkpoint too")
        predictor = load_module(keypose_ckpt, ema=ev.ema)
        return HierarchicalPolicy(predictor, generator, n_action_steps=n_action_steps, eps=ev.eps, mode_threshold=ev.mode_threshold,
                                  reach_on=ev.reach_on, coordination_norm=ev.coordination_norm, repredict=ev.repredict,
                                  reach_joints=ev.reach_joints, execution=ev.execution, ensemble_m=ev.ensemble_m,
                                  chunk_smoothing=ev.chunk_smoothing, seed=seed, device=device)
    if ev.execution == "temporal_ensemble":
        return TemporalEnsemblePolicy(generator, m=ev.ensemble_m, seed=seed, device=device, chunk_smoothing=ev.chunk_smoothing)
    return ChunkPolicy(generator, n_action_steps=n_action_steps, seed=seed, device=device, chunk_smoothing=ev.chunk_smoothing)
