"""Shared start-up of the command-line tools: logging, plugin loading, one-line errors."""

from __future__ import annotations

import logging
import sys
from collections.abc import Callable, Iterable
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]  # the source checkout (configs/, plugins/)


def setup_logging(verbose: bool = False) -> None:
    logging.basicConfig(
        level=logging.DEBUG if verbose else logging.INFO,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        datefmt="%H:%M:%S",
    )


def plugin_dirs(configured: Iterable[str] | None = None) -> list[Path]:
    """Configured plugin folders (relative to the working directory; without a config: ``plugins/`` of the
    working directory when there is one), then the repository's own."""
    from bikc.plugins import plugin_dirs as dirs

    if configured is None:
        configured = ["plugins"] if Path("plugins").is_dir() else []
    return dirs(configured)


def console_script(main: Callable[[], int | None]) -> Callable[[], None]:
    """A tool's console-script entry point: ``main`` run by :func:`run_main`."""

    def cli() -> None:
        run_main(main)

    cli.__doc__ = "The console script's entry point."
    return cli


def run_main(main: Callable[[], int | None]) -> None:
    """Run ``main``; a user error (BikcError) prints one line and exits 2, without a traceback."""
    from bikc.errors import BikcError

    try:
        sys.exit(main() or 0)
    except BikcError as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        sys.exit(130)
