"""The benchmark scripts the README's figures come from, run shrunken (--small) so they stay runnable."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_gpu_check_script_runs_shrunken_on_the_cpu(tmp_path):
    """benchmarks/gpu_check.sh --small: the device script end to end (latency, loader, image training)."""
    env = {**os.environ, "OUT": str(tmp_path), "PY": sys.executable}
    out = subprocess.run(["bash", str(REPO / "benchmarks" / "gpu_check.sh"), "--small"], cwd=REPO, env=env,
                         capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr[-3000:]
    loader = json.loads((tmp_path / "loader.json").read_text())
    assert set(loader["loader_samples_per_s"]) == {"0", "1"} and all(v > 0 for v in loader["loader_samples_per_s"].values())
    assert loader["train_step_samples_per_s_this_cpu"] > 0
    assert set(loader["epoch_restart_s_to_first_batch"]["1"]) == {"persistent", "not_persistent"}
    train = json.loads((tmp_path / "train_image.json").read_text())
    assert train["steps"] == 6 and train["steps_per_s"] > 0 and train["device"] == "cpu"
    latency = json.loads((tmp_path / "latency.json").read_text())
    assert "consistency_1step" in json.dumps(latency)


@pytest.mark.slow
def test_serve_latency_benchmark_runs_shrunken(tmp_path):
    """benchmarks/serve_latency.py --small: the real configs trained one step each and driven through the
    server; a network runs on some steps, and BiKC+ is the ratios' reference."""
    out = subprocess.run([sys.executable, str(REPO / "benchmarks" / "serve_latency.py"), "--small", "--steps", "20",
                          "--methods", "bikc_plus,dp", "--workdir", str(tmp_path)], cwd=REPO, capture_output=True, text=True,
                         timeout=900)
    assert out.returncode == 0, out.stderr[-3000:]
    res = json.loads(out.stdout)
    rows = {r["method"]: r for r in res["rows"]}
    assert set(rows) == {"bikc_plus", "dp"} and rows["bikc_plus"]["inference_ratio_to_bikc_plus"] == 1.0
    for r in rows.values():
        assert 0 < r["network_steps"] <= 20 and r["operation_s"] >= r["operation_s_at_50hz"] == 0.4
