"""Several trained trajectory generators deployed as one: each draws its chunk, the policy executes their mean.

Beyond the paper. Generators trained on the same data with different seeds differ in closed loop far more
than their offline errors do; the mean of their chunks averages both their one-step draws' noise and their
training-run differences. Every member must read the same observations (history length, object state,
cameras), produce chunks of the same horizon and agree on keypose conditioning; each member builds its own
condition (so members with and without ``trajectory.clock_steps`` mix). Means of chunks are taken in
action space (unnormalized), where the members agree on units even if their normalization statistics
differ slightly.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from bikc.policy.base import ModelInputs


class _Heads:
    """What the policy and the evaluation ask of ``generator.head``, for every member at once."""

    def __init__(self, members: nn.ModuleList, names: list[str]) -> None:
        self._members, self._names = members, names

    @property
    def nfe(self) -> int:
        return sum(m.head.nfe for m in self._members)

    def configure_sampling(self, **changes: Any) -> None:
        """The same change for every member, or for none: every member's new config is checked first."""
        for m, name in zip(self._members, self._names, strict=True):
            try:
                m.head.sampling_config(**changes)
            except (KeyError, TypeError, ValueError) as err:
                raise type(err)(f"{name}: {err.args[0] if err.args else err}") from None
        for m in self._members:
            m.head.configure_sampling(**changes)


class GeneratorEnsemble(nn.Module):
    def __init__(self, members: list[nn.Module], names: list[str] | None = None) -> None:
        super().__init__()
        if len(members) < 2:
            raise ValueError(f"an ensemble needs at least 2 trajectory generators, got {len(members)}")
        names = list(names) if names is not None else [f"member {i}" for i in range(len(members))]
        first, ins = members[0], ModelInputs.of(members[0])
        for m, name in zip(members[1:], names[1:], strict=True):
            for what, a, b in (("observation inputs (history, object state, cameras)", ModelInputs.of(m), ins),
                               ("horizon", m.horizon, first.horizon), ("keypose conditioning", m.use_keypose, first.use_keypose)):
                if a != b:
                    raise ValueError(f"{name} cannot join an ensemble with {names[0]}: their {what} differ ({a} against {b})")
        self.members = nn.ModuleList(members)
        self.head = _Heads(self.members, names)
        self.use_keypose, self.horizon = first.use_keypose, first.horizon
        self.section, self.hparams = first.section, dict(first.hparams)
        self.hparams["plugins"] = list(dict.fromkeys(p for m in members for p in m.hparams.get("plugins") or []))
        self.checkpoint_steps = [int(getattr(m, "checkpoint_step", 0)) for m in members]  # every member's
        self.checkpoint_step = self.checkpoint_steps[0]

    @torch.no_grad()
    def predict_chunk(self, batch: dict[str, Any], generator: torch.Generator | None = None) -> torch.Tensor:
        """The members' chunks (B, H_a, 14), each drawn with its own noise from ``generator``, averaged."""
        return torch.stack([m.predict_chunk(batch, generator=generator) for m in self.members]).mean(dim=0)
