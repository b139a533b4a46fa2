#!/usr/bin/env python
"""`python tools/score_identifier.py ...` runs `bikc-score-identifier` (bikc/cli/score_identifier.py): see its --help."""

from bikc.cli.score_identifier import cli

if __name__ == "__main__":
    cli()
