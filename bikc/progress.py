"""Progress that reads well in a terminal and in a log file.

In a terminal, long work shows tqdm bars. When the stream a bar would draw on is not a terminal (CI,
``nohup``, a cluster job, ``make fit > log.txt``), a redrawn bar turns into hundreds of lines, so the
same progress comes as a log line every tenth of the way (and at least every ``min_seconds``) instead.
Training does the same through ``bikc.models.training.LogProgress``, a Lightning callback used in place
of Lightning's bar when stdout is not a terminal (kept there: this module imports no torch or Lightning,
so the data tools stay quick to start).
"""

from __future__ import annotations

import logging
import sys
import time
from typing import Any, TextIO

log = logging.getLogger("bikc")


def is_terminal(stream: TextIO | None) -> bool:
    try:
        return bool(stream is not None and stream.isatty())
    except (AttributeError, ValueError):  # a closed or replaced stream
        return False


def duration(seconds: float) -> str:
    seconds = int(round(seconds))
    if seconds < 60:
        return f"{seconds} s"
    if seconds < 3600:
        return f"{seconds // 60} min {seconds % 60:02d} s"
    return f"{seconds // 3600} h {seconds % 3600 // 60:02d} min"


class LogBar:
    """The part of tqdm's interface the tools use (``update``, ``set_postfix_str``, a context manager),
    written as log lines: at every tenth of ``total`` (at most one line per ``min_seconds``) and at the end."""

    def __init__(self, total: int | None, desc: str, unit: str = "it", min_seconds: float = 10.0,
                 logger: logging.Logger = log) -> None:
        self.total, self.desc, self.unit, self.min_seconds, self._log = total, desc, unit, min_seconds, logger
        self.n, self.postfix = 0, ""
        self.start = self._last = time.monotonic()
        self._next = self._step()

    def _step(self) -> float:
        return self.n + max(1, (self.total or 10) // 10)

    def update(self, n: int = 1) -> None:
        self.n += n
        now = time.monotonic()
        if self.total is not None and self.n >= self.total:
            return  # the closing line says it
        if self.n >= self._next and now - self._last >= self.min_seconds:
            self._emit(now)
            self._next = self._step()

    def set_postfix_str(self, s: str, refresh: bool = True) -> None:  # noqa: ARG002 - tqdm's signature
        self.postfix = s

    def _emit(self, now: float, done: bool = False) -> None:
        self._last = now
        elapsed = now - self.start
        rate = self.n / elapsed if elapsed > 0 else 0.0
        if self.total:
            where = f"{self.n}/{self.total} {self.unit} ({100 * self.n / self.total:.0f}%)"
            eta = "" if done or rate <= 0 else f", about {duration((self.total - self.n) / rate)} left"
        else:
            where, eta = f"{self.n} {self.unit}", ""
        extra = f", {self.postfix}" if self.postfix else ""
        self._log.info("%s: %s in %s (%.2f %s/s)%s%s", self.desc, where, duration(elapsed), rate, self.unit, eta, extra)

    def close(self) -> None:
        if self.n:
            self._emit(time.monotonic(), done=True)

    def __enter__(self) -> LogBar:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def progress_bar(total: int | None, desc: str, unit: str = "it", stream: TextIO | None = None, **kwargs: Any):
    """A tqdm bar on a terminal (``stream``, default stderr, where tqdm draws), else a :class:`LogBar`."""
    stream = sys.stderr if stream is None else stream
    if is_terminal(stream):
        from tqdm import tqdm

        return tqdm(total=total, desc=desc, unit=unit, file=stream, **kwargs)
    return LogBar(total, desc, unit)


class _DropTips(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        return "Tip:" not in record.getMessage()  # Lightning's advertisements for its cloud logger


def tidy_lightning_logging() -> None:
    """One line per Lightning message: where a tool has set up logging (a handler on the root logger),
    Lightning's own handlers, which print every message a second time, are removed, and its "Tip" lines
    are dropped."""
    if not logging.getLogger().handlers:
        return
    for name in ("lightning.pytorch", "lightning.fabric", "lightning"):
        lg = logging.getLogger(name)
        lg.handlers.clear()
        lg.propagate = True
    rank_zero = logging.getLogger("lightning.pytorch.utilities.rank_zero")
    if not any(isinstance(f, _DropTips) for f in rank_zero.filters):
        rank_zero.addFilter(_DropTips())
