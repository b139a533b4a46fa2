"""The command-line tools (``bikc-fit``, ``bikc-eval``, ...; ``python tools/<name>.py`` runs the same)."""
