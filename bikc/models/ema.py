"""An exponential moving average of the weights, for evaluation (a callback, not loop code).

Separate from the consistency head's teacher (which is the stop-gradient of the online network,
mu = 0). The decay warms up as Diffusion Policy's does: decay = 1 - (1 + step / inv_gamma)^-power,
clipped to [min_decay, max_decay] (power 0.75: the "EMA decay rate" of the paper's table for DP).
Validation runs with the EMA weights; checkpoints carry them (``ema_state_dict``) and the callback
state, so a resumed run continues the same average.
"""

from __future__ import annotations

import copy
from typing import Any

import lightning as L
import torch


class EMA(L.Callback):
    def __init__(self, power: float = 0.75, inv_gamma: float = 1.0, min_decay: float = 0.0, max_decay: float = 0.9999) -> None:
        super().__init__()
        self.power, self.inv_gamma, self.min_decay, self.max_decay = power, inv_gamma, min_decay, max_decay
        self.shadow: dict[str, torch.Tensor] | None = None
        self.updates = 0
        self._backup: dict[str, torch.Tensor] | None = None

    def decay(self) -> float:
        value = 1.0 - (1.0 + self.updates / self.inv_gamma) ** -self.power
        return float(min(self.max_decay, max(self.min_decay, value)))

    def _init(self, module: L.LightningModule) -> None:
        if self.shadow is None:
            self.shadow = {k: v.detach().clone() for k, v in module.state_dict().items()}
        else:  # restored from a checkpoint: move to the module's device
            self.shadow = {k: v.to(module.device) for k, v in self.shadow.items()}

    def on_fit_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._init(pl_module)

    @torch.no_grad()
    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        assert self.shadow is not None
        d = self.decay()
        for k, v in pl_module.state_dict().items():
            s = self.shadow[k]
            if v.dtype.is_floating_point:
                s.mul_(d).add_(v.detach(), alpha=1.0 - d)
            else:
                s.copy_(v)
        self.updates += 1

    def _swap_in(self, module: L.LightningModule) -> None:
        if self.shadow is None or self._backup is not None:
            return
        self._backup = copy.deepcopy(module.state_dict())
        module.load_state_dict(self.shadow)

    def _swap_out(self, module: L.LightningModule) -> None:
        if self._backup is not None:
            module.load_state_dict(self._backup)
            self._backup = None

    def on_validation_start(self, trainer, pl_module) -> None:
        self._swap_in(pl_module)

    def on_validation_end(self, trainer, pl_module) -> None:
        self._swap_out(pl_module)

    def on_save_checkpoint(self, trainer, pl_module, checkpoint: dict[str, Any]) -> None:
        if self.shadow is not None:
            checkpoint["ema_state_dict"] = {k: v.detach().cpu() for k, v in self.shadow.items()}

    def state_dict(self) -> dict[str, Any]:
        return {"updates": self.updates, "shadow": None if self.shadow is None else {k: v.cpu() for k, v in self.shadow.items()}}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.updates = int(state.get("updates", 0))
        self.shadow = state.get("shadow")
