"""One DataModule for both levels: demo shards + keypose sidecar -> the paper's per-timestep datasets.

* keypose dataset (paper Eq. T_keypose): for every t in [t_j, t_{j+1}): (o_t, k_j, k_{j+1}, m_{j+1});
* trajectory dataset (Eq. T_traj): for every t in [t_j, t_{j+1}): (o_{t-H_o+1..t}, k_{j+1}, a_t..a_{t+H_a-1})
  with actions at or past t_{j+1} replaced by a_{t_{j+1}-1}, so no chunk crosses a sub-stage boundary;
  flat policies (no keyposes) pad only past the episode end.

Episodes stream from the webdataset shards. Train and validation are split by episode (never by step).
Under DDP and with several loader workers every consumer (rank x worker) keeps a disjoint set of
episodes and yields the same number of samples an epoch, so ranks never wait on each other. Samples
are raw (unnormalized): normalization statistics are fitted on the training split here and stored in
the model, which normalizes its own inputs.
"""

from __future__ import annotations

import math
import random
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, IterableDataset, get_worker_info

from bikc.data.shards import DataError, Episode, decode_jpeg, read_manifest, read_shard, verify_dataset
from bikc.reach import reach_boundaries
from bikc.robot import JOINTS


@dataclass
class DataSpec:
    folder: str
    mode: Literal["trajectory", "keypose"] = "trajectory"
    labels: str | None = None  # sidecar name; None: no keyposes (flat policies)
    cameras: list[str] | None = None  # None: no images
    obs_horizon: int = 2
    horizon: int = 16
    use_object_state: bool = False
    val_episodes: int = 5  # held-out episodes (the last ones, in manifest order)
    batch_size: int = 64
    num_workers: int = 0
    shuffle_buffer: int = 2000
    seed: int = 0
    # trajectory samples: None = sub-stages bounded by the labelled keypose steps (the paper); a number =
    # bounded where Algorithm 1's reach test with this eps would switch on the demonstration itself
    switch_eps: float | None = None
    switch_pad: Literal["label", "reach"] = "reach"  # chunks padded at the switch or at the labelled step
    switch_joints: Literal["all", "arm"] = "all"  # the reach test's joints (with or without the grippers)


def sub_stage_fields(section: Any) -> dict[str, Any]:
    """DataSpec's sub-stage fields as a trajectory section sets them (trajectory.switch_eps, switch_pad, switch_joints)."""
    return {"switch_eps": section.switch_eps, "switch_pad": section.switch_pad, "switch_joints": section.switch_joints}


def episode_keys(folder: str | Path) -> list[str]:
    return [k for row in read_manifest(folder)["shards"] for k in row["keys"]]


def split_keys(keys: Sequence[str], val_episodes: int) -> tuple[list[str], list[str]]:
    if val_episodes >= len(keys):
        raise DataError(f"val_episodes={val_episodes} leaves no training episode out of {len(keys)}")
    n = len(keys) - val_episodes
    return list(keys[:n]), list(keys[n:])


def substage_index(steps: Sequence[int], length: int) -> tuple[np.ndarray, np.ndarray]:
    """For each t: j with t in [t_j, t_{j+1}) (the last step joins the last sub-stage) and the padding
    boundary b_t (t_{j+1}, or the episode length for the last sub-stage)."""
    steps = list(steps)
    j_of_t = np.zeros(length, dtype=np.int64)
    bound = np.zeros(length, dtype=np.int64)
    for j in range(len(steps) - 1):
        lo, hi = steps[j], steps[j + 1]
        last = j == len(steps) - 2
        j_of_t[lo : (length if last else hi)] = j
        bound[lo : (length if last else hi)] = length if last else hi
    return j_of_t, bound


def chunk_indices(t: int, horizon: int, boundary: int) -> np.ndarray:
    """Action indices t..t+H-1 with every index >= boundary replaced by boundary - 1."""
    return np.minimum(np.arange(t, t + horizon), boundary - 1)


