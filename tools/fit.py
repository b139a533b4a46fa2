#!/usr/bin/env python
"""`python tools/fit.py ...` runs `bikc-fit` (bikc/cli/fit.py): see its --help."""

from bikc.cli.fit import cli

if __name__ == "__main__":
    cli()
