#!/usr/bin/env python
"""`python tools/diagnose.py ...` runs `bikc-diagnose` (bikc/cli/diagnose.py): see its --help."""

from bikc.cli.diagnose import cli

if __name__ == "__main__":
    cli()
