#!/usr/bin/env python
"""Per-chunk inference latency of each head (batch 1, warm; p50 and p95), with and without the image
encoder, and training throughput per head and observation type. Prints one JSON object; the ratios
DDPM/CM and DDIM/CM are measured in the same run. CPU always, CUDA too when present.

  python benchmarks/latency.py [--iters 20] [--train-steps 3] [--small]

The consistency and DDPM heads run on the same conditional 1-D UNet (the paper's 256-512-1024); the
cVAE (ACT) runs on its own transformer, as it must (its network decodes a latent, not a noisy chunk).
--small uses narrow networks for a quick look; figures to report use the default sizes.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np
import torch

HEADS = {
    "consistency_1step": {"name": "consistency"},
    "ddim_10": {"name": "ddpm", "sampler": "ddim", "num_inference_steps": 10},
    "ddpm_100": {"name": "ddpm", "sampler": "ddpm"},
    "cvae": {"name": "cvae"},
}


def networks(small: bool) -> tuple[dict, dict]:
    unet = {"name": "unet1d", "down_dims": [64, 128, 256] if small else [256, 512, 1024]}
    act = {"name": "act_transformer"}
    if small:
        act.update(d_model=128, dim_feedforward=256, n_encoder_layers=2, n_decoder_layers=2)
    return unet, act


def build(head: dict, small: bool, images: bool, cond_only_dim: int = 0):
    from bikc.models.common import build_encoder, build_head

    unet, act = networks(small)
    spec = {"state_dim": 14, "obs_horizon": 2, "cameras": ["top"] if images else [], "image_shape": (240, 320)}
    enc = build_encoder({"name": "resnet18", "width": 32 if small else 64} if images else {"name": "state"}, spec)
    cond_dim = enc.out_dim + 14
    h = build_head(head, act if head["name"] == "cvae" else unet, (16, 14), cond_dim, 14, total_steps=1000)
    return enc, h


def obs_batch(b: int, images: bool, device) -> dict:
    obs = {"state": torch.randn(b, 2, 14, device=device)}
    if images:
        obs["images"] = {"top": torch.randint(0, 255, (b, 2, 3, 240, 320), dtype=torch.uint8, device=device)}
    return obs


def timed(fn, iters: int, device) -> list[float]:
    out = []
    for _ in range(iters):
        if device.type == "cuda":
            torch.cuda.synchronize()
        t = time.perf_counter()
        fn()
        if device.type == "cuda":
            torch.cuda.synchronize()
        out.append((time.perf_counter() - t) * 1000.0)
    return out


@torch.no_grad()
def _latency_pair(enc, head, obs, kp, n: int, device) -> tuple[list[float], list[float]]:
    """Timings of one sample with the encoder (observation -> chunk) and of the head alone."""
    cond = torch.cat([enc(obs), kp], -1)

    def full() -> None:
        head.sample(torch.cat([enc(obs), kp], -1))

    def head_only() -> None:
        head.sample(cond)

    full()  # warm-up
    head_only()
    return timed(full, n, device), timed(head_only, n, device)


def _train_step_ms(enc, head, obs, x0, kp, steps: int, device) -> list[float]:
    opt = torch.optim.AdamW([*enc.parameters(), *head.parameters()], lr=1e-4)
    counter = [0]

    def step() -> None:
        loss, _ = head.loss(x0, torch.cat([enc(obs), kp], -1), step=counter[0])
        opt.zero_grad()
        loss.backward()
        opt.step()
        counter[0] += 1

    step()  # warm-up
    return timed(step, steps, device)


def latency(device, iters: int, small: bool) -> dict:
    res = {}
    for name, node in HEADS.items():
        enc, head = build(node, small, images=True)
        enc, head = enc.to(device).eval(), head.to(device).eval()
        obs = obs_batch(1, True, device)
        kp = torch.zeros(1, 14, device=device)
        n = iters if head.nfe <= 10 else max(3, iters // 4)
        with_enc, without = _latency_pair(enc, head, obs, kp, n, device)
        res[name] = {
            "nfe": head.nfe,
            "p50_ms_with_encoder": round(float(np.percentile(with_enc, 50)), 2),
            "p95_ms_with_encoder": round(float(np.percentile(with_enc, 95)), 2),
            "p50_ms_head_only": round(float(np.percentile(without, 50)), 2),
            "p95_ms_head_only": round(float(np.percentile(without, 95)), 2),
            "iters": n,
        }
    cm = res["consistency_1step"]["p50_ms_head_only"]
    res["ratio_ddpm100_over_cm"] = round(res["ddpm_100"]["p50_ms_head_only"] / cm, 1)
    res["ratio_ddim10_over_cm"] = round(res["ddim_10"]["p50_ms_head_only"] / cm, 1)
    cmf = res["consistency_1step"]["p50_ms_with_encoder"]
    res["ratio_ddpm100_over_cm_with_encoder"] = round(res["ddpm_100"]["p50_ms_with_encoder"] / cmf, 1)
    res["ratio_ddim10_over_cm_with_encoder"] = round(res["ddim_10"]["p50_ms_with_encoder"] / cmf, 1)
    return res


def throughput(device, steps: int, batch: int, small: bool) -> dict:
    res = {}
    for images in (False, True):
        for name, node in HEADS.items():
            if name == "ddpm_100":
                continue  # training is the same as ddim_10's: only the sampler differs
            enc, head = build(node, small, images)
            enc, head = enc.to(device).train(), head.to(device).train()
            obs = obs_batch(batch, images, device)
            x0 = torch.rand(batch, 16, 14, device=device) * 2 - 1
            kp = torch.zeros(batch, 14, device=device)
            ms = _train_step_ms(enc, head, obs, x0, kp, steps, device)
            res[f"{'images' if images else 'state'}_{name.split('_')[0] if name != 'consistency_1step' else 'consistency'}"] = round(
                batch / (np.mean(ms) / 1000.0), 1)
    return res


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--iters", type=int, default=20)
    p.add_argument("--train-steps", type=int, default=3)
    p.add_argument("--batch", type=int, default=64)
    p.add_argument("--small", action="store_true")
    p.add_argument("--skip-train", action="store_true", help="latency only")
    args = p.parse_args()
    import bikc.builtins  # noqa: F401

    torch.manual_seed(0)
    out: dict = {"torch": torch.__version__, "machine": f"{platform.machine()}, {os.cpu_count()} cores",
                 "threads": torch.get_num_threads(), "small": args.small}
    devices = [torch.device("cpu")] + ([torch.device("cuda")] if torch.cuda.is_available() else [])
    for dev in devices:
        out[dev.type] = {"latency_batch1": latency(dev, args.iters, args.small)}
        if not args.skip_train:
            out[dev.type][f"train_samples_per_s_batch{args.batch}"] = throughput(dev, args.train_steps, args.batch, args.small)
        if dev.type == "cuda":
            out[dev.type]["device_name"] = torch.cuda.get_device_name()
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
