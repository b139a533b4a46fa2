"""Episode shards: webdataset tars, one sample per episode, plus a manifest with counts and checksums.

A sample holds, under the episode's key:

* ``qpos.npy``, ``qvel.npy``, ``action.npy``, ``object_state.npy``: low-dim arrays, lossless (.npy);
* ``contacts.npy`` (T, P) uint8 entity contact graph per step and ``stages.npy`` (T, S) uint8 stage
  predicates per step, where the source has them (the simulator does; real recordings do not);
* ``<camera>.jpgs``: the camera's frames, each JPEG-compressed, in one container (see ``pack_frames``);
* ``meta.json``: task, fps, cameras, resolution, seed, success, expert version, entity pairs, ...

A dataset folder holds ``shard-%06d.tar`` files and ``manifest.json``. Shards are written under a
temporary name and renamed when complete, and the manifest is written last, so an interrupted run never
leaves a shard or manifest that looks complete.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import struct
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from bikc.errors import BikcError
from bikc.files import atomic_write_text

FORMAT_VERSION = 1
MANIFEST = "manifest.json"
ARRAY_KEYS = ("qpos", "qvel", "action", "object_state", "contacts", "stages")
FRAMES_MAGIC = b"BKJP"


class DataError(BikcError):
    """A dataset folder, shard or episode is missing, corrupt or inconsistent."""


@dataclass
class Episode:
    """One demonstration: arrays over T steps, compressed frames per camera, metadata."""

    key: str
    arrays: dict[str, np.ndarray]
    frames: dict[str, list[bytes]] = field(default_factory=dict)  # camera -> T JPEG blobs
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def length(self) -> int:
        return int(self.arrays["qpos"].shape[0])

    def images(self, camera: str) -> np.ndarray:
        """Decode all frames of ``camera``: (T, H, W, 3) uint8 RGB."""
        return np.stack([decode_jpeg(b) for b in self.frames[camera]])


# -- frame codec --------------------------------------------------------------------------------
def encode_jpeg(rgb: np.ndarray, quality: int = 90) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(rgb[..., ::-1]), [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise DataError("JPEG encoding failed")
    return buf.tobytes()


def decode_jpeg(data: bytes) -> np.ndarray:
    import cv2

    img = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        raise DataError("a frame is not a valid JPEG image")
    return img[..., ::-1].copy()


def resize_image(rgb: np.ndarray, size: Sequence[int], what: str = "image") -> np.ndarray:
    """``rgb`` (H, W, 3) at ``size`` [height, width]: area-averaged when shrinking (as ALOHA pipelines
    downscale their 480x640 cameras), linear when enlarging. The import of a dataset and the policy
    server use this one function, so a deployed policy sees its frames exactly as it was trained on
    them. A different aspect ratio (more than 2%) is refused rather than distorted."""
    import cv2

    h, w = int(size[0]), int(size[1])
    if rgb.shape[:2] == (h, w):
        return rgb
    src_h, src_w = rgb.shape[:2]
    if abs((src_w / src_h) / (w / h) - 1) > 0.02:
        raise DataError(f"{what} is {src_h}x{src_w}, which does not scale to {h}x{w} (another aspect ratio); "
                        f"crop it to {w}:{h} first")
    inter = cv2.INTER_AREA if h < src_h else cv2.INTER_LINEAR
    return cv2.resize(np.ascontiguousarray(rgb), (w, h), interpolation=inter)


def pack_frames(frames: Sequence[bytes]) -> bytes:
    """Many JPEG blobs in one container: magic, count (uint32), lengths (uint32 each), data."""
    head = FRAMES_MAGIC + struct.pack("<I", len(frames)) + struct.pack(f"<{len(frames)}I", *map(len, frames))
    return head + b"".join(frames)


def unpack_frames(data: bytes, where: str = "") -> list[bytes]:
    if data[:4] != FRAMES_MAGIC:
        raise DataError(f"{where}: not a bikc frame container")
    (n,) = struct.unpack_from("<I", data, 4)
    lengths = struct.unpack_from(f"<{n}I", data, 8)
    out, pos = [], 8 + 4 * n
    for ln in lengths:
        out.append(data[pos : pos + ln])
        pos += ln
    if pos != len(data):
        raise DataError(f"{where}: frame container is truncated or has trailing bytes")
    return out


# -- sample codec -------------------------------------------------------------------------------
def _npy(arr: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.asarray(arr), allow_pickle=False)
    return buf.getvalue()


def _from_npy(data: bytes) -> np.ndarray:
    return np.load(io.BytesIO(data), allow_pickle=False)


def episode_to_sample(ep: Episode) -> dict[str, bytes | str]:
    sample: dict[str, bytes | str] = {"__key__": ep.key}
    for k, v in ep.arrays.items():
        sample[f"{k}.npy"] = _npy(v)
    for cam, frames in ep.frames.items():
        sample[f"{cam}.jpgs"] = pack_frames(frames)
    sample["meta.json"] = json.dumps(ep.meta, sort_keys=True).encode()
    return sample


def sample_to_episode(sample: dict[str, Any], where: str = "") -> Episode:
    key = sample.get("__key__", "?")
    if "meta.json" not in sample or "qpos.npy" not in sample:
        raise DataError(f"{where}: sample '{key}' lacks meta.json or qpos.npy")
    meta = json.loads(sample["meta.json"])
    arrays = {k[:-4]: _from_npy(v) for k, v in sample.items() if isinstance(k, str) and k.endswith(".npy")}
    frames = {k[:-5]: unpack_frames(v, f"{where} {key}") for k, v in sample.items() if isinstance(k, str) and k.endswith(".jpgs")}
    return Episode(key=key, arrays=arrays, frames=frames, meta=meta)


# -- shards -------------------------------------------------------------------------------------
def shard_name(index: int) -> str:
    return f"shard-{index:06d}.tar"


def sha256_file(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def check_finite(arrays: dict[str, np.ndarray], where: str) -> None:
    """Refuse NaN or inf in an episode's arrays, naming the array, the step and the column."""
    for name, arr in arrays.items():
        a = np.asarray(arr)
        if a.dtype.kind != "f" or np.isfinite(a).all():
            continue
        bad = np.argwhere(~np.isfinite(a))[0]
        step, col = int(bad[0]), (int(bad[1]) if len(bad) > 1 else None)
        value = a[tuple(bad)]
        raise DataError(f"{where}: '{name}' holds {value} at step {step}" + (f", column {col}" if col is not None else "")
                        + " (NaN or inf: nothing is trained on non-finite numbers; fix or drop this episode)")


