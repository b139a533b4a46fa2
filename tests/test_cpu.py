"""CPU sharing: torch thread counts, and the warning about other busy torch processes (real processes)."""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from bikc.cpu import available_cores, busy_torch_processes, set_threads, warn_if_cores_busy

BUSY_TORCH = "import torch, time\nx = torch.randn(200, 200)\nprint('ready', flush=True)\nt = time.time()\nwhile time.time() - t < 20:\n    x @ x\n"
BUSY_PLAIN = "import time\nprint('ready', flush=True)\nt = time.time()\nwhile time.time() - t < 20:\n    pass\n"


def start(code: str, tmp: Path) -> int:
    """A process outside this one's family (its parent shell exits, so it is re-parented): the warning
    leaves a tool's own workers alone, and a test's children would be that. Returns its pid."""
    script, ready = tmp / f"busy{len(list(tmp.iterdir()))}.py", tmp / f"ready{len(list(tmp.iterdir()))}"
    script.write_text(code.replace("print('ready', flush=True)", f"open({str(ready)!r}, 'w').close()"))
    out = subprocess.run(["sh", "-c", f"{sys.executable} {script} >/dev/null 2>&1 & echo $!"], capture_output=True, text=True)
    pid = int(out.stdout.strip())
    deadline = time.time() + 30
    while not ready.exists() and time.time() < deadline:
        time.sleep(0.1)
    time.sleep(0.3)
    return pid


def stop(pid: int) -> None:
    try:
        os.kill(pid, signal.SIGKILL)
    except ProcessLookupError:
        pass


@pytest.mark.skipif(not Path("/proc/self/stat").is_file(), reason="reads /proc")
def test_a_busy_torch_process_is_found_and_a_busy_plain_one_is_not(caplog, tmp_path):
    torch_pid, plain_pid = start(BUSY_TORCH, tmp_path), start(BUSY_PLAIN, tmp_path)
    try:
        busy = {pid: cmd for pid, _, cmd in busy_torch_processes(sample_s=1.0, min_cores=0.1)}
        assert torch_pid in busy and "busy0.py" in busy[torch_pid]
        assert plain_pid not in busy  # busy, but no torch loaded
        with caplog.at_level(logging.WARNING, logger="bikc"):
            warn_if_cores_busy()
        assert f"pid {torch_pid}" in caplog.text and "one after another" in caplog.text
    finally:
        stop(torch_pid)
        stop(plain_pid)
    time.sleep(0.5)
    assert torch_pid not in {pid for pid, _, _ in busy_torch_processes(sample_s=0.2)}


def test_set_threads():
    import torch

    before = torch.get_num_threads()
    try:
        assert set_threads(1) == 1 and torch.get_num_threads() == 1
        assert set_threads(None) == min(available_cores(), torch.get_num_threads())
    finally:
        torch.set_num_threads(before)
