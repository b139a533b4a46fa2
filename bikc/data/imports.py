"""Writing episodes read from another format (ALOHA HDF5, LeRobot) into a bikc dataset folder."""

from __future__ import annotations

import re
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from bikc.data.shards import DataError, Episode

TASK_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")


def check_task_name(task: str | None) -> None:
    if task is not None and not TASK_NAME.fullmatch(task):
        raise DataError(f"--task '{task}': use letters, digits, '_', '-' or '.' (e.g. transfer_cube)")


def write_imported(episodes: Iterable[Episode], out: str | Path, *, source: str, src: str | Path, episodes_per_shard: int = 10,
                   overwrite: bool = False, task: str | None = None, advance: Callable[[int], Any] | None = None,
                   extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """Shards of ``episodes_per_shard`` episodes and a manifest in ``out``. ``task`` names the task the
    episodes show (a sim task, whose keypose presets and evaluation then apply, or a real one's name);
    without it the episodes' own, when they agree, else ``source``. On an error nothing this call wrote
    is left behind, and no manifest is written."""
    from bikc.data.record import check_out_dir
    from bikc.data.shards import FORMAT_VERSION, shard_name, write_manifest, write_shard

    check_task_name(task)
    out = Path(out)
    if check_out_dir(out, overwrite) is not None:
        raise DataError(f"--out {out} holds an unfinished recording; choose another folder or pass --overwrite")
    advance = advance or (lambda n: None)
    written: list[Path] = []
    rows: list[dict[str, Any]] = []
    tasks: set[str] = set()
    batch: list[Episode] = []

    def flush() -> None:
        cams = {tuple(ep.meta["cameras"]) for ep in batch} | {tuple(r["cameras"]) for r in rows}
        if len(cams) > 1:
            raise DataError(f"{src}: episodes have different cameras {sorted(cams)}; pass --cameras to pick common ones")
        path = out / shard_name(len(rows))
        row = write_shard(path, batch)
        row["cameras"] = list(batch[0].meta["cameras"])
        row["resolution"] = batch[0].meta.get("resolution")
        written.append(path)
        rows.append(row)
        batch.clear()

    try:
        out.mkdir(parents=True, exist_ok=True)
        for ep in episodes:
            if task is not None:
                ep.meta["task"] = task
            tasks.add(str(ep.meta.get("task")))
            batch.append(ep)
            advance(1)
            if len(batch) == episodes_per_shard:
                flush()
        if batch:
            flush()
        if not rows:
            raise DataError(f"{src} holds no episodes")
        manifest = {
            "format_version": FORMAT_VERSION,
            "task": task or (tasks.pop() if len(tasks) == 1 else source),
            "source": source,
            "src": str(Path(src).resolve()),
            "episodes": sum(r["episodes"] for r in rows),
            "frames": sum(r["frames"] for r in rows),
            "cameras": rows[0]["cameras"],
            "resolution": rows[0]["resolution"],
            "shards": rows,
            **(extra or {}),
        }
        write_manifest(out, manifest)
    except BaseException:
        for p in written:
            p.unlink(missing_ok=True)
        raise
    return manifest


def describe_import(manifest: dict[str, Any]) -> str:
    """One line on an imported dataset: episodes, task, steps (and fps), cameras and frame size."""
    fps = f" at {manifest['fps']:g} fps" if manifest.get("fps") else ""
    size = f" at {manifest['resolution'][0]}x{manifest['resolution'][1]}" if manifest.get("resolution") else ""
    return (f"{manifest['episodes']} episodes of task {manifest['task']} ({manifest['frames']} steps{fps}, "
            f"cameras {manifest['cameras']}{size})")
