#!/usr/bin/env python
"""Print every registered component (built-ins and plugins) with its config fields and defaults."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import plugin_dirs, run_main  # noqa: E402


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--plugins", action="append", default=[], metavar="MODULE", help="extra plugin module to import")
    p.add_argument("--plugin-dir", action="append", default=[], metavar="DIR", help="extra plugin folder")
    args = p.parse_args()
    from bikc.plugins import load_plugins
    from bikc.registry import describe

    load_plugins(plugin_dirs(["plugins", *args.plugin_dir]), args.plugins)
    print(describe(), end="")
    return 0


if __name__ == "__main__":
    run_main(main)
