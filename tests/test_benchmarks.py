"""The benchmark scripts the README's figures come from, run shrunken (--small) so they stay runnable."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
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


def _insertion_failures():
    import importlib.util

    spec = importlib.util.spec_from_file_location("insertion_failures", REPO / "benchmarks" / "insertion_failures.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _insertion_states(T: int, peg_end, peg_quat_end=(1.0, 0.0, 0.0, 0.0), lift: bool = True, socket_z: float = 0.15):
    """Synthetic peg and socket poses (T, 14): the socket still at (-0.1, 0.5, socket_z), the peg moving in a
    straight line from 30 cm away along the socket's axis to ``peg_end``; both rise off the table first."""
    o = np.zeros((T, 14))
    o[:, 10] = 1.0  # socket: identity orientation, axis along world x
    o[:, 7:10] = [-0.1, 0.5, socket_z if lift else 0.02]
    start = np.array([0.2, 0.5, socket_z if lift else 0.01])
    f = np.linspace(0.0, 1.0, T)[:, None]
    o[:, 0:3] = start + f * (np.asarray(peg_end, dtype=float) - start)
    o[:, 3:7] = [1.0, 0.0, 0.0, 0.0]
    o[-1, 3:7] = peg_quat_end
    return o


def test_insertion_failures_sorts_failures_and_measures_the_entry(tmp_path):
    """benchmarks/insertion_failures.py on a synthetic trace: each failure lands in its class, the peg's offset
    at the sleeve's mouth is the one built in, and the CLI prints and writes the figures."""
    mod = _insertion_failures()
    T = 100
    half = np.sqrt(0.5)
    cases = {
        1: (_insertion_states(T, [0.0005, 0.5, 0.15]), True),  # at the pin (10.05 cm from the socket's centre)
        2: (_insertion_states(T, [0.0, 0.5, 0.15], lift=False), False),  # never lifted
        3: (np.concatenate([_insertion_states(T - 10, [0.05, 0.5, 0.15]), _insertion_states(10, [0.05, 0.5, 0.01])]), False),
        4: (_insertion_states(T, [0.01, 0.5, 0.14], peg_quat_end=(half, 0.0, half, 0.0)), False),  # turned 90 deg
        5: (_insertion_states(T, [0.01, 0.5, 0.153]), False),  # tip 1.5 cm into the sleeve, short of the pin: jammed
        6: (_insertion_states(T, [0.06, 0.5, 0.16]), False),  # stopped 16 cm away: elsewhere
    }
    assert mod.classify(cases[1][0], True) is None
    got = {s: mod.classify(o, ok) for s, (o, ok) in cases.items() if not ok}
    assert got == {2: "not lifted", 3: "dropped", 4: "peg turned", 5: "jammed", 6: "elsewhere"}
    entry = mod.mouth_entry(cases[5][0], None)
    assert entry is not None and abs(entry["y"]) < 1e-9 and 0.0 < entry["z"] < 0.003  # 3 mm high at the end, less at the mouth
    assert mod.mouth_entry(cases[6][0], None) is None
    arrays = {"seeds": np.array(list(cases)), "success": np.array([ok for _, ok in cases.values()])}
    for s, (o, _) in cases.items():
        arrays[f"seed{s}_object_state"] = o.astype(np.float32)
        fingers = np.zeros((len(o), 2, 3), dtype=np.float32)
        fingers[:, 0, 2] = o[:, 9] + 0.06  # the socket 6 cm below the left fingers
        fingers[:, 1, 2] = o[:, 2] + 0.07
        arrays[f"seed{s}_fingers"] = fingers
    res = mod.summarize(arrays)
    assert res["failure_classes"] == {"not lifted": 1, "dropped": 1, "peg turned": 1, "jammed": 1, "elsewhere": 1}
    assert res["entry"]["successes"]["rollouts"] == 1 and abs(res["entry"]["successes"]["socket_hang"]["median"] - 0.06) < 1e-6
    trace = tmp_path / "rollouts_trace.npz"
    np.savez_compressed(trace, **arrays)
    out = subprocess.run([sys.executable, str(REPO / "benchmarks" / "insertion_failures.py"), str(trace), "--json",
                          str(tmp_path / "f.json")], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "1 of 6 succeed" in out.stdout and "peg turned 1" in out.stdout
    assert json.loads((tmp_path / "f.json").read_text())["failure_classes"]["dropped"] == 1
    bad = subprocess.run([sys.executable, str(REPO / "benchmarks" / "insertion_failures.py"), str(tmp_path / "none.npz")],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode != 0 and "no such file" in bad.stderr and "Traceback" not in bad.stderr
