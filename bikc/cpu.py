"""CPU sharing: torch's thread count, and other torch processes that are busy on this machine.

Two torch jobs on a small CPU slow each other by far more than 2x (each runs a thread per core and they
thrash), so a training run says so when it starts beside another busy torch process.
"""

from __future__ import annotations

import logging
import os
import time
from pathlib import Path

log = logging.getLogger("bikc")


def set_threads(threads: int | None) -> int:
    """Set torch's intra-op threads (None: one per core this process may use); returns the number."""
    import torch

    n = int(threads) if threads else available_cores()
    torch.set_num_threads(max(1, n))
    return torch.get_num_threads()


def available_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def _family(pid: int) -> set[int]:
    """This process, its ancestors and its descendants (a tool and its own workers do not count)."""
    mine = {pid}
    p = pid
    while p > 1:
        try:
            p = int(Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            break
        mine.add(p)
    children: dict[int, list[int]] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                ppid = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, ValueError, IndexError):
                continue
            children.setdefault(ppid, []).append(int(d.name))
    todo = [pid]
    while todo:
        for c in children.get(todo.pop(), []):
            if c not in mine:
                mine.add(c)
                todo.append(c)
    return mine


def _cpu_ticks(pid: int) -> int | None:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return int(fields[11]) + int(fields[12])  # utime + stime
    except (OSError, ValueError, IndexError):
        return None


def _uses_torch(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/maps") as f:
            return any("libtorch" in line for line in f)
    except OSError:
        return False


def busy_torch_processes(sample_s: float = 0.5, min_cores: float = 0.5) -> list[tuple[int, float, str]]:
    """Other processes with torch loaded that used more than ``min_cores`` cores over ``sample_s``
    seconds: (pid, cores used, command line). Empty where /proc is not available."""
    if not Path("/proc/self/stat").is_file():
        return []
    family = _family(os.getpid())
    candidates = [int(d.name) for d in Path("/proc").iterdir() if d.name.isdigit() and int(d.name) not in family]
    before = {p: t for p in candidates if (t := _cpu_ticks(p)) is not None}
    time.sleep(sample_s)
    hz = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
    out = []
    for p, t0 in before.items():
        t1 = _cpu_ticks(p)
        if t1 is None:
            continue
        cores = (t1 - t0) / hz / sample_s
        if cores >= min_cores and _uses_torch(p):
            try:
                cmd = Path(f"/proc/{p}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace").strip()
            except OSError:
                cmd = "?"
            out.append((p, cores, cmd))
    return out


def warn_if_cores_busy() -> None:
    """Log a warning naming other busy torch processes (their training and this one slow each other)."""
    busy = busy_torch_processes()
    if busy:
        names = "; ".join(f"pid {p} ({c:.1f} cores): {cmd[:100]}" for p, c, cmd in busy)
        log.warning("another torch process is busy on this machine's %d cores: %s. Two trainings on the same cores "
                    "slow each other many times over; run them one after another (or set train.threads so that "
                    "their threads add up to the cores)", available_cores(), names)
