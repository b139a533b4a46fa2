#!/usr/bin/env python
"""Table II's columns through the policy server: inference latency (ms) and operation time (s) of BiKC+,
CP, DP (DDIM, 10 steps) and ACT, built from configs/real/ (four cameras at 120x160, the paper's real-world
networks), each driven for one episode over loopback by a client that sends what the rig sends (four
480x640 camera frames and the 14-d joint state) at every control step. One run, one machine: compare the
ratios, not the absolute figures of another machine.

  python benchmarks/serve_latency.py [--steps 400] [--methods bikc_plus,cp,dp,act] [--small] [--out FILE]

How each run is made: two scripted Transfer Cube demonstrations (rendered at 120x160, the first 200
steps, the top camera standing in for all four) are written as a dataset of task aloha_real, and every
config is trained for one step on it (the weights do not change the timing). Columns:

* inference latency: the server's time in the policy on the steps where a network ran (a new chunk, a
  keypose prediction, or ACT's every step), mean and p50;
* round trip: client-side time of one request (npz encode, loopback, server-side downscale, policy);
* operation time: an episode of ``--steps`` control steps at 50 Hz when the robot waits for every late
  action: the sum over steps of max(1/50 s, round trip);
* the ratio of each method's mean inference latency to BiKC+'s.

--small shrinks the networks (for a quick check; the figures to report use the configs' sizes).
"""

from __future__ import annotations

import argparse
import http.client
import json
import os
import platform
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
METHODS = ("bikc_plus", "cp", "dp", "act")
RIG_FRAME = (480, 640)
SMALL = {"unet": "{name: unet1d, down_dims: [32, 64, 128]}", "encoder": "{name: resnet18, width: 8, feature_dim: 32}",
         "act": "{name: act_transformer, d_model: 64, nhead: 4, dim_feedforward: 128, n_encoder_layers: 1, n_decoder_layers: 1}"}


def rig_dataset(out: Path, episodes: int = 2, steps: int = 200) -> Path:
    """A small dataset with the rig's layout (task aloha_real, four cameras at 120x160) from sim demos."""
    import bikc.builtins  # noqa: F401
    from bikc.data.imports import write_imported
    from bikc.data.record import RecordSpec, record_dataset
    from bikc.data.shards import Episode, read_episodes
    from bikc.envs.real import REAL_CAMERAS

    if (out / "manifest.json").is_file():  # made by an earlier run in this --workdir
        return out
    sim = out.parent / "sim"
    record_dataset(RecordSpec(task={"name": "transfer_cube", "cameras": ["top"], "resolution": [120, 160]}, episodes=episodes,
                              episodes_per_shard=episodes), sim)

    def rig(ep: Episode) -> Episode:
        arrays = {k: v[:steps] for k, v in ep.arrays.items()}
        arrays["object_state"] = np.zeros((steps, 0), dtype=np.float32)
        meta = {**ep.meta, "cameras": list(REAL_CAMERAS), "episode_len": steps, "source": "benchmark"}
        return Episode(key=ep.key, arrays=arrays, frames={c: ep.frames["top"][:steps] for c in REAL_CAMERAS}, meta=meta)

    write_imported((rig(ep) for ep in read_episodes(sim)), out, source="benchmark", src=sim, task="aloha_real")
    return out


def train_one_step(method: str, data: Path, root: Path, small: bool) -> Path:
    over = [f"data.path={data}", f"run.root={root}", "run.name=bench", "train.max_steps=1", "train.batch_size=8",
            "train.val_episodes=1", "train.val_every_steps=1", "train.num_workers=0", "train.warmup_steps=0",
            "train.accelerator=cpu"]
    if method == "dp":
        over.append("trajectory.head.num_inference_steps=10")  # Table II's DP: DDIM with 10 steps
    if small:
        levels = ["trajectory"] + (["keypose_predictor"] if method == "bikc_plus" else [])
        for lv in levels:
            over += [f"{lv}.encoder={SMALL['encoder']}"]
            over += [f"{lv}.network={SMALL['act'] if method == 'act' and lv == 'trajectory' else SMALL['unet']}"]
        if method == "act":
            over += ["trajectory.head={name: cvae, latent_dim: 8, d_model: 64, nhead: 4, dim_feedforward: 128, n_encoder_layers: 1}"]
    cmd = [sys.executable, str(REPO / "tools" / "fit.py"), "--config", f"configs/real/{method}.yaml", *over]
    out = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(f"training {method} failed:\n{out.stderr[-3000:]}")
    return root / "aloha_real" / method / "bench"


