#!/usr/bin/env python
"""`python tools/import_aloha.py ...` runs `bikc-import-aloha` (bikc/cli/import_aloha.py): see its --help."""

from bikc.cli.import_aloha import cli

if __name__ == "__main__":
    cli()
