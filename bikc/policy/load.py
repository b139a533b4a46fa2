"""Rebuild trained modules from their checkpoints and assemble the policy a config describes."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from bikc.errors import BikcError


def pick_device(name: str = "auto") -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def checkpoint_plugins(path: str | Path) -> list[str]:
    """The plugin modules a checkpoint's components came from (load them before ``load_module``)."""
    ckpt = _read(path)
    return list(ckpt.get("hyper_parameters", {}).get("plugins") or [])


def _read(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    if not path.is_file():
        raise BikcError(f"checkpoint not found: {path}")
    try:
        return torch.load(path, map_location="cpu", weights_only=False)
    except Exception as err:  # a truncated or foreign file: say which one
        raise BikcError(f"cannot read checkpoint {path}: {err}") from None


def load_module(path: str | Path, ema: bool = True, device: str | torch.device = "cpu") -> torch.nn.Module:
    """A KeyposePredictor or TrajectoryGenerator from a Lightning checkpoint, with its EMA weights when
    the checkpoint has them (what validation used), in eval mode."""
    from bikc.models.keypose_predictor import KeyposePredictor
    from bikc.models.trajectory_generator import TrajectoryGenerator

    ckpt = _read(path)
    hp = ckpt.get("hyper_parameters")
    if not hp or "model" not in hp:
        raise BikcError(f"{path} is not a bikc checkpoint (no saved model hyper-parameters)")
    names = {"keypose_predictor": KeyposePredictor, "trajectory": TrajectoryGenerator}
    kind = "keypose_predictor" if any(k.startswith("mode_head.") for k in ckpt["state_dict"]) else "trajectory"
    cls = names[kind]
    module = cls(**{k: hp[k] for k in ("model", "obs_spec", "stats", "train", "plugins") if k in hp})
    state = ckpt.get("ema_state_dict") if ema and ckpt.get("ema_state_dict") else ckpt["state_dict"]
    module.load_state_dict(state)
    module.checkpoint_step = int(ckpt.get("global_step", 0))
    return module.to(device).eval()


def build_policy(evaluate: dict[str, Any], trajectory_ckpt: str | Path, keypose_ckpt: str | Path | None, n_action_steps: int,
                 seed: int = 0):
    """The deployed policy: hierarchical (Algorithm 1) when there is a keypose predictor, else a flat
    policy executing chunks or ACT's temporal ensemble (``evaluate.execution``)."""
    from bikc.policy.flat import ChunkPolicy, TemporalEnsemblePolicy
    from bikc.policy.hierarchical import HierarchicalPolicy

    device = pick_device(evaluate.get("device", "auto"))
    generator = load_module(trajectory_ckpt, ema=evaluate.get("ema", True))
    if generator.use_keypose:
        if keypose_ckpt is None:
            raise BikcError(f"{trajectory_ckpt} is keypose-conditioned: give the keypose predictor's checkpoint too")
        predictor = load_module(keypose_ckpt, ema=evaluate.get("ema", True))
        return HierarchicalPolicy(predictor, generator, n_action_steps=n_action_steps, eps=evaluate["eps"],
                                  mode_threshold=evaluate["mode_threshold"], reach_on=evaluate.get("reach_on", "qpos"),
                                  coordination_norm=evaluate.get("coordination_norm", "per_arm"),
                                  repredict=evaluate.get("repredict", "never"), seed=seed, device=device)
    if evaluate.get("execution", "chunk") == "temporal_ensemble":
        return TemporalEnsemblePolicy(generator, m=evaluate.get("ensemble_m", 0.01), seed=seed, device=device)
    return ChunkPolicy(generator, n_action_steps=n_action_steps, seed=seed, device=device)
