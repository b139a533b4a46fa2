"""Consistency-training head (BiKC+ paper Sec. III, IV-E and appendix A; Song et al. 2023, 2024).

The math, with the paper's equations:

* Karras discretization (appendix A): sigma_i = (eps^(1/rho) + (i-1)/(N-1) (sigma_max^(1/rho) -
  eps^(1/rho)))^rho, i = 1..N, rho = 7, eps = 0.002, sigma_max = 80.
* Step curriculum: N(k) = min(s0 2^floor(k/K'), s1) + 1, K' = floor(K / (log2 floor(s1/s0) + 1)).
* Parameterization: f(x, sigma) = c_skip(sigma) x + c_out(sigma) F(c_in(sigma) x, c_noise(sigma)) with
  c_skip = sigma_d^2 / ((sigma - eps)^2 + sigma_d^2) and c_out = sigma_d (sigma - eps) / sqrt(sigma_d^2 +
  sigma^2), so that f(x, eps) = x holds by construction.
* Loss (Eq. cm_loss): lambda(sigma_n) d(f_theta(x + sigma_{n+1} z, sigma_{n+1}), f_theta-(x + sigma_n z,
  sigma_n)) with lambda = 1 / (sigma_{n+1} - sigma_n), d the pseudo-Huber distance over the whole
  sample vector, n ~ U{1..N(k)-1}, and the teacher theta- = stopgrad(theta) (EMA decay mu = 0).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Literal

import torch

from bikc.models.heads.base import Head
from bikc.registry import HEADS


@dataclass
class ConsistencyConfig:
    sigma_min: float = 0.002  # eps of the paper
    sigma_max: float = 80.0
    sigma_data: float = 0.5
    rho: float = 7.0
    s0: int = 10  # curriculum start
    s1: int = 160  # curriculum end
    # "uniform" is the paper's choice (appendix A); "lognormal" is iCT's (P_mean -1.1, P_std 2.0).
    noise_sampling: Literal["uniform", "lognormal"] = "uniform"
    lognormal_mean: float = -1.1
    lognormal_std: float = 2.0
    # Pseudo-Huber constant: "fixed" uses huber_c (paper: 0.0064); "ict" uses 0.00054 * sqrt(d).
    huber: Literal["fixed", "ict"] = "fixed"
    huber_c: float = 0.0064
    # Extra noise levels for multistep sampling with re-noising (empty: one-step sampling, the default).
    sample_sigmas: list[float] = field(default_factory=list)
    # Scale of the initial noise at sampling: 1 draws from the model (the paper); 0 evaluates the model at
    # the centre of its noise distribution, a deterministic sample (what ACT does with its cVAE's z = 0).
    sample_temperature: float = 1.0
    # Beyond the paper: the mean of this many independent one-step draws per sample (1: one draw, the
    # paper). The K draws run as one batched network call; the mean estimates the model's conditional
    # mean, which removes the draws' noise but also averages distinct modes into one (multi-modal demos).
    sample_average: int = 1
    clip_sample: bool = True  # samples live in the normalized [-1, 1] range

    def __post_init__(self) -> None:
        if not 0 < self.sigma_min < self.sigma_max:
            raise ValueError(f"need 0 < sigma_min < sigma_max, got {self.sigma_min} and {self.sigma_max}")
        if not 2 <= self.s0 <= self.s1:
            raise ValueError(f"need 2 <= s0 <= s1, got s0={self.s0}, s1={self.s1}")
        if not 0.0 <= self.sample_temperature <= 1.0:
            raise ValueError(f"sample_temperature must lie in [0, 1], got {self.sample_temperature}")
        if isinstance(self.sample_average, bool) or not isinstance(self.sample_average, int) or self.sample_average < 1:
            raise ValueError(f"sample_average must be a whole number of draws >= 1, got {self.sample_average!r}")
        for s in self.sample_sigmas:
            if not self.sigma_min < s < self.sigma_max:
                raise ValueError(f"sample_sigmas must lie in (sigma_min, sigma_max), got {s}")


def karras_sigmas(n: int, sigma_min: float, sigma_max: float, rho: float) -> torch.Tensor:
    """The n noise levels sigma_1 < ... < sigma_n of Karras et al. (paper appendix A), float64."""
    i = torch.arange(n, dtype=torch.float64)
    lo, hi = sigma_min ** (1 / rho), sigma_max ** (1 / rho)
    return (lo + i / (n - 1) * (hi - lo)) ** rho


def curriculum_period(total_steps: int, s0: int, s1: int) -> int:
    """K' = floor(K / (log2 floor(s1/s0) + 1)), at least 1: the steps between doublings of N."""
    return max(1, math.floor(total_steps / (math.log2(math.floor(s1 / s0)) + 1)))


