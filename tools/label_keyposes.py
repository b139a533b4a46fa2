#!/usr/bin/env python
"""`python tools/label_keyposes.py ...` runs `bikc-label` (bikc/cli/label_keyposes.py): see its --help."""

from bikc.cli.label_keyposes import cli

if __name__ == "__main__":
    cli()
