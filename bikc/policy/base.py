"""What every deployed policy shares: observation history, batching of model inputs, inference timing."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from bikc.robot import ARM_JOINT_IDX, JOINTS


@dataclass(frozen=True)
class ModelInputs:
    """What one LightningModule reads from an observation (from its saved hyper-parameters)."""

    obs_horizon: int
    use_object_state: bool
    cameras: tuple[str, ...]

    @classmethod
    def of(cls, module: torch.nn.Module) -> ModelInputs:
        sec = module.section  # its config section, validated when the module was built
        return cls(sec.obs_horizon, sec.use_object_state, tuple(module.hparams["obs_spec"].get("cameras") or ()))


class History:
    """The last ``H`` observations of every env of a batch; the first observation of an episode fills
    the whole window (as the training samples clamp history indices at t = 0)."""

    def __init__(self, horizon: int, use_object_state: bool, cameras: tuple[str, ...]) -> None:
        self.horizon, self.use_object_state, self.cameras = horizon, use_object_state, cameras
        self.state: np.ndarray | None = None  # (B, H, S)
        self.images: dict[str, np.ndarray] = {}  # camera -> (B, H, 3, h, w) uint8

    def reset(self) -> None:
        self.state, self.images = None, {}

    def push(self, obs: dict[str, Any]) -> None:
        parts = [obs["qpos"]] + ([obs["object_state"]] if self.use_object_state else [])
        state = np.concatenate(parts, axis=1).astype(np.float32)  # (B, S)
        imgs = {c: np.ascontiguousarray(obs["images"][c].transpose(0, 3, 1, 2)) for c in self.cameras}
        if self.state is None:
            self.state = np.repeat(state[:, None], self.horizon, axis=1)
            self.images = {c: np.repeat(v[:, None], self.horizon, axis=1) for c, v in imgs.items()}
            return
        self.state = np.concatenate([self.state[:, 1:], state[:, None]], axis=1)
        for c, v in imgs.items():
            self.images[c] = np.concatenate([self.images[c][:, 1:], v[:, None]], axis=1)

    def batch(self, rows: np.ndarray, inputs: ModelInputs, device: torch.device) -> dict[str, Any]:
        """Model inputs for the envs ``rows``, cut to the module's own history length and fields."""
        assert self.state is not None, "push an observation first"
        h = inputs.obs_horizon
        out: dict[str, Any] = {"state": torch.as_tensor(self.state[rows, -h:], device=device)}
        if inputs.cameras:
            out["images"] = {c: torch.as_tensor(self.images[c][rows, -h:], device=device) for c in inputs.cameras}
        return out


class PolicyBase:
    """Timing shared by the policies: each network call's wall time and the inference seconds per env."""

    device: torch.device

    def _start_log(self, n: int) -> None:
        self._calls_ms: list[float] = []
        self._env_s = np.zeros(n)

    def _new_rng(self) -> None:
        """The noise of the next batch of episodes (called by ``reset``). At the batch's first step,
        :meth:`_seed_from_episodes` re-seeds it from the policy's seed and the episodes' own seeds, so a
        rollout draws the same noise whichever worker process runs it and in whatever order (with
        ``evaluate.batch_size`` 1, its noise depends on its own seed only). Without episode seeds (a
        robot, the policy server) the batches draw from seed, seed + 1, ... as they come."""
        if not hasattr(self, "_base_seed"):
            self._base_seed = int(self.seed)
        self.rng = torch.Generator(device=self.device).manual_seed(self.seed)
        self.seed += 1
        self._rng_unseeded = True

    def _seed_from_episodes(self, obs: dict[str, Any]) -> None:
        if not getattr(self, "_rng_unseeded", False):
            return
        self._rng_unseeded = False
        seeds = obs.get("seed")
        seeds = np.asarray(seeds, dtype=np.int64).ravel() if seeds is not None else np.zeros(0, dtype=np.int64)
        if not seeds.size or (seeds < 0).any():
            return
        hi, lo = np.random.SeedSequence([self._base_seed, *map(int, seeds)]).generate_state(2, np.uint32)
        self.rng.manual_seed(((int(hi) << 32) | int(lo)) & ((1 << 63) - 1))

    def _timed(self, rows: np.ndarray, fn, *args, **kwargs):
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)
        tic = time.perf_counter()
        out = fn(*args, **kwargs)
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)
        ms = (time.perf_counter() - tic) * 1000.0
        self._calls_ms.append(ms)
        self._env_s[rows] += ms / 1000.0
        return out

    def _pop(self, active: np.ndarray) -> np.ndarray:
        """(n, 14): the next queued action of every active env (zeros for the inactive ones)."""
        out = np.zeros((len(self.queues), JOINTS), dtype=np.float32)
        for i in np.flatnonzero(active):
            out[i] = self.queues[i].popleft()
        return out

    def inference_log(self) -> tuple[list[float], np.ndarray]:
        return list(self._calls_ms), self._env_s.copy()


