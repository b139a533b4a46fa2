"""Known answers for the flow-matching plugin head (plugins/flow_matching.py)."""

from __future__ import annotations

import pytest
import torch

from bikc.plugins import load_plugins
from bikc.registry import HEADS

load_plugins(["plugins"], entry_points=False)


class ExactVelocity(torch.nn.Module):
    """The true velocity field of rectified flow towards a single point c: on the path
    x_t = (1 - t) c + t z the velocity z - c equals (x_t - c) / t."""

    def __init__(self, c: torch.Tensor, scale: float) -> None:
        super().__init__()
        self.c, self.scale = c, scale

    def forward(self, x, t, cond):
        tt = (t / self.scale).view(-1, 1, 1)
        return (x - self.c) / tt


def make(steps: int, c: torch.Tensor):
    entry, cfg = HEADS.validate({"name": "flow_matching", "steps": steps, "clip_sample": False})
    return entry.cls(cfg, net=ExactVelocity(c, cfg.time_scale), sample_shape=(3, 2), cond_dim=1, total_steps=1)


@pytest.mark.parametrize("steps", [1, 2, 4])
def test_euler_sampling_with_the_exact_field_lands_on_the_point(steps):
    c = torch.tensor([[0.3, -0.2], [0.1, 0.0], [-0.5, 0.4]])
    head = make(steps, c)
    x = head.sample(torch.zeros(5, 1), generator=torch.Generator().manual_seed(0))
    torch.testing.assert_close(x, c.expand(5, 3, 2))
    assert head.nfe == steps


def test_loss_is_zero_for_the_exact_field_and_nfe_follows_the_config():
    import dataclasses

    c = torch.full((3, 2), 0.25)
    head = make(4, c)
    loss, logs = head.loss(c.expand(8, 3, 2).clone(), torch.zeros(8, 1))
    assert float(loss) < 1e-8 and "velocity_mse" in logs
    head.configure_sampling(steps=2)  # what tools/eval.py --sampling steps=2 does
    assert head.nfe == 2 and head.cfg.steps == 2
    with pytest.raises(ValueError, match="steps must be >= 1"):
        dataclasses.replace(head.cfg, steps=0)
