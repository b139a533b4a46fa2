"""LeRobot datasets (codebase versions v3.0 and v2.1) to and from bikc episode shards.

Read and written with the libraries LeRobot itself uses, pyarrow for the parquet tables and PyAV for the
videos, following LeRobot's published layout (the ``lerobot`` package pins an older torch than bikc's).

v3.0 (several episodes per file)::

    meta/info.json                     codebase_version, fps, features, path templates, chunks_size
    meta/tasks.parquet                 task text -> task_index
    meta/episodes/chunk-*/file-*.parquet   per episode: length, tasks, dataset_from/to_index, and for the
                                       data and every video key its chunk_index / file_index (videos also
                                       from_timestamp / to_timestamp inside the file)
    data/chunk-*/file-*.parquet        one row per frame: observation.state, action, timestamp,
                                       frame_index, episode_index, index, task_index
    videos/<video_key>/chunk-*/file-*.mp4

v2.1 (one file per episode): ``meta/episodes.jsonl`` and ``meta/tasks.jsonl`` instead of the parquet
metadata, ``data/chunk-XXX/episode_XXXXXX.parquet`` and ``videos/chunk-XXX/<video_key>/episode_XXXXXX.mp4``.

Mapping: ``observation.state`` -> qpos, ``action`` -> action, ``observation.velocity`` -> qvel (zeros
when absent), ``observation.environment_state`` -> object state (empty when absent), every
``observation.images.<camera>`` video (or image) feature -> frames of ``<camera>``; the task text of
each episode is kept in its metadata (``task_text``), the dataset's ``fps`` too.
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Sequence
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from bikc.data.shards import DataError, Episode, check_finite, decode_jpeg, encode_jpeg
from bikc.envs.aloha import FPS
from bikc.robot import JOINTS

VERSIONS = ("v3.0", "v2.1")
IMAGE_PREFIX = "observation.images."
V3_DATA = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
V3_VIDEO = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
V3_EPISODES = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
V21_DATA = "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"
V21_VIDEO = "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4"


def _pq():
    import pyarrow.parquet as pq

    return pq


def read_info(src: str | Path) -> dict[str, Any]:
    src = Path(src)
    path = src / "meta" / "info.json"
    if not path.is_file():
        raise DataError(f"{src} is not a LeRobot dataset: {path} is missing (a local dataset folder holds meta/info.json, "
                        f"data/ and videos/)")
    try:
        info = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise DataError(f"{path}: not valid JSON ({err})") from None
    version = info.get("codebase_version")
    if version not in VERSIONS:
        raise DataError(f"{path}: codebase_version '{version}' is not one bikc reads ({', '.join(VERSIONS)}); "
                        f"convert the dataset with LeRobot's converter first")
    for key in ("fps", "features"):
        if key not in info:
            raise DataError(f"{path}: missing key '{key}'")
    return info


def _cameras(info: dict[str, Any], cameras: Sequence[str] | None) -> list[tuple[str, str]]:
    """(video_key, camera) pairs to import."""
    keys = {k[len(IMAGE_PREFIX):]: k for k, v in info["features"].items()
            if k.startswith(IMAGE_PREFIX) and v.get("dtype") in ("video", "image")}
    if cameras:
        missing = [c for c in cameras if c not in keys]
        if missing:
            raise DataError(f"the dataset has no camera '{missing[0]}' (it has {sorted(keys)})")
        return [(keys[c], c) for c in cameras]
    return [(keys[c], c) for c in sorted(keys)]


def _episode_rows(src: Path, info: dict[str, Any]) -> list[dict[str, Any]]:
    if info["codebase_version"] == "v2.1":
        path = src / "meta" / "episodes.jsonl"
        if not path.is_file():
            raise DataError(f"{path} is missing (v2.1 datasets list their episodes there)")
        rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
        return sorted(rows, key=lambda r: r["episode_index"])
    files = sorted((src / "meta" / "episodes").glob("chunk-*/file-*.parquet"))
    if not files:
        raise DataError(f"{src / 'meta' / 'episodes'} holds no chunk-*/file-*.parquet (the v3.0 episode metadata)")
    rows = [r for f in files for r in _pq().read_table(f).to_pylist()]
    return sorted(rows, key=lambda r: r["episode_index"])


def _column(table, name: str, path: Path, steps: int, dim: int | None = None) -> np.ndarray:
    if name not in table.column_names:
        raise DataError(f"{path}: no column '{name}'")
    arr = np.asarray(table.column(name).to_pylist(), dtype=np.float32)
    arr = arr.reshape(steps, -1)
    if dim is not None and arr.shape[1] != dim:
        raise DataError(f"{path}: '{name}' has {arr.shape[1]} values a step; bikc's ALOHA layout needs {dim} "
                        f"(6 joints and the gripper per arm)")
    return arr


def _decode_frames(path: Path, start_s: float, count: int, fps: float, camera: str) -> list[np.ndarray]:
    """``count`` frames from ``start_s`` seconds into the video at ``path`` (RGB uint8)."""
    import av

    if not path.is_file():
        raise DataError(f"video of camera '{camera}' missing: {path}")
    out: list[np.ndarray] = []
    try:
        with av.open(str(path)) as container:
            stream = container.streams.video[0]
            if start_s > 0 and stream.time_base is not None:
                container.seek(int(start_s / stream.time_base), stream=stream, backward=True, any_frame=False)
            half = 0.5 / fps
            for frame in container.decode(stream):
                t = float(frame.pts * stream.time_base) if frame.pts is not None else len(out) / fps
                if t < start_s - half:
                    continue
                out.append(frame.to_ndarray(format="rgb24"))
                if len(out) == count:
                    break
    except av.error.FFmpegError as err:
        raise DataError(f"{path}: cannot decode ({err})") from None
    if len(out) != count:
        raise DataError(f"{path}: camera '{camera}' has {len(out)} frames from {start_s:.3f} s, the episode needs {count}")
    return out


def read_lerobot(src: str | Path, cameras: Sequence[str] | None = None, jpeg_quality: int = 90) -> Iterator[Episode]:
    """Every episode of a local LeRobot dataset folder, as bikc Episodes (frames JPEG-compressed)."""
    src = Path(src)
    info = read_info(src)
    version, fps = info["codebase_version"], float(info["fps"])
    cams = _cameras(info, cameras)
    chunks_size = int(info.get("chunks_size", 1000))
    loaded: tuple[Path | None, Any, np.ndarray | None] = (None, None, None)  # one data file in memory at a time
    for row in _episode_rows(src, info):
        e = int(row["episode_index"])
        length = int(row["length"])
        if version == "v3.0":
            data = src / V3_DATA.format(chunk_index=int(row["data/chunk_index"]), file_index=int(row["data/file_index"]))
        else:
            data = src / V21_DATA.format(episode_chunk=e // chunks_size, episode_index=e)
        if not data.is_file():
            raise DataError(f"episode {e}: data file missing: {data}")
        if loaded[0] != data:
            table = _pq().read_table(data)
            loaded = (data, table, table.column("episode_index").to_numpy())
        _, table, index = loaded
        part = table.filter(index == e)
        if part.num_rows != length:
            raise DataError(f"{data}: episode {e} has {part.num_rows} rows, its metadata says {length}")
        arrays = {"qpos": _column(part, "observation.state", data, length, JOINTS),
                  "action": _column(part, "action", data, length, JOINTS)}
        arrays["qvel"] = (_column(part, "observation.velocity", data, length, JOINTS) if "observation.velocity" in part.column_names
                          else np.zeros((length, JOINTS), np.float32))
        arrays["object_state"] = (_column(part, "observation.environment_state", data, length)
                                  if "observation.environment_state" in part.column_names else np.zeros((length, 0), np.float32))
        check_finite(arrays, f"{data} (episode {e})")
        frames: dict[str, list[bytes]] = {}
        resolution = None
        for key, cam in cams:
            if info["features"][key].get("dtype") != "video":
                raise DataError(f"camera '{cam}' is stored as images in the parquet files; bikc reads video features")
            if version == "v3.0":
                video = src / V3_VIDEO.format(video_key=key, chunk_index=int(row[f"videos/{key}/chunk_index"]),
                                              file_index=int(row[f"videos/{key}/file_index"]))
                start = float(row[f"videos/{key}/from_timestamp"])
            else:
                video, start = src / V21_VIDEO.format(episode_chunk=e // chunks_size, video_key=key, episode_index=e), 0.0
            imgs = _decode_frames(video, start, length, fps, cam)
            frames[cam] = [encode_jpeg(img, jpeg_quality) for img in imgs]
            resolution = resolution or [int(imgs[0].shape[0]), int(imgs[0].shape[1])]
        tasks = row.get("tasks") or []
        meta = {"task": None, "task_text": tasks[0] if tasks else None, "seed": None, "fps": fps, "episode_len": length,
                "cameras": [c for _, c in cams], "resolution": resolution, "success": None, "source": "lerobot",
                "source_file": str(data.relative_to(src)), "lerobot_episode": e}
        yield Episode(key=f"lerobot_{e:06d}", arrays=arrays, frames=frames, meta=meta)


def import_lerobot(src: str | Path, out: str | Path, cameras: Sequence[str] | None = None, episodes_per_shard: int = 10,
                   overwrite: bool = False, task: str | None = None, advance=None) -> dict[str, Any]:
    """A local LeRobot dataset folder into bikc shards in ``out`` (nothing left behind on an error)."""
    from bikc.data.imports import write_imported

    info = read_info(src)
    return write_imported(read_lerobot(src, cameras), out, source="lerobot", src=src, episodes_per_shard=episodes_per_shard,
                          overwrite=overwrite, task=task, advance=advance,
                          extra={"fps": float(info["fps"]), "lerobot_version": info["codebase_version"]})


# -- export ---------------------------------------------------------------------------------------
def _encode_video(path: Path, frames: list[np.ndarray], fps: float, codec: str) -> None:
    import av

    path.parent.mkdir(parents=True, exist_ok=True)
    h, w = frames[0].shape[:2]
    with av.open(str(path), "w") as container:
        stream = container.add_stream(codec, rate=Fraction(fps).limit_denominator(1000))
        stream.width, stream.height, stream.pix_fmt = w, h, "yuv420p"
        stream.time_base = Fraction(1, int(round(fps)))
        if codec in ("h264", "libx264"):
            stream.options = {"crf": "18", "g": "2"}  # near-lossless, a keyframe every 2 frames: exact seeks
        for i, img in enumerate(frames):
            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(img), format="rgb24")
            frame.pts = i
            for packet in stream.encode(frame):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)


def _stats(values: np.ndarray) -> dict[str, Any]:
    v = values.astype(np.float64)
    return {"min": v.min(0).tolist(), "max": v.max(0).tolist(), "mean": v.mean(0).tolist(), "std": v.std(0).tolist(),
            "count": [int(len(v))]}


def _write_table(path: Path, columns: dict[str, Any], index_column: str | None = None) -> None:
    import pyarrow as pa

    path.parent.mkdir(parents=True, exist_ok=True)
    table = pa.table(columns)
    if index_column:  # as pandas writes a frame indexed by this column (how LeRobot stores tasks)
        meta = {"index_columns": [index_column], "column_indexes": [],
                "columns": [{"name": n, "field_name": n, "pandas_type": "unicode" if n == index_column else "int64",
                             "numpy_type": "object" if n == index_column else "int64", "metadata": None} for n in columns]}
        table = table.replace_schema_metadata({b"pandas": json.dumps(meta).encode()})
    _pq().write_table(table, path)


def export_lerobot(folder: str | Path, out: str | Path, version: str = "v3.0", episodes_per_file: int = 50,
                   chunks_size: int = 1000, codec: str = "h264", robot_type: str = "aloha", advance=None) -> Path:
    """A bikc dataset as a LeRobot dataset in ``out`` (v3.0 by default, or v2.1); written into a temporary
    folder and renamed at the end, so a failed export leaves nothing that looks like a dataset."""
    import shutil

    import pyarrow as pa

    from bikc.data.shards import read_episodes, read_manifest

    if version not in VERSIONS:
        raise DataError(f"--version {version}: bikc writes {', '.join(VERSIONS)}")
    if episodes_per_file < 1 or chunks_size < 1:
        raise DataError("episodes_per_file and chunks_size must be >= 1")
    out = Path(out)
    if out.exists() and any(out.iterdir()):
        raise DataError(f"--out {out} is not empty; choose an empty folder")
    manifest = read_manifest(folder)
    advance = advance or (lambda n: None)
    tmp = out.with_name(f".{out.name}.partial")
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        tasks: dict[str, int] = {}
        features: dict[str, Any] = {}
        ep_rows: list[dict[str, Any]] = []
        state_all, action_all, qvel_all = [], [], []
        pending: list[Episode] = []
        fps = float(FPS)
        index = 0
        chunk = file = 0

        def write_file(eps: list[Episode]) -> None:
            nonlocal index
            cols: dict[str, list] = {k: [] for k in ("observation.state", "action", "observation.velocity", "timestamp",
                                                     "frame_index", "episode_index", "index", "task_index")}
            env_state = eps[0].arrays["object_state"].shape[1] > 0
            if env_state:
                cols["observation.environment_state"] = []
            videos: dict[str, list[np.ndarray]] = {c: [] for c in eps[0].frames}
            for ep in eps:
                e = len(ep_rows)
                text = ep.meta.get("task_text") or str(ep.meta.get("task") or manifest.get("task") or "task")
                t_index = tasks.setdefault(text, len(tasks))
                T = ep.length
                row: dict[str, Any] = {"episode_index": e, "tasks": [text], "length": T, "dataset_from_index": index,
                                       "dataset_to_index": index + T}
                cols["observation.state"] += ep.arrays["qpos"].astype(np.float32).tolist()
                cols["action"] += ep.arrays["action"].astype(np.float32).tolist()
                cols["observation.velocity"] += ep.arrays["qvel"].astype(np.float32).tolist()
                if env_state:
                    cols["observation.environment_state"] += ep.arrays["object_state"].astype(np.float32).tolist()
                cols["timestamp"] += [i / fps for i in range(T)]
                cols["frame_index"] += list(range(T))
                cols["episode_index"] += [e] * T
                cols["index"] += list(range(index, index + T))
                cols["task_index"] += [t_index] * T
                index += T
                row.update({"data/chunk_index": chunk, "data/file_index": file})
                for cam, blobs in ep.frames.items():
                    key = IMAGE_PREFIX + cam
                    start = len(videos[cam])
                    videos[cam] += [decode_jpeg(b) for b in blobs]
                    if key not in features:
                        h, w = videos[cam][0].shape[:2]
                        features[key] = {"dtype": "video", "shape": [h, w, 3], "names": ["height", "width", "channels"],
                                         "info": {"video.fps": fps, "video.height": h, "video.width": w, "video.codec": codec,
                                                  "video.pix_fmt": "yuv420p", "video.is_depth_map": False, "has_audio": False}}
                    row.update({f"videos/{key}/chunk_index": chunk, f"videos/{key}/file_index": file,
                                f"videos/{key}/from_timestamp": start / fps, f"videos/{key}/to_timestamp": (start + T) / fps})
                    if version == "v2.1":  # one video per episode
                        _encode_video(tmp / V21_VIDEO.format(episode_chunk=e // chunks_size, video_key=key, episode_index=e),
                                      videos[cam][start:], fps, codec)
                ep_rows.append(row)
                state_all.append(ep.arrays["qpos"])
                action_all.append(ep.arrays["action"])
                qvel_all.append(ep.arrays["qvel"])
                advance(1)
            lists = {k: pa.array(v, type=pa.list_(pa.float32(), len(v[0]))) for k, v in cols.items()
                     if k.startswith(("observation.", "action"))}
            table = {**lists, "timestamp": pa.array(cols["timestamp"], pa.float32()),
                     **{k: pa.array(cols[k], pa.int64()) for k in ("frame_index", "episode_index", "index", "task_index")}}
            if version == "v3.0":
                _write_table(tmp / V3_DATA.format(chunk_index=chunk, file_index=file), table)
                for cam, imgs in videos.items():
                    _encode_video(tmp / V3_VIDEO.format(video_key=IMAGE_PREFIX + cam, chunk_index=chunk, file_index=file),
                                  imgs, fps, codec)
            else:  # one parquet per episode
                starts = np.cumsum([0] + [ep.length for ep in eps])
                first = len(ep_rows) - len(eps)
                for k in range(len(eps)):
                    sl = slice(int(starts[k]), int(starts[k + 1]))
                    e = first + k
                    part = {name: col[sl] for name, col in table.items()}
                    _write_table(tmp / V21_DATA.format(episode_chunk=e // chunks_size, episode_index=e), part)
            for name, arr in lists.items():
                if name not in features:
                    features[name] = {"dtype": "float32", "shape": [len(arr[0])], "names": None}

        for ep in read_episodes(folder):
            fps = float(ep.meta.get("fps") or FPS)
            pending.append(ep)
            if len(pending) == episodes_per_file:
                write_file(pending)
                pending = []
                file += 1
                if file == chunks_size:
                    chunk, file = chunk + 1, 0
        if pending:
            write_file(pending)
        if not ep_rows:
            raise DataError(f"{folder} holds no episodes")
        has_video = any(k.startswith(IMAGE_PREFIX) for k in features)
        for name in ("timestamp",):
            features[name] = {"dtype": "float32", "shape": [1], "names": None}
        for name in ("frame_index", "episode_index", "index", "task_index"):
            features[name] = {"dtype": "int64", "shape": [1], "names": None}
        info = {"codebase_version": version, "robot_type": robot_type, "total_episodes": len(ep_rows), "total_frames": index,
                "total_tasks": len(tasks), "chunks_size": chunks_size, "fps": fps, "splits": {"train": f"0:{len(ep_rows)}"},
                "data_path": V3_DATA if version == "v3.0" else V21_DATA,
                "video_path": (V3_VIDEO if version == "v3.0" else V21_VIDEO) if has_video else None,
                "features": features, "source": f"bikc dataset {Path(folder).resolve()}"}
        if version == "v3.0":
            info.update({"data_files_size_in_mb": 100, "video_files_size_in_mb": 500})
            names = list(ep_rows[0])
            _write_table(tmp / V3_EPISODES.format(chunk_index=0, file_index=0),
                         {n: [r[n] for r in ep_rows] for n in names})
            _write_table(tmp / "meta" / "tasks.parquet", {"task_index": list(tasks.values()), "task": list(tasks)},
                         index_column="task")
        else:
            (tmp / "meta").mkdir(parents=True, exist_ok=True)
            (tmp / "meta" / "episodes.jsonl").write_text(
                "".join(json.dumps({"episode_index": r["episode_index"], "tasks": r["tasks"], "length": r["length"]}) + "\n"
                        for r in ep_rows))
            (tmp / "meta" / "tasks.jsonl").write_text("".join(json.dumps({"task_index": i, "task": t}) + "\n" for t, i in tasks.items()))
        stats = {"observation.state": _stats(np.concatenate(state_all)), "action": _stats(np.concatenate(action_all)),
                 "observation.velocity": _stats(np.concatenate(qvel_all))}
        (tmp / "meta" / "info.json").write_text(json.dumps(info, indent=4) + "\n")
        (tmp / "meta" / "stats.json").write_text(json.dumps(stats, indent=4) + "\n")
        if out.exists():
            out.rmdir()
        tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out
