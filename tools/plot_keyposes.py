#!/usr/bin/env python
"""`python tools/plot_keyposes.py ...` runs `bikc-plot-keyposes` (bikc/cli/plot_keyposes.py): see its --help."""

from bikc.cli.plot_keyposes import cli

if __name__ == "__main__":
    cli()
