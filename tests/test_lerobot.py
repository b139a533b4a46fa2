"""LeRobot datasets (v3.0 and v2.1) to and from bikc shards, with the real parquet and MP4 libraries."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from bikc.data.lerobot import export_lerobot, import_lerobot
from bikc.data.shards import DataError, decode_jpeg, read_episodes

REPO = Path(__file__).resolve().parents[1]


def _frames(ep, cam="top"):
    return np.stack([decode_jpeg(b) for b in ep.frames[cam]]).astype(np.float32)


@pytest.fixture(scope="module")
def exported(recorded_transfer, tmp_path_factory):
    """The session's 3 recorded episodes as a v3.0 dataset with 2 episodes per file and 2 files per chunk
    folder, and as a v3.0 dataset with one file per chunk folder (so 2 chunk folders)."""
    root = tmp_path_factory.mktemp("lerobot")
    many = export_lerobot(recorded_transfer, root / "per_file", episodes_per_file=2, chunks_size=2)
    chunks = export_lerobot(recorded_transfer, root / "per_chunk", episodes_per_file=2, chunks_size=1)
    return recorded_transfer, many, chunks


def test_v3_layout_several_episodes_per_file_and_files_per_chunk(exported):
    _, many, chunks = exported
    info = json.loads((many / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["total_episodes"] == 3 and info["total_frames"] == 1200
    assert info["features"]["observation.state"]["shape"] == [14] and info["features"]["observation.images.top"]["dtype"] == "video"
    assert sorted(p.relative_to(many).as_posix() for p in (many / "data").rglob("*.parquet")) == [
        "data/chunk-000/file-000.parquet", "data/chunk-000/file-001.parquet"]
    assert sorted(p.relative_to(chunks).as_posix() for p in (chunks / "videos").rglob("*.mp4")) == [
        "videos/observation.images.top/chunk-000/file-000.mp4", "videos/observation.images.top/chunk-001/file-000.mp4"]
    eps = pq.read_table(many / "meta" / "episodes" / "chunk-000" / "file-000.parquet").to_pylist()
    assert [(e["data/file_index"], e["videos/observation.images.top/from_timestamp"]) for e in eps] == [(0, 0.0), (0, 8.0), (1, 0.0)]
    assert [(e["dataset_from_index"], e["dataset_to_index"]) for e in eps] == [(0, 400), (400, 800), (800, 1200)]
    tasks = pq.read_table(many / "meta" / "tasks.parquet")
    assert tasks.column("task").to_pylist() == ["transfer_cube"] and tasks.column("task_index").to_pylist() == [0]
    assert b"pandas" in tasks.schema.metadata  # the task text is the frame's index, as LeRobot stores it


@pytest.mark.parametrize("layout", ["per_file", "per_chunk", "v2.1"])
def test_round_trip_bikc_lerobot_bikc(exported, tmp_path, layout):
    src, many, chunks = exported
    folder = {"per_file": many, "per_chunk": chunks}.get(layout) or export_lerobot(src, tmp_path / "v21", version="v2.1")
    manifest = import_lerobot(folder, tmp_path / "back", episodes_per_shard=2, task="transfer_cube")
    assert manifest["episodes"] == 3 and manifest["task"] == "transfer_cube" and manifest["fps"] == 50
    assert manifest["cameras"] == ["top"] and manifest["resolution"] == [48, 64]
    for a, b in zip(read_episodes(src), read_episodes(tmp_path / "back"), strict=True):
        for key in ("qpos", "qvel", "action", "object_state"):
            np.testing.assert_array_equal(a.arrays[key], b.arrays[key], err_msg=key)  # identical arrays
        fa, fb = _frames(a), _frames(b)
        assert fa.shape == fb.shape == (400, 48, 64, 3)
        err = np.abs(fa - fb).mean(axis=(1, 2, 3))
        assert err.max() < 5.0  # within the codecs' tolerance (JPEG, then H.264 at crf 18)
        # and aligned: the frames match their own steps better than steps a few frames off (a wrong seek
        # into a file holding several episodes would shift them)
        for shift in (1, 3):
            assert err[shift:-shift].mean() < np.abs(fb[shift:-shift] - fa[2 * shift:]).mean()
            assert err[shift:-shift].mean() < np.abs(fb[shift:-shift] - fa[: -2 * shift]).mean()
        assert b.meta["task_text"] == "transfer_cube" and b.meta["source"] == "lerobot"


def test_bad_datasets_are_clear_errors_and_leave_nothing(exported, tmp_path):
    import shutil

    _, many, _ = exported
    with pytest.raises(DataError, match=r"is not a LeRobot dataset: .*meta/info.json is missing"):
        import_lerobot(tmp_path, tmp_path / "out1")
    old = tmp_path / "old"
    shutil.copytree(many, old)
    info = json.loads((old / "meta" / "info.json").read_text())
    (old / "meta" / "info.json").write_text(json.dumps({**info, "codebase_version": "v1.6"}))
    with pytest.raises(DataError, match="codebase_version 'v1.6' is not one bikc reads"):
        import_lerobot(old, tmp_path / "out2")
    gone = tmp_path / "gone"
    shutil.copytree(many, gone)
    (gone / "videos" / "observation.images.top" / "chunk-000" / "file-001.mp4").unlink()
    with pytest.raises(DataError, match=r"video of camera 'top' missing: .*file-001.mp4"):
        import_lerobot(gone, tmp_path / "out3")
    assert not (tmp_path / "out3" / "manifest.json").exists() and not list((tmp_path / "out3").glob("shard-*"))
    with pytest.raises(DataError, match="has no camera 'cam_high'"):
        import_lerobot(many, tmp_path / "out4", cameras=["cam_high"])


def test_cli_import_and_export(recorded_transfer, tmp_path):
    tool = [sys.executable, str(REPO / "tools" / "import_lerobot.py")]
    out = subprocess.run([*tool, "--export", "--src", str(recorded_transfer), "--out", str(tmp_path / "lr")],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0 and "3 episodes -> LeRobot v3.0 dataset" in out.stdout, out.stderr
    out = subprocess.run([*tool, "--src", str(tmp_path / "lr"), "--out", str(tmp_path / "back"), "--task", "transfer_cube"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "3 episodes of task transfer_cube (1200 steps at 50 fps, cameras ['top'] at 48x64) from LeRobot v3.0" in out.stdout
    out = subprocess.run([*tool, "--src", str(tmp_path / "nothing"), "--out", str(tmp_path / "x")], capture_output=True, text=True)
    assert out.returncode == 2 and "is not a LeRobot dataset" in out.stderr and "Traceback" not in out.stderr
