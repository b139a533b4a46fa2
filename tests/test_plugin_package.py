"""The out-of-tree example package: installed with pip, found through the ``bikc.plugins`` entry point,
selected by name in a config, and built into a model without any file copied into bikc."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_installed_package_registers_an_encoder_selected_by_name(tmp_path):
    pytest.importorskip("setuptools")  # the package's build backend, used offline (--no-build-isolation)
    target = tmp_path / "site"
    source = tmp_path / "plugin_package"  # setuptools writes build/ beside the sources: keep it out of the repo
    shutil.copytree(REPO / "examples" / "plugin_package", source)
    out = subprocess.run(
        [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation", "--no-index",
         "--target", str(target), str(source)],
        capture_output=True, text=True, timeout=300,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert list(target.glob("bikc_gru_encoder-*.dist-info/entry_points.txt"))
    script = textwrap.dedent(
        """
        import torch
        from bikc.plugins import load_plugins
        from bikc.registry import ENCODERS
        from bikc.models.trajectory_generator import TrajectoryGenerator

        loaded = load_plugins([], entry_points=True)
        assert "bikc_gru_encoder" in loaded, loaded
        model = {"keypose": "none", "horizon": 8, "obs_horizon": 2, "encoder": {"name": "gru_state", "hidden": 24},
                 "network": {"name": "mlp", "hidden_dims": [32]}, "head": {"name": "consistency"}}
        stats = {"state": ([-1.0] * 14, [1.0] * 14), "action": ([-1.0] * 14, [1.0] * 14), "keypose": ([-1.0] * 14, [1.0] * 14)}
        gen = TrajectoryGenerator(model, {"state_dim": 14, "obs_horizon": 2, "cameras": [], "image_shape": (0, 0)}, stats)
        assert type(gen.encoder).__name__ == "GRUStateEncoder" and gen.encoder.out_dim == 24
        chunk = gen.predict_chunk({"state": torch.zeros(3, 2, 14)})
        print("chunk", tuple(chunk.shape), ENCODERS.get("gru_state").module)
        """
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(target), str(REPO)])}
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "chunk (3, 8, 14) bikc_gru_encoder" in out.stdout
    # without the package on the path the name is unknown, and the error lists what is known
    out = subprocess.run([sys.executable, str(REPO / "tools" / "fit.py"), "--config", "configs/state/cp.yaml",
                          "trajectory.encoder={name: gru_state}", "--print-config"], cwd=REPO, capture_output=True, text=True)
    assert out.returncode == 2 and "unknown encoder 'gru_state'" in out.stderr
    out = subprocess.run([sys.executable, str(REPO / "tools" / "fit.py"), "--config", "configs/state/cp.yaml",
                          "trajectory.encoder={name: gru_state, hidden: 16}", "--print-config"], cwd=REPO, capture_output=True,
                         text=True, env=env)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "name: gru_state" in out.stdout and "hidden: 16" in out.stdout
