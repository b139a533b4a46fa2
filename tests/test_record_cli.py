from __future__ import annotations

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def record(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(REPO / "tools/record_demos.py"), *args], capture_output=True, text=True, timeout=300)


def test_unknown_task_lists_the_tasks(tmp_path):
    out = record("--task", "transfer", "--out", str(tmp_path / "x"))
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert "unknown task 'transfer'" in out.stderr and "insertion" in out.stderr and "transfer_cube" in out.stderr


def test_bad_camera_and_resolution(tmp_path):
    out = record("--task", "insertion", "--cameras", "top,cam_high", "--out", str(tmp_path / "x"))
    assert out.returncode == 2 and "unknown camera(s) ['cam_high']" in out.stderr
    out = record("--task", "insertion", "--resolution", "240by320", "--out", str(tmp_path / "x"))
    assert out.returncode == 2 and "HEIGHTxWIDTH" in out.stderr


def test_non_finite_or_negative_noise_is_refused(tmp_path):
    for flag, value in (("--dart", "inf"), ("--dart", "-0.01"), ("--noise", "nan")):
        out = record("--task", "insertion", flag, value, "--out", str(tmp_path / "x"))
        assert out.returncode == 2 and "Traceback" not in out.stderr, out.stderr
        assert "must be finite and >= 0" in out.stderr
    assert not (tmp_path / "x").exists()


def test_records_and_refuses_a_non_empty_folder(tmp_path):
    dest = tmp_path / "d"
    out = record("--task", "insertion", "--episodes", "1", "--cameras", "none", "--out", str(dest))
    assert out.returncode == 0, out.stderr
    assert "1 episodes in 1 shards" in out.stdout and "expert success" in out.stdout
    other = tmp_path / "other"
    other.mkdir()
    (other / "keep.txt").write_text("x")
    out = record("--task", "insertion", "--episodes", "1", "--cameras", "none", "--out", str(other))
    assert out.returncode == 2 and "is not empty" in out.stderr and (other / "keep.txt").exists()
