#!/usr/bin/env python
"""`python tools/eval.py ...` runs `bikc-eval` (bikc/cli/eval.py): see its --help."""

from bikc.cli.eval import cli

if __name__ == "__main__":
    cli()
