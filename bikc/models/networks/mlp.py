"""A conditional MLP denoiser for small, flat samples (keyposes, low-dim action chunks).

Two ways for the noise level and the condition to reach the network (``conditioning``):

* ``concat`` (default): the step embedding and the condition are concatenated with the flattened x_t
  at the input only;
* ``film``: the same input, and every hidden layer is also modulated by a per-unit scale and shift
  computed from the step embedding and the condition (FiLM, as in the 1-D UNet).

Two options aimed at consistency models, whose network must behave very differently across noise
levels (measured on the state configs: see docs/results.md):

* ``input_gain`` adds g(t) * x_t to the output, a scalar gain learned as a function of the step
  embedding. Under the consistency parameterization f = c_skip x + c_out F(c_in x), a narrow (near
  deterministic) target needs F = a(sigma) x0 - c_skip / (c_out c_in) * (c_in x): a term linear in the
  network's input whose gain varies over orders of magnitude of sigma. A plain MLP represents it poorly
  and leaves the noise that c_skip passes through in its output at intermediate noise levels.
* ``input_gate`` multiplies x_t by sigmoid(h(t)) before the first layer, a scalar gate learned as a
  function of the step embedding, so that the network can stop listening to x_t where it carries no
  information about the sample (near sigma_max) by closing one gate.

``keypose_skip`` (keypose-conditioned generators) adds a linear map of the raw target keypose (the last
``keypose_dim`` entries of the condition) to the output, scaled by a learned function of the step
embedding. A sub-stage's chunk ends by holding the keypose (the training chunks are padded with it), and
a linear path lets the network reproduce a keypose it has not seen among the 50 demonstrations, where an
MLP that sees the keypose only among its inputs interpolates between the training ones.

``smooth_basis: K`` (K >= 1; 0 = off) projects the network's own output onto the K lowest-frequency
cosine (DCT-II) components along the horizon, per action dimension, before the ``input_gain`` term is
added. The paper's 1-D UNet makes neighbouring actions of a chunk share most of their computation; an
MLP computes each of the H x D outputs separately, so whatever a one-step draw gets wrong, it gets wrong
independently at every step of the chunk (measured on Transfer rollouts: consecutive actions of one draw
differ by 0.023 rad, the demonstrations' by 0.008). The gain path stays unprojected, so the
parameterization can still pass x_t through at low noise levels. Measured on Transfer (docs/results.md, "Where
the draws' spread comes from"): worse than off over 3 training seeds, so no config sets it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import torch
from torch import nn

from bikc.models.networks.embedding import SinusoidalEmbedding
from bikc.registry import NETWORKS


@dataclass
class MLPConfig:
    hidden_dims: list[int] = field(default_factory=lambda: [256, 256, 256])
    step_embed_dim: int = 128
    activation: str = "mish"
    conditioning: Literal["film", "concat"] = "concat"
    input_gain: bool = False
    input_gate: bool = False
    keypose_skip: bool = False
    smooth_basis: int = 0

    def __post_init__(self) -> None:
        if not self.hidden_dims:
            raise ValueError("hidden_dims must list at least one layer width")
        if min(self.hidden_dims) < 1 or self.step_embed_dim < 2 or self.step_embed_dim % 2:
            raise ValueError(f"hidden_dims must be >= 1 and step_embed_dim even and >= 2, got {list(self.hidden_dims)} and "
                             f"{self.step_embed_dim}")
        if self.activation not in _ACTIVATIONS:
            raise ValueError(f"activation must be one of {sorted(_ACTIVATIONS)}, got '{self.activation}'")
        if self.smooth_basis < 0:
            raise ValueError(f"smooth_basis must be 0 (off) or a number of cosine components >= 1, got {self.smooth_basis}")


_ACTIVATIONS = {"mish": nn.Mish, "relu": nn.ReLU, "gelu": nn.GELU, "silu": nn.SiLU}


def cosine_projection(horizon: int, k: int) -> torch.Tensor:
    """(H, H) orthogonal projection onto the k lowest-frequency DCT-II vectors of length H (k >= H: I)."""
    n = torch.arange(horizon, dtype=torch.float64)
    basis = torch.stack([torch.cos(math.pi * (n + 0.5) * j / horizon) for j in range(min(k, horizon))], dim=1)
    basis = basis / basis.norm(dim=0, keepdim=True)
    return (basis @ basis.T).float()


class FiLMLayer(nn.Module):
    """act(W h * (1 + scale(c)) + shift(c)): a linear layer whose output the condition modulates."""

    def __init__(self, din: int, dout: int, cond_dim: int, act: type[nn.Module]) -> None:
        super().__init__()
        self.linear = nn.Linear(din, dout)
        self.film = nn.Linear(cond_dim, 2 * dout)
        nn.init.zeros_(self.film.weight)  # starts as a plain layer: scale 1, shift 0
        nn.init.zeros_(self.film.bias)
        self.act = act()

    def forward(self, h: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        scale, shift = self.film(c).chunk(2, dim=-1)
        return self.act(self.linear(h) * (1.0 + scale) + shift)


@NETWORKS.register("mlp", config=MLPConfig)
class MLPDenoiser(nn.Module):
    """x_t (B, T, D) flattened, step t (B,), condition (B, C) -> (B, T, D)."""

    def __init__(self, cfg: MLPConfig, sample_shape: tuple[int, int], cond_dim: int, in_shape=None, keypose_dim: int = 0,
                 **_: object) -> None:
        super().__init__()
        self.sample_shape = tuple(sample_shape)
        self.film = cfg.conditioning == "film"
        flat = self.sample_shape[0] * self.sample_shape[1]
        in_flat = int(in_shape[0]) * int(in_shape[1]) if in_shape is not None else flat
        act = _ACTIVATIONS[cfg.activation]
        self.step_embed = nn.Sequential(
            SinusoidalEmbedding(cfg.step_embed_dim), nn.Linear(cfg.step_embed_dim, cfg.step_embed_dim), act()
        )
        self.gain = None
        if cfg.input_gain and in_flat == flat:
            self.gain = nn.Sequential(nn.Linear(cfg.step_embed_dim, cfg.step_embed_dim), act(), nn.Linear(cfg.step_embed_dim, 1))
            nn.init.zeros_(self.gain[-1].weight)
            nn.init.zeros_(self.gain[-1].bias)
        self.keypose_dim = int(keypose_dim) if cfg.keypose_skip else 0
        self.kp_skip = self.kp_scale = None
        if self.keypose_dim:
            self.kp_skip = nn.Linear(self.keypose_dim, flat)
            self.kp_scale = nn.Sequential(nn.Linear(cfg.step_embed_dim, cfg.step_embed_dim), act(), nn.Linear(cfg.step_embed_dim, 1))
            nn.init.zeros_(self.kp_scale[-1].weight)
            nn.init.ones_(self.kp_scale[-1].bias)
        proj = cosine_projection(self.sample_shape[0], cfg.smooth_basis) if cfg.smooth_basis else None
        self.register_buffer("smooth", proj, persistent=False)  # None: no buffer, the output is not projected
        self.gate = None
        if cfg.input_gate:
            self.gate = nn.Sequential(nn.Linear(cfg.step_embed_dim, cfg.step_embed_dim), act(), nn.Linear(cfg.step_embed_dim, 1))
            nn.init.zeros_(self.gate[-1].weight)
            nn.init.constant_(self.gate[-1].bias, 2.0)  # starts open (sigmoid(2) = 0.88)
        if self.film:
            c_dim = cfg.step_embed_dim + cond_dim
            widths = [in_flat + c_dim, *cfg.hidden_dims]
            self.layers = nn.ModuleList(FiLMLayer(a, b, c_dim, act) for a, b in zip(widths[:-1], widths[1:], strict=True))
            self.out = nn.Linear(widths[-1], flat)
            return
        layers: list[nn.Module] = []
        width = in_flat + cfg.step_embed_dim + cond_dim
        for h in cfg.hidden_dims:
            layers += [nn.Linear(width, h), act()]
            width = h
        layers.append(nn.Linear(width, flat))
        self.body = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor, t: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        b = x.shape[0]
        emb = self.step_embed(t)
        c = torch.cat([emb, cond.reshape(b, -1)], dim=-1)
        xin = x.reshape(b, -1)
        if self.gate is not None:
            xin = xin * torch.sigmoid(self.gate(emb))
        h = torch.cat([xin, c], dim=-1)
        if self.film:
            for layer in self.layers:
                h = layer(h, c)
            out = self.out(h)
        else:
            out = self.body(h)
        kp = None
        if self.kp_skip is not None:
            kp = self.kp_scale(emb) * self.kp_skip(cond.reshape(b, -1)[:, -self.keypose_dim :])
        if self.smooth is not None:  # everything but the gain path is low-passed along the horizon
            out = out if kp is None else out + kp
            out, kp = torch.einsum("ts,bsd->btd", self.smooth, out.view(b, *self.sample_shape)).reshape(b, -1), None
        if self.gain is not None:
            out = out + self.gain(emb) * x.reshape(b, -1)
        if kp is not None:
            out = out + kp
        return out.view(b, *self.sample_shape)
