"""Glue shared by the two LightningModules: training settings, optimizer and schedule, model building."""

from __future__ import annotations

import math
from typing import Any, TypeVar

import torch

from bikc.config import TrainSection
from bikc.models.encoders.base import ObsSpec
from bikc.registry import ENCODERS, HEADS, NETWORKS, validate_dataclass
from bikc.robot import JOINTS  # noqa: F401  - re-exported

T = TypeVar("T")


def train_settings(train: dict[str, Any] | None) -> TrainSection:
    """The ``train`` section a module was built with (its hyper-parameters), validated again; its
    ``max_steps`` is the level's own step count."""
    return validate_dataclass(TrainSection, dict(train or {}), "train", "the train section of a checkpoint")


def model_section(cls: type[T], model: dict[str, Any], where: str) -> T:
    """A level's config section (its hyper-parameters), validated again."""
    return validate_dataclass(cls, dict(model), where, f"the {where} section")


def noisy_state(batch: dict[str, Any], std: float) -> dict[str, Any]:
    """A training batch whose state (B, H_o, S) is displaced by one Gaussian offset per sample (the same
    at every history step, so the motion between them is kept), in the normalizer's [-1, 1] units. The
    offset is applied in :func:`encode_observation`. The targets stay: from a displaced state the demonstrated
    absolute joint targets lead back to the demonstration, which is the correction a closed-loop policy
    needs after its own small errors."""
    if std <= 0:
        return batch
    state = batch["state"]
    offset = torch.randn(state.shape[0], 1, state.shape[2], device=state.device) * std
    return {**batch, "state_offset": offset}


def cosine_with_warmup(optimizer: torch.optim.Optimizer, warmup: int, total: int) -> torch.optim.lr_scheduler.LambdaLR:
    """Linear warm-up over ``warmup`` steps, then cosine from the base rate to 0 at ``total``."""

    def factor(step: int) -> float:
        if step < warmup:
            return (step + 1) / max(1, warmup)
        progress = min(1.0, (step - warmup) / max(1, total - warmup))
        return 0.5 * (1.0 + math.cos(math.pi * progress))

    return torch.optim.lr_scheduler.LambdaLR(optimizer, factor)


def build_encoder(node: dict[str, Any], spec: dict[str, Any]):
    return ENCODERS.build(node, where="encoder", spec=ObsSpec(**spec))


def build_head(head_node: dict[str, Any], net_node: dict[str, Any], sample_shape: tuple[int, int], cond_dim: int,
               keypose_dim: int, total_steps: int):
    """Network and head from their nodes; the head says what input shape its network takes."""
    entry, head_cfg = HEADS.validate(head_node, where="head")
    in_shape = entry.cls.network_input_shape(head_cfg, sample_shape)
    net = NETWORKS.build(net_node, where="network", sample_shape=sample_shape, cond_dim=cond_dim,
                         keypose_dim=keypose_dim, in_shape=in_shape)
    return entry.cls(head_cfg, net=net, sample_shape=sample_shape, cond_dim=cond_dim, total_steps=total_steps)


def component_modules(section: dict[str, Any]) -> dict[str, str]:
    """The module that registered each component a model section names (a plugin's module, for a
    checkpoint to say which plugin it needs when that plugin is missing)."""
    out = {}
    for kind, reg in (("encoder", ENCODERS), ("network", NETWORKS), ("head", HEADS)):
        node = section.get(kind) or {}
        name = node.get("name") if isinstance(node, dict) else None
        if name in reg:
            out[f"{kind} '{name}'"] = reg.get(name).module
    return out


def encode_observation(encoder, normalizer, batch: dict[str, Any]) -> torch.Tensor:
    """Encoder features of a raw batch: the state normalized with the model's own statistics (plus a
    training-time ``state_offset`` in normalized units, see :func:`noisy_state`), images as stored."""
    state = normalizer.normalize("state", batch["state"].float())
    if "state_offset" in batch:
        state = state + batch["state_offset"]
    obs = {"state": state}
    if "images" in batch:
        obs["images"] = batch["images"]
    return encoder(obs)


def apply_layout(module: torch.nn.Module, settings: TrainSection) -> None:
    """``train.channels_last`` and ``train.compile`` on a LightningModule's encoder and head network, in place
    (``nn.Module.compile`` keeps the parameter names, so checkpoints load either way)."""
    if settings.channels_last:
        module.encoder.to(memory_format=torch.channels_last)
        module.encoder.channels_last = True
    if settings.compile:
        module.encoder.compile()
        module.head.net.compile()


def adamw_with_cosine(params, settings: TrainSection) -> dict[str, Any]:
    """``configure_optimizers`` of both LightningModules: AdamW, warm-up then cosine to 0, stepped per step."""
    opt = torch.optim.AdamW(params, lr=settings.lr, weight_decay=settings.weight_decay)
    sched = cosine_with_warmup(opt, settings.warmup_steps, settings.max_steps)
    return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "step"}}
