#!/usr/bin/env python
"""`python tools/serve.py ...` runs `bikc-serve` (bikc/cli/serve.py): see its --help."""

from bikc.cli.serve import cli

if __name__ == "__main__":
    cli()