def curriculum_steps(k: int, total_steps: int, s0: int, s1: int) -> int:
    """N(k) = min(s0 * 2^floor(k / K'), s1) + 1 (K': ``curriculum_period``)."""
    return min(s0 * 2 ** (k // curriculum_period(total_steps, s0, s1)), s1) + 1


@HEADS.register("consistency", config=ConsistencyConfig)
class ConsistencyHead(Head):
    """Consistency model trained from scratch (consistency training); one-step sampling by default."""

    def __init__(self, cfg: ConsistencyConfig, net, sample_shape, cond_dim: int, total_steps: int) -> None:
        super().__init__(cfg, net, sample_shape, cond_dim, total_steps)
        self.sampling_changed()

    def sampling_changed(self) -> None:
        """Warn of every ``sample_sigmas`` level training never visits (``untrained_sample_sigmas``)."""
        for s, nearest in self.untrained_sample_sigmas():
            logging.getLogger("bikc").warning(
                "consistency head: sample_sigmas value %g is a noise level training never visits (s0=%d, s1=%d, "
                "%d steps); the nearest trained one is %.6g. Levels even 1%% off the trained grid were measured to "
                "break the samples: use trained levels (ConsistencyHead.trained_sigmas lists them)",
                s, self.cfg.s0, self.cfg.s1, self.total_steps, nearest)

    def trained_sigmas(self) -> torch.Tensor:
        """Every noise level consistency training visits in ``total_steps`` steps: the union of the
        curriculum's Karras grids (with s0 = s1, one grid of s0 + 1 levels), ascending, float64."""
        total = max(1, self.total_steps)
        k_prime = curriculum_period(total, self.cfg.s0, self.cfg.s1)
        counts = {curriculum_steps(k, total, self.cfg.s0, self.cfg.s1) for k in range(0, total, k_prime)}
        grids = [karras_sigmas(n, self.cfg.sigma_min, self.cfg.sigma_max, self.cfg.rho) for n in sorted(counts)]
        return torch.unique(torch.cat(grids))

    def untrained_sample_sigmas(self, tolerance: float = 1e-3) -> list[tuple[float, float]]:
        """The ``sample_sigmas`` farther than ``tolerance`` in log sigma (0.1%) from every level training
        visits, each with its nearest trained level. The network has only seen the trained levels, and
        off them it can fail outright: with the state configs' fixed grid of 11 levels, two-step sampling
        re-noised to a grid level (0.0851, 0.3183, 0.9654, 12.38) kept BiKC+ on Insertion at 86-98% (50
        tuning seeds), while 0.9554 or 0.31, 1% and 3% off a level, gave 0%, as did 0.821 (iCT's choice),
        0.3 and 2.0 over 300 tuning seeds (one-step: 91.3%)."""
        trained = torch.log(self.trained_sigmas())
        out = []
        for s in self.cfg.sample_sigmas:
            gap = (trained - math.log(s)).abs()
            if float(gap.min()) > tolerance:
                out.append((float(s), float(trained[gap.argmin()].exp())))
        return out

    @property
    def nfe(self) -> int:
        return 1 + len(self.cfg.sample_sigmas)

    # -- parameterization ---------------------------------------------------------------------
    def scalings(self, sigma: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """c_skip, c_out (eps-shifted boundary condition) and c_in for noise levels ``sigma``."""
        sd, eps = self.cfg.sigma_data, self.cfg.sigma_min
        c_skip = sd**2 / ((sigma - eps) ** 2 + sd**2)
        c_out = sd * (sigma - eps) / torch.sqrt(sd**2 + sigma**2)
        c_in = 1.0 / torch.sqrt(sigma**2 + sd**2)
        return c_skip, c_out, c_in

    def denoise(self, x: torch.Tensor, sigma: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """f_theta(x, sigma | cond). ``sigma`` is (B,). The network sees c_noise = 250 log(sigma), the
        scaling of the consistency-models reference (1000 * 0.25 log sigma), which spreads the noise
        level over the range a sinusoidal step embedding resolves."""
        c_skip, c_out, c_in = (c.view(-1, *([1] * (x.dim() - 1))) for c in self.scalings(sigma))
        c_noise = 250.0 * torch.log(sigma)
        return c_skip * x + c_out * self.net(c_in * x, c_noise, cond)

    # -- training -----------------------------------------------------------------------------
    def num_scales(self, step: int) -> int:
        return curriculum_steps(step, self.total_steps, self.cfg.s0, self.cfg.s1)

    def _pick_indices(self, sigmas: torch.Tensor, batch: int, device: torch.device) -> torch.Tensor:
        n = sigmas.numel()  # indices n in 0..N-2 pair sigma_n with sigma_{n+1}
        if self.cfg.noise_sampling == "uniform":
            return torch.randint(0, n - 1, (batch,), device=device)
        # iCT: p(n) ∝ erf((log s_{n+1} - P_mean) / (sqrt 2 P_std)) - erf((log s_n - P_mean) / (sqrt 2 P_std))
        logs = torch.log(sigmas)
        cdf = torch.erf((logs - self.cfg.lognormal_mean) / (math.sqrt(2) * self.cfg.lognormal_std))
        probs = (cdf[1:] - cdf[:-1]).clamp_min(0)
        return torch.multinomial(probs.float(), batch, replacement=True).to(device)

    def loss(self, x0, cond, step=None):
        step = 0 if step is None else int(step)
        b = x0.shape[0]
        n_scales = self.num_scales(step)
        sigmas = karras_sigmas(n_scales, self.cfg.sigma_min, self.cfg.sigma_max, self.cfg.rho).to(x0.device)
        idx = self._pick_indices(sigmas, b, x0.device)
        s_lo = sigmas[idx].to(x0.dtype)  # sigma_n     (B,)
        s_hi = sigmas[idx + 1].to(x0.dtype)  # sigma_{n+1} (B,)
        z = torch.randn_like(x0)
        shape = (-1, *([1] * (x0.dim() - 1)))
        student = self.denoise(x0 + s_hi.view(shape) * z, s_hi, cond)
        with torch.no_grad():  # teacher theta- = stopgrad(theta), mu = 0
            teacher = self.denoise(x0 + s_lo.view(shape) * z, s_lo, cond)
        d = (student - teacher).flatten(1)  # whole sample vector per row
        c = self.cfg.huber_c if self.cfg.huber == "fixed" else 0.00054 * math.sqrt(d.shape[1])
        dist = torch.sqrt((d**2).sum(dim=1) + c**2) - c  # pseudo-Huber
        weight = 1.0 / (s_hi - s_lo)  # lambda(sigma_n)
        loss = (weight * dist).mean()
        return loss, {"num_scales": float(n_scales), "pseudo_huber": float(dist.detach().mean())}

    # -- sampling -----------------------------------------------------------------------------
    @torch.no_grad()
    def sample(self, cond, generator=None):
        k = self.cfg.sample_average
        if k == 1:
            return self._draw(cond, generator)
        draws = self._draw(cond.repeat_interleave(k, dim=0), generator)  # (B * K, T, D), row i's K draws adjacent
        return draws.reshape(cond.shape[0], k, *draws.shape[1:]).mean(dim=1)

    def _draw(self, cond, generator=None):
        b = cond.shape[0]
        full = lambda v: torch.full((b,), float(v), device=cond.device, dtype=cond.dtype)  # noqa: E731
        x = self.noise(b, cond, generator) * (self.cfg.sigma_max * self.cfg.sample_temperature)
        x0 = self.denoise(x, full(self.cfg.sigma_max), cond)
        x0 = self._clip(x0)
        # Multistep sampling (Song et al. 2023, Alg. 1): re-noise to sigma, denoise again.
        for sigma in sorted(self.cfg.sample_sigmas, reverse=True):
            noise = self.noise(b, cond, generator)
            x = x0 + math.sqrt(sigma**2 - self.cfg.sigma_min**2) * noise
            x0 = self._clip(self.denoise(x, full(sigma), cond))
        return x0

    def _clip(self, x: torch.Tensor) -> torch.Tensor:
        return x.clamp(-1, 1) if self.cfg.clip_sample else x