def history_indices(t: int, obs_horizon: int) -> np.ndarray:
    return np.maximum(np.arange(t - obs_horizon + 1, t + 1), 0)


class EpisodeSamples:
    """Turns one episode (+ its keypose labels) into per-timestep samples."""

    def __init__(self, spec: DataSpec, labels: dict[str, Any] | None, index: dict[str, int] | None = None) -> None:
        self.spec = spec
        self.labels = labels
        self.index = index or {}  # episode key -> its position in the manifest (traceable samples)

    def state(self, ep: Episode) -> np.ndarray:
        parts = [ep.arrays["qpos"]]
        if self.spec.use_object_state:
            parts.append(ep.arrays["object_state"])
        return np.concatenate(parts, axis=1).astype(np.float32)

    def __call__(self, ep: Episode) -> Iterator[dict[str, Any]]:
        s = self.spec
        T = ep.length
        state = self.state(ep)
        actions = ep.arrays["action"].astype(np.float32)
        frames = {c: ep.frames[c] for c in (s.cameras or [])}
        for c in s.cameras or []:
            if c not in ep.frames:
                raise DataError(f"episode {ep.key} has no camera '{c}' (it has {sorted(ep.frames)})")
        if self.labels is not None:
            lab = self.labels.get(ep.key)
            if lab is None:
                raise DataError(f"episode {ep.key} has no keypose labels in the sidecar; relabel the dataset")
            kp = np.asarray(lab["keyposes"], dtype=np.float32)
            modes = np.asarray(lab["modes"], dtype=np.float32)
            steps = lab["steps"]
            if s.mode == "trajectory" and s.switch_eps is not None:
                switched = reach_boundaries(ep.arrays["qpos"].astype(np.float32), steps, kp, modes, s.switch_eps,
                                            s.switch_joints)
                j_of_t, bound = substage_index(switched, T)
                starts = np.asarray(switched)
                if s.switch_pad == "label":
                    # the target keypose switches where the reach test fires; chunks still run (and are
                    # padded) up to the labelled keypose step, so the generator keeps closing in on it
                    label_bound = [*steps[1:-1], T]
                    bound = np.asarray([label_bound[j] for j in j_of_t], dtype=np.int64)
            else:
                j_of_t, bound = substage_index(steps, T)
                starts = np.asarray(steps)
        else:
            j_of_t, bound, starts = np.zeros(T, dtype=np.int64), np.full(T, T), np.zeros(1, dtype=np.int64)
        # each frame decoded once per pass over the episode, though obs_horizon samples show it
        decoded: dict[str, list[np.ndarray | None]] = {c: [None] * T for c in frames}

        def frame(c: str, i: int) -> np.ndarray:
            if decoded[c][i] is None:
                decoded[c][i] = decode_jpeg(frames[c][i]).transpose(2, 0, 1)
            return decoded[c][i]

        for t in range(T):
            hist = history_indices(t, s.obs_horizon)
            sample: dict[str, Any] = {"state": state[hist], "t": t, "episode": self.index.get(ep.key, -1)}
            if frames:
                sample["images"] = {c: np.stack([frame(c, i) for i in hist]) for c in frames}
                for c in frames:  # frames before this history are not needed again
                    if hist[0] > 0:
                        decoded[c][hist[0] - 1] = None
            if self.labels is not None:
                j = j_of_t[t]
                sample["keypose_cur"] = kp[j]
                sample["keypose_next"] = kp[j + 1]
                sample["mode_next"] = modes[j + 1]
            if s.mode == "trajectory":
                sample["action"] = actions[chunk_indices(t, s.horizon, bound[t])]
                sample["stage_time"] = t - int(starts[j_of_t[t]])  # steps since this sub-stage began
            yield sample


