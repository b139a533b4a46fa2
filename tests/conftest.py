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


# One recorded transfer_cube dataset for the whole session: three scripted episodes with a 48x64 top
# camera, one episode per shard (recording is most of a data test's setup time). Tests that change a
# dataset take a private copy with ``copy_recorded``; the session's folder itself is never modified.
RECORDED_TASK = {"name": "transfer_cube", "cameras": ["top"], "resolution": [48, 64]}
RECORDED_EPISODES = 3


@pytest.fixture(scope="session")
def recorded_transfer(tmp_path_factory) -> Path:
    import bikc.builtins  # noqa: F401  - the tasks
    from bikc.data.record import RecordSpec, record_dataset

    folder = tmp_path_factory.mktemp("session_data") / "tc"
    record_dataset(RecordSpec(task=RECORDED_TASK, episodes=RECORDED_EPISODES, episodes_per_shard=1), folder)
    return folder


@pytest.fixture(scope="session")
def copy_recorded(recorded_transfer, tmp_path_factory):
    """``copy_recorded(name)``: a private copy of the session's recorded dataset."""
    import shutil

    def copy(name: str) -> Path:
        out = tmp_path_factory.mktemp(name) / "tc"
        shutil.copytree(recorded_transfer, out)
        return out

    return copy
