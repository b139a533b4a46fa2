from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture
def clean_registries():
    """Restore every registry and drop plugin modules after a test that registers things."""
    import bikc.builtins  # noqa: F401
    from bikc.plugins import PLUGIN_PACKAGE
    from bikc.registry import REGISTRIES

    saved = {k: dict(r._entries) for k, r in REGISTRIES.items()}
    yield REGISTRIES
    for k, r in REGISTRIES.items():
        r._entries.clear()
        r._entries.update(saved[k])
    for name in [m for m in sys.modules if m == PLUGIN_PACKAGE or m.startswith(PLUGIN_PACKAGE + ".")]:
        del sys.modules[name]


@pytest.fixture
def repo() -> Path:
    return REPO