def _consumer(split_ranks: bool = True) -> tuple[int, int]:
    """(index, count) of this consumer among all DDP ranks x loader workers (among the workers of this
    rank only, when ``split_ranks`` is false)."""
    rank, world = 0, 1
    if split_ranks and torch.distributed.is_available() and torch.distributed.is_initialized():
        rank, world = torch.distributed.get_rank(), torch.distributed.get_world_size()
    info = get_worker_info()
    wid, nw = (info.id, info.num_workers) if info is not None else (0, 1)
    return rank * nw + wid, world * nw


def _my_share(batches: int) -> int:
    """Of the first ``batches`` batches a rank's loader served, how many came from this loader worker (a
    DataLoader takes batches from its workers in turn)."""
    info = get_worker_info()
    wid, nw = (info.id, info.num_workers) if info is not None else (0, 1)
    return max(0, (batches - wid + nw - 1) // nw)


class EpisodeStream(IterableDataset):
    """Streams the chosen episodes from the shards, expands them into samples, shuffles in a buffer."""

    def __init__(self, spec: DataSpec, keys: Sequence[str], labels: dict | None, train: bool, samples_per_epoch: int) -> None:
        super().__init__()
        self.spec, self.keys, self.labels, self.train = spec, list(keys), labels, train
        self.samples_per_epoch = samples_per_epoch  # over all consumers
        self.epoch = 0
        # Training passes since the last set_epoch: Lightning never calls set_epoch on an iterable dataset,
        # and a persistent loader worker keeps its own copy, so each pass counts itself: the epoch a pass
        # shuffles for is epoch + passes - 1 (a new order every epoch, the same one in a resumed run).
        self._passes = 0
        self.skip_batches = 0  # on resume: batches of the first epoch already trained on (see BikcDataModule)
        self.batch_size = 1

    def set_epoch(self, epoch: int) -> None:
        self.epoch, self._passes = epoch, 0

    def _episodes(self, mine: set[str]) -> Iterator[Episode]:
        manifest = read_manifest(self.spec.folder)
        for row in manifest["shards"]:
            if mine.intersection(row["keys"]):
                for ep in read_shard(Path(self.spec.folder) / row["name"]):
                    if ep.key in mine:
                        yield ep

    def __iter__(self) -> Iterator[dict[str, Any]]:
        # Validation is not split over ranks: every rank evaluates all held-out episodes, so no rank
        # waits at the epoch-end metric sync for one that had nothing to validate (the means of
        # identical copies are the means).
        cid, n = _consumer(split_ranks=self.train)
        mine = set(self.keys[cid::n])
        quota = self.samples_per_epoch // n
        if self.train and not mine:
            raise DataError(
                f"{n} data consumers (DDP ranks x loader workers) but only {len(self.keys)} training episodes: "
                f"each consumer needs at least one; use fewer workers or devices, or more episodes"
            )
        expand = EpisodeSamples(self.spec, self.labels, {k: i for i, k in enumerate(episode_keys(self.spec.folder))})
        if not self.train:  # validation: one ordered pass over this consumer's episodes
            for ep in self._episodes(mine):
                yield from expand(ep)
            return
        self._passes += 1
        rng = random.Random(hash((self.spec.seed, self.epoch + self._passes - 1, cid)) & 0xFFFFFFFF)
        produced = 0
        skip, self.skip_batches = _my_share(self.skip_batches) * self.batch_size, 0  # resuming mid-epoch
        while produced < quota:
            buf: list[dict[str, Any]] = []
            for ep in self._episodes(mine):
                for sample in expand(ep):
                    buf.append(sample)
                    if len(buf) >= self.spec.shuffle_buffer:
                        sample = buf.pop(rng.randrange(len(buf)))
                        produced += 1
                        if produced > skip:
                            yield sample
                        if produced >= quota:
                            return
            rng.shuffle(buf)
            for sample in buf:
                produced += 1
                if produced > skip:
                    yield sample
                if produced >= quota:
                    return
            if not mine:
                return


class StateBatchStream(EpisodeStream):
    """The low-dim fast path (no cameras): every sample of this consumer's episodes is expanded once into
    stacked arrays, kept in memory (a 50-episode state dataset is ~25 MB), and served as whole shuffled
    batches, so per-sample dict collation does not bound training speed. Same episodes per consumer and
    the same number of batches an epoch as :class:`EpisodeStream`."""

    def __init__(self, *args: Any, batch_size: int, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.batch_size = batch_size
        self._cache: dict[tuple[int, int], dict[str, np.ndarray]] = {}

    def _arrays(self, cid: int, mine: set[str]) -> dict[str, np.ndarray]:
        key = (cid, len(mine))
        if key not in self._cache:
            expand = EpisodeSamples(self.spec, self.labels, {k: i for i, k in enumerate(episode_keys(self.spec.folder))})
            samples = [smp for ep in self._episodes(mine) for smp in expand(ep)]
            self._cache[key] = {k: np.stack([np.asarray(smp[k]) for smp in samples]) for k in samples[0]} if samples else {}
        return self._cache[key]

    def __iter__(self) -> Iterator[dict[str, Any]]:
        cid, n = _consumer(split_ranks=self.train)
        mine = set(self.keys[cid::n])
        if self.train and not mine:
            raise DataError(
                f"{n} data consumers (DDP ranks x loader workers) but only {len(self.keys)} training episodes: "
                f"each consumer needs at least one; use fewer workers or devices, or more episodes"
            )
        arrays = self._arrays(cid, mine)
        if not arrays:
            return
        total = len(next(iter(arrays.values())))
        if not self.train:
            for i in range(0, total, self.batch_size):
                yield {k: torch.as_tensor(v[i : i + self.batch_size]) for k, v in arrays.items()}
            return
        batches = (self.samples_per_epoch // n) // self.batch_size
        self._passes += 1
        rng = np.random.default_rng([self.spec.seed, self.epoch, cid, self._passes])
        order = np.concatenate([rng.permutation(total) for _ in range(math.ceil(batches * self.batch_size / total))])
        skip, self.skip_batches = _my_share(self.skip_batches), 0  # resuming mid-epoch: the batches already trained on
        for b in range(skip, batches):
            idx = np.sort(order[b * self.batch_size : (b + 1) * self.batch_size])
            yield {k: torch.as_tensor(v[idx]) for k, v in arrays.items()}


class BikcDataModule(L.LightningDataModule):
    """The DataModule shared by the keypose predictor and the trajectory generator."""

    def __init__(self, spec: DataSpec) -> None:
        super().__init__()
        self.spec = spec
        self.prepared = False
        self._resume_step = 0

    # Resuming at the same place in the data: a checkpoint records how many batches were trained on; a
    # resumed run starts that epoch's stream where the interrupted run was (the streams are deterministic
    # functions of the seed and the epoch), so it sees the same batches as an uninterrupted run.
    def state_dict(self) -> dict[str, Any]:
        trainer = getattr(self, "trainer", None)
        return {"global_step": int(trainer.global_step) if trainer is not None else 0}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self._resume_step = int(state.get("global_step", 0))

    # Lightning calls these.
    def prepare_data(self) -> None:
        verify_dataset(self.spec.folder)

    def setup(self, stage: str | None = None) -> None:
        if self.prepared:
            return
        from bikc.data.sidecar import read_sidecar

        s = self.spec
        self.train_keys, self.val_keys = split_keys(episode_keys(s.folder), s.val_episodes)
        self.labels = read_sidecar(s.folder, s.labels, check_dataset=True)["episodes"] if s.labels else None
        if s.mode == "keypose" and self.labels is None:
            raise DataError("the keypose predictor needs keypose labels: set the labels sidecar name")
        self.stats, lengths, meta = self.fit_statistics()
        self.train_samples = sum(lengths[k] for k in self.train_keys)
        self.val_samples = sum(lengths[k] for k in self.val_keys)
        self.meta = meta
        self.prepared = True

    def fit_statistics(self) -> tuple[dict[str, tuple[list[float], list[float]]], dict[str, int], dict[str, Any]]:
        """Min / max of state, actions and keyposes over the training episodes only."""
        train = set(self.train_keys)
        expand = EpisodeSamples(self.spec, None)
        acc: dict[str, list[np.ndarray]] = {"state": [], "action": []}
        lengths: dict[str, int] = {}
        meta: dict[str, Any] = {}
        manifest = read_manifest(self.spec.folder)
        for row in manifest["shards"]:
            for ep in read_shard(Path(self.spec.folder) / row["name"]):
                lengths[ep.key] = ep.length
                if ep.key not in train:
                    continue
                if self.spec.use_object_state and ep.arrays["object_state"].shape[-1] == 0:
                    raise DataError(
                        f"episode {ep.key} of {self.spec.folder} has no object state (imported robot or ALOHA data "
                        f"carry none), but the config asks for it: set keypose_predictor.use_object_state=false and "
                        f"trajectory.use_object_state=false, or train on the sim task's own recording")
                acc["state"].append(expand.state(ep))
                acc["action"].append(ep.arrays["action"])
                if not meta:
                    cams = self.spec.cameras or []
                    first = decode_jpeg(ep.frames[cams[0]][0]) if cams else None
                    meta = {"image_shape": list(first.shape[:2]) if first is not None else [0, 0]}
        stats = {}
        for k, arrs in acc.items():
            cat = np.concatenate(arrs)
            stats[k] = (cat.min(0).tolist(), cat.max(0).tolist())
        stats["keypose"] = (stats["state"][0][:JOINTS], stats["state"][1][:JOINTS])  # keyposes are qpos
        meta["state_dim"] = len(stats["state"][0])
        return stats, lengths, meta

    def _loader(self, keys: list[str], train: bool, samples: int) -> DataLoader:
        if not self.spec.cameras:  # low-dim: whole batches from memory
            if not hasattr(self, "_streams"):
                self._streams: dict[bool, StateBatchStream] = {}
            if train not in self._streams:  # kept across epochs, so the arrays are built once
                self._streams[train] = StateBatchStream(self.spec, keys, self.labels, train, samples, batch_size=self.spec.batch_size)
            ds = self._streams[train]
            return DataLoader(ds, batch_size=None, num_workers=self.spec.num_workers, persistent_workers=self.spec.num_workers > 0)
        ds = EpisodeStream(self.spec, keys, self.labels, train, samples)
        # Persistent workers: a worker's shard readers and decoders start once per fit, not once per epoch
        # (each pass still shuffles anew, see EpisodeStream._passes).
        return DataLoader(ds, batch_size=self.spec.batch_size, num_workers=self.spec.num_workers,
                          persistent_workers=self.spec.num_workers > 0, drop_last=train, pin_memory=torch.cuda.is_available())

    def train_dataloader(self) -> DataLoader:
        world = torch.distributed.get_world_size() if torch.distributed.is_available() and torch.distributed.is_initialized() else 1
        # every rank the same number of batches: round the epoch down to whole batches per rank
        per_rank = (self.train_samples // world) // self.spec.batch_size * self.spec.batch_size
        loader = self._loader(self.train_keys, True, max(per_rank, self.spec.batch_size) * world)
        if self._resume_step:
            per_epoch = max(per_rank, self.spec.batch_size) // self.spec.batch_size
            stream = loader.dataset
            stream.skip_batches = self._resume_step % per_epoch
            stream.batch_size = self.spec.batch_size
            stream._passes = self._resume_step // per_epoch  # the next pass is the epoch being resumed
            self._resume_step = 0
        return loader

    def val_dataloader(self) -> DataLoader:
        return self._loader(self.val_keys, False, self.val_samples)