def drive(run: Path, steps: int, seed: int = 0) -> dict:
    """One episode of ``steps`` requests through a server on 127.0.0.1 (in this process, its own thread)."""
    from bikc.data.shards import read_episodes
    from bikc.serve import CLIENT_HEADER, PolicyService, decode_npz, encode_npz, make_server

    service = PolicyService(run)
    server = make_server(service, port=0)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    conn = http.client.HTTPConnection("127.0.0.1", server.server_address[1], timeout=600)
    conn.connect()
    conn.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    rng = np.random.default_rng(seed)
    data = Path(json.loads((run / "record.json").read_text())["dataset"])
    qpos = next(read_episodes(data)).arrays["qpos"]

    def post(path: str, body: bytes = b"") -> http.client.HTTPResponse:
        conn.request("POST", path, body=body, headers={CLIENT_HEADER: "bench", "Content-Length": str(len(body))})
        resp = conn.getresponse()
        resp.read()
        if resp.status != 200:
            raise SystemExit(f"{run}: {path} answered {resp.status}")
        return resp

    frames = {f"images/{c}": rng.integers(0, 255, (*RIG_FRAME, 3), dtype=np.uint8) for c in service.cameras}
    rtt, infer, calls = [], [], []
    try:
        post("/reset")
        for t in range(steps):
            body = encode_npz(qpos=qpos[min(t, len(qpos) - 1)], **frames)
            tic = time.perf_counter()
            conn.request("POST", "/act", body=body, headers={CLIENT_HEADER: "bench", "Content-Length": str(len(body))})
            resp = conn.getresponse()
            payload = resp.read()
            rtt.append((time.perf_counter() - tic) * 1000.0)
            if resp.status != 200:
                raise SystemExit(f"{run}: /act answered {resp.status}: {payload[:300]!r}")
            decode_npz(payload)
            infer.append(float(resp.getheader("X-Bikc-Inference-Ms")))
            calls.append(int(resp.getheader("X-Bikc-Network-Calls")))
    finally:
        conn.close()
        server.shutdown()
        server.server_close()
    infer, rtt, calls = np.array(infer), np.array(rtt), np.array(calls)
    ran = infer[calls > 0]
    if not len(ran):
        raise SystemExit(f"{run}: no step ran a network in {steps} steps")
    period = 1.0 / service.info["fps"]
    return {"method": service.info["method"], "steps": steps, "network_steps": int((calls > 0).sum()),
            "network_calls": int(calls.sum()),
            "inference_ms_mean": round(float(ran.mean()), 2), "inference_ms_p50": round(float(np.median(ran)), 2),
            "round_trip_ms_p50": round(float(np.median(rtt)), 2), "round_trip_ms_mean": round(float(rtt.mean()), 2),
            "operation_s": round(float(np.maximum(period, rtt / 1000.0).sum()), 2),
            "operation_s_at_50hz": round(steps * period, 2)}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--steps", type=int, default=400, help="control steps per episode (default 400: 8 s at 50 Hz)")
    p.add_argument("--methods", default=",".join(METHODS))
    p.add_argument("--small", action="store_true", help="narrow networks: a quick check, not figures to report")
    p.add_argument("--out", type=Path, default=None, help="also write the JSON here")
    p.add_argument("--workdir", type=Path, default=None, help="keep the dataset and runs here (default: a temp folder)")
    args = p.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    methods = [m for m in args.methods.split(",") if m]
    bad = [m for m in methods if m not in METHODS] or ([] if methods else ["(none)"])
    if bad:
        raise SystemExit(f"--methods: unknown {bad}; choose from {list(METHODS)}")
    with tempfile.TemporaryDirectory() as tmp:
        work = (args.workdir or Path(tmp)).resolve()  # fit.py runs from the repository root
        data = rig_dataset(work / "rig")
        rows = []
        for m in methods:
            run = train_one_step(m, data, work / "runs", args.small)
            rows.append(drive(run, args.steps))
            print(f"{m}: {rows[-1]}", file=sys.stderr)
    base = next((r for r in rows if r["method"] == "bikc_plus"), rows[0])
    for r in rows:
        r["inference_ratio_to_" + base["method"]] = round(r["inference_ms_mean"] / base["inference_ms_mean"], 2)
    import torch

    out = {"machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "torch": torch.__version__,
                       "threads": torch.get_num_threads()},
           "small": args.small, "rig_frame": list(RIG_FRAME), "rows": rows}
    text = json.dumps(out, indent=2)
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
