"""ResNet-18 image encoder trained from scratch (He et al. 2016), with GroupNorm in place of BatchNorm
as Diffusion Policy does (batch statistics are a poor fit for small, correlated robot batches and for
EMA weights). Random crop in training, centre crop at evaluation. Each camera has its own trunk; the
per-camera features and the normalized state are concatenated per step, then over the history."""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from bikc.models.encoders.base import Encoder, ObsSpec
from bikc.registry import ENCODERS


def _norm(channels: int) -> nn.GroupNorm:
    return nn.GroupNorm(max(1, channels // 16), channels)


class BasicBlock(nn.Module):
    def __init__(self, cin: int, cout: int, stride: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.n1 = _norm(cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.n2 = _norm(cout)
        self.down = (
            nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), _norm(cout)) if stride != 1 or cin != cout else nn.Identity()
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = F.relu(self.n1(self.conv1(x)))
        h = self.n2(self.conv2(h))
        return F.relu(h + self.down(x))


class ResNet18(nn.Module):
    """The ResNet-18 trunk ([2, 2, 2, 2] basic blocks), global average pooled: (B, 3, H, W) -> (B, 512)."""

    def __init__(self, width: int = 64) -> None:
        super().__init__()
        self.stem = nn.Sequential(nn.Conv2d(3, width, 7, 2, 3, bias=False), _norm(width), nn.ReLU(), nn.MaxPool2d(3, 2, 1))
        layers, cin = [], width
        for i, mult in enumerate((1, 2, 4, 8)):
            cout = width * mult
            layers += [BasicBlock(cin, cout, 1 if i == 0 else 2), BasicBlock(cout, cout, 1)]
            cin = cout
        self.layers = nn.Sequential(*layers)
        self.out_dim = cin

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.layers(self.stem(x)).mean(dim=(2, 3))


@dataclass
class ResNetEncoderConfig:
    width: int = 64  # 64 is ResNet-18; smaller widths for CPU tests
    crop_ratio: float = 0.92  # paper: 220x300 crops of 240x320 frames
    feature_dim: int = 256  # per camera, after a linear projection of the 512 pooled features
    use_state: bool = True  # concatenate the normalized state (qpos) to the image features

    def __post_init__(self) -> None:
        if not 0.1 <= self.crop_ratio <= 1.0:
            raise ValueError(f"crop_ratio must lie in [0.1, 1], got {self.crop_ratio}")
        if self.width < 1 or self.feature_dim < 1:
            raise ValueError(f"width and feature_dim must be >= 1, got {self.width} and {self.feature_dim}")


@ENCODERS.register("resnet18", config=ResNetEncoderConfig)
class ResNetEncoder(Encoder):
    """Per-camera ResNet-18 (GroupNorm, from scratch) features plus the state, over the history."""

    @classmethod
    def cameras(cls, cfg: ResNetEncoderConfig, task_cameras) -> list[str]:
        return list(task_cameras)  # one trunk per camera the task renders

    def __init__(self, cfg: ResNetEncoderConfig, spec: ObsSpec, **_: object) -> None:
        super().__init__()
        if not spec.cameras:
            raise ValueError("the resnet18 encoder needs at least one camera; use the 'state' encoder for low-dim data")
        self.cfg, self.spec = cfg, spec
        self.trunks = nn.ModuleDict({c: ResNet18(cfg.width) for c in spec.cameras})
        self.proj = nn.ModuleDict({c: nn.Linear(self.trunks[c].out_dim, cfg.feature_dim) for c in spec.cameras})
        h, w = spec.image_shape
        self.crop = (max(8, int(round(h * cfg.crop_ratio))), max(8, int(round(w * cfg.crop_ratio))))
        per_step = cfg.feature_dim * len(spec.cameras) + (spec.state_dim if cfg.use_state else 0)
        self.out_dim = per_step * spec.obs_horizon

    def _crop(self, x: torch.Tensor) -> torch.Tensor:
        """(N, 3, H, W) -> (N, 3, ch, cw): a random window per image in training, the centre at evaluation."""
        ch, cw = self.crop
        H, W = x.shape[-2:]
        if self.training:
            i = torch.randint(0, H - ch + 1, (x.shape[0],), device=x.device)
            j = torch.randint(0, W - cw + 1, (x.shape[0],), device=x.device)
            rows = (i[:, None] + torch.arange(ch, device=x.device)[None])  # (N, ch)
            cols = (j[:, None] + torch.arange(cw, device=x.device)[None])  # (N, cw)
            n = torch.arange(x.shape[0], device=x.device)[:, None, None]
            # .contiguous(): the gathered tensor has channels-last strides, and conv backward on such an
            # input segfaults with torch 2.13's CPU kernels (measured here).
            return x.permute(0, 2, 3, 1)[n, rows[:, :, None], cols[:, None, :]].permute(0, 3, 1, 2).contiguous()
        top, left = (H - ch) // 2, (W - cw) // 2
        return x[..., top : top + ch, left : left + cw]

    def forward(self, obs):
        feats = []
        for cam in self.spec.cameras:
            img = obs["images"][cam]  # (B, H_o, 3, H, W)
            b, ho = img.shape[:2]
            x = img.flatten(0, 1)
            x = x.float() / 255.0 if x.dtype == torch.uint8 else x.float()
            x = self._crop(x) * 2.0 - 1.0
            if self.channels_last:  # set by train.channels_last: the trunk's weights are laid out so too
                x = x.contiguous(memory_format=torch.channels_last)
            feats.append(self.proj[cam](self.trunks[cam](x)).view(b, ho, -1))
        if self.cfg.use_state:
            feats.append(obs["state"])
        return torch.cat(feats, dim=-1).flatten(1)
