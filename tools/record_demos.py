#!/usr/bin/env python
"""`python tools/record_demos.py ...` runs `bikc-record` (bikc/cli/record_demos.py): see its --help."""

from bikc.cli.record_demos import cli

if __name__ == "__main__":
    cli()
