#!/usr/bin/env python
"""Training steps per second of each CPU state config's trajectory generator, in one process (ratios are
what to compare; the machine is shared). Prints JSON.

Usage: python benchmarks/train_speed.py [--steps 20] [--threads N]

Besides the shipped configs it times ACT without dropout and with one decoder layer, to show where ACT's
time goes: a transformer over 16 action queries does many times the MLPs' arithmetic per step, and on a
CPU the random masks of dropout cost a further third of its step.
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def steps_per_second(model_section: dict, state_dim: int, steps: int, batch: int = 64) -> tuple[float, int]:
    import torch

    from bikc.models.trajectory_generator import TrajectoryGenerator
    from bikc.robot import JOINTS

    stats = {k: ([-1.0] * d, [1.0] * d) for k, d in (("state", state_dim), ("action", JOINTS), ("keypose", JOINTS))}
    spec = {"state_dim": state_dim, "obs_horizon": 2, "cameras": [], "image_shape": (0, 0)}
    m = TrajectoryGenerator(model_section, {**spec, "obs_horizon": model_section["obs_horizon"]}, stats, {"max_steps": 6000})
    opt = torch.optim.AdamW(m.parameters(), 1e-4)
    h, ho = m.section.horizon, m.section.obs_horizon
    b = {"state": torch.randn(batch, ho, state_dim), "action": torch.rand(batch, h, JOINTS) * 2 - 1,
         "keypose_next": torch.rand(batch, JOINTS) * 2 - 1}
    for i in range(steps + 3):
        if i == 3:
            tic = time.perf_counter()
        loss, _ = m.head.loss(m.normalizer.normalize("action", b["action"]), m.condition(b), step=100)
        opt.zero_grad()
        loss.backward()
        opt.step()
    return steps / (time.perf_counter() - tic), sum(p.numel() for p in m.parameters())


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--steps", type=int, default=20)
    p.add_argument("--threads", type=int, default=None)
    args = p.parse_args()
    import torch

    import bikc.builtins  # noqa: F401
    from bikc.config import load_config
    from bikc.registry import to_container

    if args.threads:
        torch.set_num_threads(args.threads)
    rows = {}
    for method in ("cp", "dp", "bikc_plus", "act"):
        cfg = load_config(REPO / "configs" / "state" / f"{method}.yaml")
        section = to_container(cfg.trajectory)
        rows[method] = section
    act = rows["act"]
    no_dropout = copy.deepcopy(act)
    no_dropout["network"]["dropout"] = no_dropout["head"]["dropout"] = 0.0
    one_layer = copy.deepcopy(act)
    one_layer["network"]["n_decoder_layers"] = 1
    rows["act, dropout 0"] = no_dropout
    rows["act, 1 decoder layer"] = one_layer
    out = {"threads": torch.get_num_threads(), "batch": 64, "steps_per_second": {}, "parameters": {}}
    for name, section in rows.items():
        sps, n = steps_per_second(section, state_dim=21, steps=args.steps)
        out["steps_per_second"][name] = round(sps, 2)
        out["parameters"][name] = n
    base = out["steps_per_second"]["cp"]
    out["relative_to_cp"] = {k: round(v / base, 3) for k, v in out["steps_per_second"].items()}
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
