#!/usr/bin/env python
"""`python tools/check_expert.py ...` runs `bikc-check-expert` (bikc/cli/check_expert.py): see its --help."""

from bikc.cli.check_expert import cli

if __name__ == "__main__":
    cli()