def write_shard(path: str | Path, episodes: Sequence[Episode]) -> dict[str, Any]:
    """Write ``episodes`` to ``path`` atomically (temporary name, then rename); return its manifest row.
    Episodes with NaN or inf in their arrays are refused before anything is written."""
    import webdataset as wds

    path = Path(path)
    for ep in episodes:
        check_finite(ep.arrays, f"episode {ep.key}" + (f" (from {ep.meta['source_file']})" if ep.meta.get("source_file") else ""))
    tmp = path.with_name(path.name + ".partial")
    try:
        with open(tmp, "wb") as fh:
            writer = wds.TarWriter(fh)
            for ep in episodes:
                writer.write(episode_to_sample(ep))
            writer.close()
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return {
        "name": path.name,
        "episodes": len(episodes),
        "keys": [ep.key for ep in episodes],
        "seeds": [ep.meta.get("seed") for ep in episodes],
        "frames": int(sum(ep.length for ep in episodes)),
        "bytes": path.stat().st_size,
        "sha256": sha256_file(path),
    }


def _whole(src):
    return src


def read_shard(path: str | Path) -> Iterator[Episode]:
    import tarfile

    import webdataset as wds

    path = Path(path)
    if not path.is_file():
        raise DataError(f"shard not found: {path}")
    try:
        # One shard read whole: no node or worker splitting here (the DataModule splits episodes itself).
        ds = wds.WebDataset(str(path), shardshuffle=False, empty_check=False, nodesplitter=_whole, workersplitter=_whole)
        for sample in ds:
            yield sample_to_episode(sample, where=str(path))
    except (tarfile.TarError, OSError, ValueError) as err:
        raise DataError(f"shard {path} is corrupt or unreadable: {err}") from None


def read_manifest(folder: str | Path) -> dict[str, Any]:
    path = Path(folder) / MANIFEST
    if not path.is_file():
        raise DataError(
            f"{folder} has no {MANIFEST}: not a bikc dataset, or its recording did not finish "
            f"(rerun tools/record_demos.py with the same --out to resume)"
        )
    try:
        manifest = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise DataError(f"{path} is not valid JSON: {err}") from None
    shards = manifest.get("shards") if isinstance(manifest, dict) else None
    if not isinstance(shards, list) or not all(isinstance(r, dict) and {"name", "sha256", "keys"} <= set(r) for r in shards):
        raise DataError(f"{path} has no valid 'shards' list (each entry needs name, sha256 and keys): not a bikc "
                        f"manifest, or edited by hand; re-record the dataset or restore the file")
    return manifest


def write_manifest(folder: str | Path, manifest: dict[str, Any]) -> Path:
    return atomic_write_text(Path(folder) / MANIFEST, json.dumps(manifest, indent=2, sort_keys=True) + "\n")


def verify_dataset(folder: str | Path) -> dict[str, Any]:
    """Check every shard of the manifest exists with its recorded checksum; return the manifest."""
    folder = Path(folder)
    manifest = read_manifest(folder)
    for row in manifest.get("shards", []):
        path = folder / row["name"]
        if not path.is_file():
            raise DataError(f"{path} is listed in {folder / MANIFEST} but missing")
        if sha256_file(path) != row["sha256"]:
            raise DataError(f"{path} does not match its checksum in {folder / MANIFEST}: the file changed or is corrupt")
    return manifest


def read_episodes(folder: str | Path, verify: bool = True) -> Iterator[Episode]:
    """Every episode of a dataset folder, in manifest order."""
    folder = Path(folder)
    manifest = verify_dataset(folder) if verify else read_manifest(folder)
    for row in manifest["shards"]:
        yield from read_shard(folder / row["name"])
