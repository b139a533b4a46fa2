#!/usr/bin/env python
"""`python tools/import_lerobot.py ...` runs `bikc-import-lerobot` (bikc/cli/import_lerobot.py): see its --help."""

from bikc.cli.import_lerobot import cli

if __name__ == "__main__":
    cli()
