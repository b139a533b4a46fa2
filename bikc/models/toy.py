"""A two-mode 2-D toy problem that tells a multimodal head from a mode-averaging one.

Samples sit near (-0.6, -0.6) or (+0.6, +0.6) with equal probability, whatever the (constant) condition.
A head that models the distribution puts its samples near both modes; a regressor collapses to the mean
(0, 0), between them. ``mode_coverage`` trains a head on it and reports the fraction of samples within
``radius`` of each mode.
"""

from __future__ import annotations

from typing import Any

import torch

from bikc.models.common import build_head

MODES = torch.tensor([[-0.6, -0.6], [0.6, 0.6]])


def toy_batch(n: int, generator: torch.Generator, spread: float = 0.05) -> torch.Tensor:
    idx = torch.randint(0, 2, (n,), generator=generator)
    return (MODES[idx] + spread * torch.randn(n, 2, generator=generator))[:, None, :]  # (n, 1, 2)


def mode_coverage(head_node: dict[str, Any], steps: int = 1500, batch: int = 256, samples: int = 400, seed: int = 0,
                  net_node: dict[str, Any] | None = None, radius: float = 0.25, lr: float = 1e-3) -> dict[str, float]:
    torch.manual_seed(seed)
    g = torch.Generator().manual_seed(seed)
    net_node = net_node or {"name": "mlp", "hidden_dims": [128, 128, 128]}
    head = build_head(head_node, net_node, (1, 2), cond_dim=1, keypose_dim=0, total_steps=steps)
    opt = torch.optim.AdamW(head.parameters(), lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
    cond = torch.zeros(batch, 1)
    for k in range(steps):
        loss, _ = head.loss(toy_batch(batch, g), cond, step=k)
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
    head.eval()
    out = head.sample(torch.zeros(samples, 1), generator=torch.Generator().manual_seed(seed + 1))[:, 0]  # (N, 2)
    dist = torch.cdist(out, MODES)  # (N, 2)
    near = dist.min(dim=1).values < radius
    which = dist.argmin(dim=1)
    return {
        "mode_a": float((near & (which == 0)).float().mean()),
        "mode_b": float((near & (which == 1)).float().mean()),
        "near_a_mode": float(near.float().mean()),
        "nfe": float(head.nfe),
    }