def smoothing_matrix(horizon: int, window: int) -> np.ndarray:
    """(H, H) S with ``S @ chunk`` the chunk smoothed along time by a local linear fit: each step is the
    least-squares line through the steps within ``window // 2`` of it (the chunk's own, truncated at its
    ends), evaluated there. Inside the chunk this is the centred moving average; at the ends the line keeps
    a ramp a ramp (a truncated mean would lead or lag it). ``window`` 1 gives the identity."""
    if int(window) != window or window < 1 or window % 2 == 0:
        raise ValueError(f"chunk smoothing needs an odd number of steps >= 1 (1: none), got {window}")
    h = int(window) // 2
    out = np.zeros((horizon, horizon))
    for t in range(horizon):
        idx = np.arange(max(0, t - h), min(horizon, t + h + 1))
        x = np.stack([np.ones(len(idx)), idx - t], axis=1)  # intercept at t, slope
        out[t, idx] = np.linalg.pinv(x)[0]  # the fitted line's value at t, as weights on the window's steps
    return out


def smooth_chunks(chunks: np.ndarray, matrix: np.ndarray | None) -> np.ndarray:
    """(b, H, 14) chunks with their arm joints smoothed along time by ``matrix`` (:func:`smoothing_matrix`);
    the grippers are left as generated (a grasp is a step, not noise). None: unchanged."""
    if matrix is None:
        return chunks
    out = chunks.copy()
    out[:, :, ARM_JOINT_IDX] = np.einsum("st,btj->bsj", matrix, chunks[:, :, ARM_JOINT_IDX]).astype(chunks.dtype)
    return out


def ensemble_action(past, t: int, m: float) -> np.ndarray:
    """ACT's temporal ensemble at step ``t``: the exp(-m i)-weighted mean (i = 0 the oldest) of what every
    chunk in ``past`` ((start step, chunk) pairs, oldest first) gives for step ``t``."""
    preds = [c[t - t0] for t0, c in past if 0 <= t - t0 < len(c)]
    w = np.exp(-m * np.arange(len(preds)))
    return (w[:, None] * np.stack(preds)).sum(0) / w.sum()


def one_env_batch(qpos: np.ndarray, t: int, object_state: np.ndarray | None = None,
                  images: dict[str, np.ndarray] | None = None, seed: int = -1) -> dict[str, Any]:
    """The batch a policy's ``act`` takes for one env at step ``t`` (as bikc's runner stacks it), from
    one observation: ``qpos`` (14,), ``object_state`` (D,) or None, ``images`` {camera: (H, W, 3)}."""
    return {"qpos": np.asarray(qpos, dtype=np.float32).reshape(1, -1),
            "object_state": np.asarray(object_state if object_state is not None else np.zeros(0), dtype=np.float32).reshape(1, -1),
            "images": {c: np.asarray(v)[None] for c, v in (images or {}).items()},
            "t": np.array([t]), "seed": np.array([seed]), "active": np.ones(1, dtype=bool)}


def history_for(*modules: torch.nn.Module) -> History:
    """One history long enough for every module; each module reads its own fields from it."""
    ins = [ModelInputs.of(m) for m in modules]
    cams = tuple(dict.fromkeys(c for i in ins for c in i.cameras))
    return History(max(i.obs_horizon for i in ins), any(i.use_object_state for i in ins), cams)


def check_state_layout(modules: list[torch.nn.Module]) -> None:
    """Modules that disagree on object state cannot share one history's state vector."""
    flags = {ModelInputs.of(m).use_object_state for m in modules}
    if len(flags) > 1:
        raise ValueError("the keypose predictor and the trajectory generator must agree on use_object_state")
