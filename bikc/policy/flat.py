"""Flat policies (no keyposes): DP and CP execute chunks; ACT ensembles overlapping chunks in time."""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np
import torch

from bikc.policy.base import (
    ModelInputs,
    PolicyBase,
    check_state_layout,
    ensemble_action,
    history_for,
    smooth_chunks,
    smoothing_matrix,
)
from bikc.robot import JOINTS


class ChunkPolicy(PolicyBase):
    """Generate a chunk of H_a actions, execute the first ``n_action_steps``, generate again."""

    def __init__(self, generator: torch.nn.Module, n_action_steps: int = 8, seed: int = 0, device: str | torch.device = "cpu",
                 chunk_smoothing: int = 1) -> None:
        self.device = torch.device(device)
        self.generator = generator.to(self.device).eval()
        self.inputs = ModelInputs.of(generator)
        check_state_layout([generator])
        self.n_action_steps, self.seed = int(n_action_steps), int(seed)
        if not 1 <= self.n_action_steps <= generator.horizon:
            raise ValueError(f"n_action_steps must lie in [1, {generator.horizon}], got {n_action_steps}")
        self.history = history_for(generator)
        self.smoothing = None if chunk_smoothing == 1 else smoothing_matrix(generator.horizon, chunk_smoothing)  # evaluate.chunk_smoothing
        self.reset(0)

    def reset(self, n: int) -> None:
        self.n = n
        self.history.reset()
        self.queues: list[deque[np.ndarray]] = [deque() for _ in range(n)]
        self._new_rng()
        self._start_log(n)

    def _chunks(self, rows: np.ndarray, t: np.ndarray) -> np.ndarray:
        batch = self.history.batch(rows, self.inputs, self.device)
        batch["stage_time"] = torch.as_tensor(np.asarray(t)[rows], device=self.device)  # one sub-stage: the episode
        chunks = self._timed(rows, self.generator.predict_chunk, batch, generator=self.rng).cpu().numpy()  # (b, H_a, 14)
        return smooth_chunks(chunks, self.smoothing)

    def act(self, obs: dict[str, Any]) -> np.ndarray:
        self._seed_from_episodes(obs)
        active = np.asarray(obs.get("active", np.ones(self.n, dtype=bool)))
        self.history.push(obs)
        need = np.flatnonzero(active & np.array([not q for q in self.queues]))
        if need.size:
            for i, chunk in zip(need, self._chunks(need, np.asarray(obs["t"])), strict=True):
                self.queues[i].extend(chunk[: self.n_action_steps])
        return self._pop(active)


class TemporalEnsemblePolicy(ChunkPolicy):
    """ACT's temporal ensembling (Zhao et al. 2023, Sec. IV-C): query a chunk at every step and execute
    the weighted mean of every chunk's prediction for the current step, with weights exp(-m * i) where
    i = 0 is the oldest prediction (m = 0.01 in ACT)."""

    def __init__(self, generator: torch.nn.Module, m: float = 0.01, seed: int = 0, device: str | torch.device = "cpu",
                 chunk_smoothing: int = 1) -> None:
        self.m = float(m)
        super().__init__(generator, n_action_steps=1, seed=seed, device=device, chunk_smoothing=chunk_smoothing)

    def reset(self, n: int) -> None:
        super().reset(n)
        self.past: list[deque[tuple[int, np.ndarray]]] = [deque(maxlen=self.generator.horizon) for _ in range(n)]

    def act(self, obs: dict[str, Any]) -> np.ndarray:
        self._seed_from_episodes(obs)
        active = np.asarray(obs.get("active", np.ones(self.n, dtype=bool)))
        self.history.push(obs)
        rows = np.flatnonzero(active)
        out = np.zeros((self.n, JOINTS), dtype=np.float32)
        if not rows.size:
            return out
        t = np.asarray(obs["t"])
        for i, chunk in zip(rows, self._chunks(rows, t), strict=True):
            self.past[i].append((int(t[i]), chunk))
            out[i] = ensemble_action(self.past[i], int(t[i]), self.m)
        return out
