"""Conditional 1-D UNet with FiLM conditioning (the architecture of Diffusion Policy, paper Sec. IV-E).

The global condition (observation features, optionally followed by the raw target keypose) and the
step embedding modulate every residual block through FiLM (per-channel scale and bias). Down- and
up-sampling stop where the sequence cannot be halved any more, so the same network serves length-1
samples (keyposes) and length-16 ones (action chunks).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import nn

from bikc.models.networks.embedding import SinusoidalEmbedding
from bikc.registry import NETWORKS


@dataclass
class UNet1DConfig:
    down_dims: list[int] = field(default_factory=lambda: [256, 512, 1024])  # paper: 256-512-1024
    kernel_size: int = 5
    n_groups: int = 8
    step_embed_dim: int = 128
    keypose_embed_dim: int = 128  # used when the condition ends with a raw keypose (keypose_dim > 0)

    def __post_init__(self) -> None:
        if not self.down_dims:
            raise ValueError("down_dims must list at least one width")
        if min(self.down_dims) < 1 or self.kernel_size < 1 or self.n_groups < 1 or self.step_embed_dim < 2 or self.keypose_embed_dim < 1:
            raise ValueError("down_dims, kernel_size, n_groups, step_embed_dim and keypose_embed_dim must be positive")
        if self.kernel_size % 2 == 0:
            raise ValueError(f"kernel_size must be odd, got {self.kernel_size}")
        bad = [d for d in self.down_dims if d % self.n_groups]
        if bad:
            raise ValueError(f"every down_dims width must be divisible by n_groups={self.n_groups}; {bad} are not")


class ConvBlock(nn.Sequential):
    def __init__(self, cin: int, cout: int, k: int, groups: int) -> None:
        super().__init__(nn.Conv1d(cin, cout, k, padding=k // 2), nn.GroupNorm(groups, cout), nn.Mish())


class FiLMResBlock(nn.Module):
    """Two conv blocks; the condition gives a per-channel scale and bias between them (FiLM)."""

    def __init__(self, cin: int, cout: int, cond_dim: int, k: int, groups: int) -> None:
        super().__init__()
        self.block1 = ConvBlock(cin, cout, k, groups)
        self.block2 = ConvBlock(cout, cout, k, groups)
        self.film = nn.Sequential(nn.Mish(), nn.Linear(cond_dim, 2 * cout))
        self.skip = nn.Conv1d(cin, cout, 1) if cin != cout else nn.Identity()

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        h = self.block1(x)  # (B, C, T)
        scale, bias = self.film(cond).unsqueeze(-1).chunk(2, dim=1)
        h = self.block2(scale * h + bias)
        return h + self.skip(x)


@NETWORKS.register("unet1d", config=UNet1DConfig)
class ConditionalUNet1D(nn.Module):
    """x_t (B, T, D), step t (B,), condition (B, C) -> (B, T, D)."""

    def __init__(
        self,
        cfg: UNet1DConfig,
        sample_shape: tuple[int, int],
        cond_dim: int,
        keypose_dim: int = 0,
        in_shape: tuple[int, int] | None = None,
        **_: object,
    ) -> None:
        super().__init__()
        if in_shape is not None and tuple(in_shape) != tuple(sample_shape):
            raise ValueError(f"unet1d maps a sample to a sample of the same shape; got in_shape {in_shape} for {sample_shape}")
        T, D = sample_shape
        self.keypose_dim = int(keypose_dim)
        self.step_embed = nn.Sequential(
            SinusoidalEmbedding(cfg.step_embed_dim),
            nn.Linear(cfg.step_embed_dim, 4 * cfg.step_embed_dim),
            nn.Mish(),
            nn.Linear(4 * cfg.step_embed_dim, cfg.step_embed_dim),
        )
        obs_dim = cond_dim - self.keypose_dim
        if obs_dim < 0:
            raise ValueError(f"cond_dim {cond_dim} is smaller than keypose_dim {keypose_dim}")
        self.keypose_embed = (
            nn.Sequential(nn.Linear(self.keypose_dim, cfg.keypose_embed_dim), nn.Mish(), nn.Linear(cfg.keypose_embed_dim, cfg.keypose_embed_dim))
            if self.keypose_dim
            else None
        )
        film_dim = cfg.step_embed_dim + obs_dim + (cfg.keypose_embed_dim if self.keypose_dim else 0)
        k, g = cfg.kernel_size, cfg.n_groups
        dims = [D, *cfg.down_dims]
        # Halve the length only while it stays a whole number >= 1.
        lengths = [T]
        for _ in range(len(cfg.down_dims) - 1):
            lengths.append(lengths[-1] // 2 if lengths[-1] % 2 == 0 and lengths[-1] > 1 else lengths[-1])
        self.down = nn.ModuleList()
        for i, (cin, cout) in enumerate(zip(dims[:-1], dims[1:], strict=True)):
            last = i == len(cfg.down_dims) - 1
            resample = not last and lengths[i + 1] < lengths[i]
            self.down.append(nn.ModuleList([
                FiLMResBlock(cin, cout, film_dim, k, g),
                FiLMResBlock(cout, cout, film_dim, k, g),
                nn.Conv1d(cout, cout, 3, stride=2, padding=1) if resample else nn.Identity(),
            ]))
        mid = cfg.down_dims[-1]
        self.mid = nn.ModuleList([FiLMResBlock(mid, mid, film_dim, k, g), FiLMResBlock(mid, mid, film_dim, k, g)])
        self.up = nn.ModuleList()
        rev = list(reversed(cfg.down_dims))
        for i, (cin, cout) in enumerate(zip(rev[:-1], rev[1:], strict=True)):
            level = len(cfg.down_dims) - 2 - i  # the down level whose skip this block takes
            resample = lengths[level + 1] < lengths[level]
            self.up.append(nn.ModuleList([
                FiLMResBlock(2 * cin, cout, film_dim, k, g),
                FiLMResBlock(cout, cout, film_dim, k, g),
                nn.ConvTranspose1d(cout, cout, 4, stride=2, padding=1) if resample else nn.Identity(),
            ]))
        self.final = nn.Sequential(ConvBlock(cfg.down_dims[0], cfg.down_dims[0], k, g), nn.Conv1d(cfg.down_dims[0], D, 1))

    def forward(self, x: torch.Tensor, t: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        parts = [self.step_embed(t)]
        if self.keypose_embed is not None:
            obs, kp = cond[:, : cond.shape[1] - self.keypose_dim], cond[:, cond.shape[1] - self.keypose_dim :]
            parts += [obs, self.keypose_embed(kp)]
        else:
            parts.append(cond)
        c = torch.cat(parts, dim=-1)
        h = x.transpose(1, 2)  # (B, D, T)
        skips = []
        for res1, res2, down in self.down:
            h = res2(res1(h, c), c)
            skips.append(h)
            h = down(h)
        for block in self.mid:
            h = block(h, c)
        for res1, res2, up in self.up:
            h = torch.cat([h, skips.pop()], dim=1)
            h = up(res2(res1(h, c), c))
        return self.final(h).transpose(1, 2)
