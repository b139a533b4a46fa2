#!/usr/bin/env python
"""`python tools/compare.py ...` runs `bikc-compare` (bikc/cli/compare.py): see its --help."""

from bikc.cli.compare import cli

if __name__ == "__main__":
    cli()
