"""The policy server (bikc/serve.py, tools/serve.py): a real server process on 127.0.0.1 and real clients."""

from __future__ import annotations

import io
import json
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
TINY = ("task.cameras=[]", "keypose_predictor.encoder={name: state}", "trajectory.encoder={name: state}",
        "keypose_predictor.network={name: mlp, hidden_dims: [32]}", "trajectory.network={name: mlp, hidden_dims: [32]}",
        "train.max_steps=3", "train.batch_size=8", "train.val_episodes=1", "train.num_workers=0", "train.warmup_steps=1",
        "train.accelerator=cpu", "train.val_every_steps=3", "evaluate.episodes=1", "evaluate.seeds=1", "evaluate.workers=1",
        "evaluate.videos=0", "evaluate.device=cpu", "keypose_predictor.use_object_state=true", "trajectory.use_object_state=true")


@pytest.fixture(scope="module")
def served(copy_recorded, tmp_path_factory):
    """A tiny trained BiKC+ run and a server process for it (port chosen by the OS)."""
    data = copy_recorded("serve_data")
    root = tmp_path_factory.mktemp("serve")
    out = subprocess.run([sys.executable, str(REPO / "tools" / "fit.py"), "--config", "configs/bikc_plus.yaml", f"data.path={data}",
                          "task.resolution=[48,64]", f"run.root={root}", "run.name=srv", *TINY],
                         cwd=REPO, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    run = root / "transfer_cube" / "bikc_plus" / "srv"
    proc = subprocess.Popen([sys.executable, str(REPO / "tools" / "serve.py"), "--run", str(run), "--port", "0"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    assert "serving bikc_plus" in line, (line, proc.stderr.read() if proc.poll() is not None else "")
    url = line.split(" on ")[1].split()[0]
    yield run, url, data
    proc.terminate()
    proc.wait(timeout=30)


def _post(url: str, path: str, body: bytes, client: str = "t") -> tuple[int, bytes]:
    req = urllib.request.Request(url + path, data=body, method="POST", headers={"X-Bikc-Client": client})
    try:
        with urllib.request.urlopen(req, timeout=30) as r:
            return r.status, r.read()
    except urllib.error.HTTPError as err:
        return err.code, err.read()


@pytest.mark.slow
def test_served_actions_are_the_local_policys(served):
    """Over loopback, step by step, the server's actions equal the same run's policy run in process."""
    from bikc.config import load_config, section
    from bikc.data.shards import read_episodes
    from bikc.pipeline import run_checkpoints
    from bikc.policy.load import build_policy
    from bikc.serve import RemotePolicy

    run, url, data = served
    cfg = load_config(run / "config.yaml", [])
    local = build_policy(section(cfg, "evaluate"), *run_checkpoints(cfg, run), n_action_steps=cfg.trajectory.n_action_steps,
                         seed=cfg.seed)
    remote = RemotePolicy(url, client="compare")
    assert remote.info["object_state"] is True and remote.info["cameras"] == [] and remote.info["hierarchical"] is True
    ep = next(read_episodes(data))
    local.reset(1)
    remote.reset(1)
    for t in range(20):  # past the first chunk of 8 and a re-plan
        batch = {"qpos": ep.arrays["qpos"][t][None], "object_state": ep.arrays["object_state"][t][None], "images": {},
                 "t": np.array([t]), "seed": np.array([-1]), "active": np.ones(1, bool)}
        np.testing.assert_array_equal(remote.act(batch), local.act(batch), err_msg=f"step {t}")


@pytest.mark.slow
def test_a_sim_episode_through_the_server_matches_the_evaluate_stage(served):
    run, url, _ = served
    out = subprocess.run([sys.executable, str(REPO / "tools" / "serve.py"), "--client", url, "--episodes", "1"],
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    got = json.loads(out.stdout.splitlines()[0])
    want = json.loads((run / "results.json").read_text())["episodes"][0]
    assert {k: got[k] for k in ("seed", "reached", "success", "steps")} == {k: want[k] for k in ("seed", "reached", "success", "steps")}
    assert "requests, round trip" in out.stdout


@pytest.mark.slow
def test_bad_requests_get_clear_errors(served):
    _, url, _ = served
    status, body = _post(url, "/act", b"", client="nobody")
    assert status == 409 and "POST /reset first" in json.loads(body)["error"]
    assert _post(url, "/reset", b"", client="bad")[0] == 200
    buf = io.BytesIO()
    np.savez(buf, qpos=np.zeros(7, np.float32))
    status, body = _post(url, "/act", buf.getvalue(), client="bad")
    assert status == 400 and "'qpos' must hold 14 values" in json.loads(body)["error"]
    buf = io.BytesIO()
    np.savez(buf, qpos=np.array([{"a": 1}], dtype=object))  # a pickled object: never loaded
    status, body = _post(url, "/act", buf.getvalue(), client="bad")
    assert status == 400 and "allow_pickle=False" in json.loads(body)["error"]
    buf = io.BytesIO()
    np.savez(buf, qpos=np.zeros(14, np.float32))  # the policy reads object_state too
    status, body = _post(url, "/act", buf.getvalue(), client="bad")
    assert status == 400 and "send it" in json.loads(body)["error"]
    with urllib.request.urlopen(url + "/info", timeout=30) as r:
        assert json.loads(r.read())["task"] == "transfer_cube"
    time.sleep(0)  # the server keeps serving after bad requests (the next test's requests still work)
    assert _post(url, "/reset", b"", client="bad")[0] == 200
