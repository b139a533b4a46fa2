"""ALOHA / ACT-format HDF5 episodes to and from bikc episode shards.

The ALOHA layout, one file per episode:

* ``observations/qpos`` (T, 14), ``observations/qvel`` (T, 14), ``action`` (T, 14);
* ``observations/images/<camera>``: raw frames (T, H, W, 3) uint8, or JPEG-compressed frames as ALOHA's
  real recorder stores them: (T, L) uint8 rows, each one JPEG padded with zeros to the longest
  (root attribute ``compress`` true, optional ``compress_len``);
* root attribute ``sim`` (bool).

Images of any number of cameras are imported (the real rig has cam_high, cam_low, cam_left_wrist,
cam_right_wrist). A missing key or a wrong shape is a DataError naming the file and the key.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from bikc.data.shards import DataError, Episode, check_finite, decode_jpeg, encode_jpeg, resize_image
from bikc.robot import JOINTS

JOINT_DIM = JOINTS
EOI = b"\xff\xd9"  # JPEG end-of-image marker


def _h5py():
    import h5py

    return h5py


def natural_key(path: Path) -> list:
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", path.name)]


def find_episode_files(src: str | Path) -> list[Path]:
    src = Path(src)
    if src.is_file():
        return [src]
    if not src.is_dir():
        raise DataError(f"--src {src} does not exist")
    files = sorted([*src.glob("*.hdf5"), *src.glob("*.h5")], key=natural_key)
    if not files:
        raise DataError(f"--src {src} holds no .hdf5 or .h5 episode files")
    return files


def _dataset(f, path: Path, key: str):
    if key not in f:
        raise DataError(f"{path}: missing key '{key}' (an ALOHA episode needs observations/qpos, observations/qvel, action)")
    node = f[key]
    if not hasattr(node, "shape"):
        raise DataError(f"{path}: '{key}' is a group, expected a dataset")
    return node


def _strip_padding(row: np.ndarray) -> bytes:
    """One JPEG from a zero-padded row. The end marker cannot occur inside JPEG entropy-coded data
    (0xFF bytes are stuffed there), so the last one ends the image; ``compress_len`` is not needed (its
    camera order is the recorder's, which the file does not record)."""
    data = row.tobytes()
    end = data.rfind(EOI)
    if end < 0:
        raise DataError("a compressed frame has no JPEG end marker")
    return data[: end + 2]


def read_aloha_episode(path: str | Path, cameras: Sequence[str] | None = None, jpeg_quality: int = 90,
                       resize: Sequence[int] | None = None) -> Episode:
    """Read one ALOHA HDF5 episode into an Episode (frames kept as JPEG bytes); with ``resize``
    [height, width] every frame is scaled to that size (:func:`bikc.data.shards.resize_image`)."""
    h5py = _h5py()
    path = Path(path)
    try:
        f = h5py.File(path, "r")
    except OSError as err:
        raise DataError(f"{path}: cannot open as HDF5 ({err}); is the file complete?") from None
    with f:
        arrays: dict[str, np.ndarray] = {}
        for name, key in (("qpos", "observations/qpos"), ("qvel", "observations/qvel"), ("action", "action")):
            ds = _dataset(f, path, key)
            if ds.ndim != 2 or ds.shape[1] != JOINT_DIM:
                raise DataError(f"{path}: '{key}' has shape {ds.shape}, expected (T, {JOINT_DIM})")
            try:
                arrays[name] = np.asarray(ds[()], dtype=np.float32)
            except OSError as err:
                raise DataError(f"{path}: '{key}' cannot be read ({err}); the file may be truncated") from None
        T = arrays["qpos"].shape[0]
        check_finite({key: arrays[name] for name, key in (("qpos", "observations/qpos"), ("qvel", "observations/qvel"),
                                                          ("action", "action"))}, str(path))
        for name, arr in arrays.items():
            if arr.shape[0] != T:
                raise DataError(f"{path}: '{name}' has {arr.shape[0]} steps but observations/qpos has {T}")
        arrays["object_state"] = np.zeros((T, 0), dtype=np.float32)  # real recordings carry no object state

        group = f.get("observations/images")
        available = sorted(group.keys()) if group is not None else []
        chosen = list(cameras) if cameras else available
        missing = [c for c in chosen if c not in available]
        if missing:
            raise DataError(f"{path}: missing key 'observations/images/{missing[0]}' (cameras in the file: {available})")
        frames: dict[str, list[bytes]] = {}
        resolution = None
        for cam in chosen:
            key = f"observations/images/{cam}"
            ds = group[cam]
            if ds.shape[0] != T:
                raise DataError(f"{path}: '{key}' has {ds.shape[0]} frames but observations/qpos has {T} steps")
            data = np.asarray(ds[()])
            if data.ndim == 4 and data.shape[-1] == 3:
                try:  # raw frames: scaled before their only JPEG encoding
                    raw = [img if resize is None else resize_image(img, resize, f"'{key}'") for img in data.astype(np.uint8)]
                except DataError as err:
                    raise DataError(f"{path}: {err}") from None
                frames[cam] = [encode_jpeg(img, jpeg_quality) for img in raw]
                shape = raw[0].shape[:2] if raw else data.shape[1:3]
            elif data.ndim == 2 and data.dtype == np.uint8:
                try:
                    frames[cam] = [_strip_padding(data[t]) for t in range(T)]
                    shape = decode_jpeg(frames[cam][0]).shape[:2]
                except DataError as err:
                    raise DataError(f"{path}: '{key}': {err}") from None
            else:
                raise DataError(
                    f"{path}: '{key}' has shape {ds.shape} ({ds.dtype}); expected raw (T, H, W, 3) uint8 frames "
                    f"or JPEG-compressed (T, L) uint8 rows"
                )
            if resize is not None and tuple(shape) != tuple(resize):
                try:
                    frames[cam] = [encode_jpeg(resize_image(decode_jpeg(b), resize, f"'{key}'"), jpeg_quality)
                                   for b in frames[cam]]
                except DataError as err:
                    raise DataError(f"{path}: {err}") from None
                shape = tuple(resize)
            if resolution is None:
                resolution = [int(shape[0]), int(shape[1])]
        meta: dict[str, Any] = {
            "task": str(f.attrs.get("task", "aloha")),
            "seed": None,
            "fps": 50,
            "episode_len": T,
            "cameras": chosen,
            "resolution": resolution,
            "success": None,
            "sim": bool(f.attrs.get("sim", False)),
            "source": "aloha_hdf5",
            "source_file": path.name,
        }
    return Episode(key=f"aloha_{path.stem}", arrays=arrays, frames=frames, meta=meta)


def write_aloha_episode(ep: Episode, path: str | Path, compress: bool = False) -> Path:
    """Write an Episode as an ALOHA HDF5 file (raw frames, or JPEG rows padded as ALOHA stores them)."""
    h5py = _h5py()
    path = Path(path)
    tmp = path.with_name(path.name + ".partial")
    try:
        with h5py.File(tmp, "w") as f:
            f.attrs["sim"] = bool(ep.meta.get("sim", ep.meta.get("source") == "scripted"))
            f.attrs["compress"] = bool(compress)
            obs = f.create_group("observations")
            obs.create_dataset("qpos", data=ep.arrays["qpos"].astype(np.float64))
            obs.create_dataset("qvel", data=ep.arrays["qvel"].astype(np.float64))
            f.create_dataset("action", data=ep.arrays["action"].astype(np.float64))
            images = obs.create_group("images")
            lens = []
            for cam, blobs in ep.frames.items():
                if compress:
                    width = max(map(len, blobs))
                    rows = np.zeros((len(blobs), width), dtype=np.uint8)
                    for t, b in enumerate(blobs):
                        rows[t, : len(b)] = np.frombuffer(b, dtype=np.uint8)
                    images.create_dataset(cam, data=rows)
                    lens.append([len(b) for b in blobs])
                else:
                    images.create_dataset(cam, data=np.stack([decode_jpeg(b) for b in blobs]), chunks=True)
            if compress and lens:
                f.create_dataset("compress_len", data=np.asarray(lens, dtype=np.int64))
        tmp.replace(path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def import_aloha(
    src: str | Path,
    out: str | Path,
    cameras: Sequence[str] | None = None,
    episodes_per_shard: int = 10,
    overwrite: bool = False,
    advance=None,
    task: str | None = None,
    resize: Sequence[int] | None = None,
) -> dict[str, Any]:
    """Import every episode file under ``src`` into shards in ``out``. ``task`` names the task the
    episodes show (a simulated task such as ``transfer_cube``, whose keypose presets and evaluation then
    apply, ``aloha_real`` for the real rig, or a name of your own); without it, the files' own ``task``
    attribute or ``aloha``. ``resize`` [height, width] scales every frame (the real rig records 480x640;
    the paper trains on 120x160). On an error nothing this run wrote is left behind, and no manifest
    is written."""
    from bikc.data.imports import write_imported

    files = find_episode_files(src)
    return write_imported((read_aloha_episode(p, cameras, resize=resize) for p in files), out, source="aloha_hdf5", src=src,
                          episodes_per_shard=episodes_per_shard, overwrite=overwrite, task=task, advance=advance)


def export_aloha(folder: str | Path, out: str | Path, compress: bool = False, advance=None) -> list[Path]:
    """Write every episode of a bikc dataset as ``episode_<i>.hdf5`` in ``out`` (ACT / LeRobot layout)."""
    from bikc.data.shards import read_episodes

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    advance = advance or (lambda n: None)
    paths = []
    for i, ep in enumerate(read_episodes(folder)):
        paths.append(write_aloha_episode(ep, out / f"episode_{i}.hdf5", compress=compress))
        advance(1)
    return paths
