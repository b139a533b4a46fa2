"""The ACT transformer (Zhao et al. 2023): an encoder over [latent, observation] tokens and a decoder
whose H_a learned queries become the action chunk. Used by the ``cvae`` head, which feeds it the latent
as ``x_t``; the step argument is ignored (no diffusion)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from bikc.registry import NETWORKS


@dataclass
class ACTTransformerConfig:
    d_model: int = 512  # paper Table (ACT): hidden 512, 8 heads, feed-forward 3200, 4 + 7 layers
    nhead: int = 8
    dim_feedforward: int = 3200
    n_encoder_layers: int = 4
    n_decoder_layers: int = 7
    # The original ACT code builds n_decoder_layers but, by mistake, uses only the first one's output
    # (LeRobot keeps this as n_decoder_layers = 1). True reproduces that; our configs use all layers.
    first_decoder_layer_only: bool = False
    dropout: float = 0.1

    def __post_init__(self) -> None:
        if min(self.d_model, self.nhead, self.dim_feedforward, self.n_encoder_layers, self.n_decoder_layers) < 1:
            raise ValueError("d_model, nhead, dim_feedforward and the layer counts must be >= 1")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"dropout must lie in [0, 1), got {self.dropout}")
        if self.d_model % self.nhead:
            raise ValueError(f"d_model ({self.d_model}) must be divisible by nhead ({self.nhead})")


@NETWORKS.register("act_transformer", config=ACTTransformerConfig)
class ACTTransformer(nn.Module):
    """latent (B, 1, Z) and condition (B, C) -> chunk (B, H_a, D)."""

    def __init__(self, cfg: ACTTransformerConfig, sample_shape, cond_dim: int, in_shape=None, **_: object) -> None:
        super().__init__()
        T, D = sample_shape
        zin = (in_shape or sample_shape)
        self.latent_in = nn.Linear(int(zin[0]) * int(zin[1]), cfg.d_model)
        self.cond_in = nn.Linear(cond_dim, cfg.d_model)
        self.enc_pos = nn.Parameter(torch.zeros(1, 2, cfg.d_model))
        self.queries = nn.Parameter(torch.randn(1, T, cfg.d_model) * 0.02)
        layer = lambda cls: cls(cfg.d_model, cfg.nhead, cfg.dim_feedforward, cfg.dropout, batch_first=True)  # noqa: E731
        self.encoder = nn.TransformerEncoder(layer(nn.TransformerEncoderLayer), cfg.n_encoder_layers, enable_nested_tensor=False)
        n_dec = 1 if cfg.first_decoder_layer_only else cfg.n_decoder_layers
        self.decoder = nn.TransformerDecoder(layer(nn.TransformerDecoderLayer), n_dec)
        self.out = nn.Linear(cfg.d_model, D)

    def forward(self, x: torch.Tensor, t: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        b = x.shape[0]
        tokens = torch.stack([self.latent_in(x.reshape(b, -1)), self.cond_in(cond)], dim=1) + self.enc_pos
        memory = self.encoder(tokens)
        return self.out(self.decoder(self.queries.expand(b, -1, -1), memory))
