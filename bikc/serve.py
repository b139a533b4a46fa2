"""A policy server: a trained run answering observation -> action requests over HTTP (``tools/serve.py``).

The protocol is plain HTTP/1.1 with NumPy ``.npz`` bodies (no dependency beyond the standard library and
NumPy on either side; arrays are loaded with ``allow_pickle=False``, so a request cannot run code):

``GET /info``
    JSON: the run, method, task, the cameras and image size the policy reads, whether it reads the object
    state, the control rate, the actions executed per chunk.
``POST /reset`` (header ``X-Bikc-Client: <name>``)
    Starts a new episode for that client: its own controller state (keyposes, action queue, observation
    history), so several robots or sim workers can share one server. JSON ``{"episode": k}``.
``POST /act`` (header ``X-Bikc-Client: <name>``, body: an ``.npz``)
    One control step. Arrays: ``qpos`` (14,) float (6 joints and the normalized gripper per arm, ALOHA's
    order: left then right), ``images/<camera>`` (H, W, 3) uint8 RGB for every camera ``/info`` lists, at
    ``/info``'s resolution or any other size of the same aspect ratio (a 480x640 camera frame for a
    120x160 policy: the server scales it with :func:`bikc.data.shards.resize_image`, as the import did),
    ``object_state`` when ``/info`` says the policy reads it. Answer: an ``.npz`` with ``action`` (14,)
    float32, and the headers ``X-Bikc-Inference-Ms`` (the policy's time on this step) and
    ``X-Bikc-Network-Calls`` (how many network passes it made: 0 while it plays a queued chunk; -1 for a
    policy that does not count them). The first ``/act`` after ``/reset`` is step 0.

Errors are JSON ``{"error": "..."}`` with status 400 (a bad request: the message names the array and
what was expected) or 409 (``/act`` before ``/reset``).
"""

from __future__ import annotations

import copy
import io
import json
import logging
import socket
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

import numpy as np

from bikc.errors import BikcError
from bikc.robot import JOINTS

log = logging.getLogger("bikc")
CLIENT_HEADER = "X-Bikc-Client"


class BadRequest(ValueError):
    pass


def encode_npz(**arrays: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def decode_npz(body: bytes) -> dict[str, np.ndarray]:
    try:
        with np.load(io.BytesIO(body), allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except Exception as err:  # noqa: BLE001 - any malformed body is the client's error
        raise BadRequest(f"the body is not a NumPy .npz archive ({type(err).__name__}: {err})") from None


class PolicyService:
    """One loaded run; a controller per client, each a copy of the loaded policy (same networks' weights)."""

    def __init__(self, run: str | Path, overrides: list[str] | tuple[str, ...] = ()) -> None:
        from bikc.envs.aloha import FPS
        from bikc.pipeline import run_policy
        from bikc.policy.base import ModelInputs

        self.run = Path(run)
        cfg, self.template = run_policy(self.run, overrides)
        modules = [self.template.generator, *([self.template.predictor] if hasattr(self.template, "predictor") else [])]
        inputs = [ModelInputs.of(m) for m in modules]
        self.cameras = sorted({c for i in inputs for c in i.cameras})
        self.object_state = any(i.use_object_state for i in inputs)
        self.info = {"run": str(self.run), "method": cfg.method, "task": cfg.task.name, "cameras": self.cameras,
                     "resolution": list(cfg.task.resolution) if self.cameras else None, "object_state": self.object_state,
                     "state_dim": JOINTS, "fps": FPS, "n_action_steps": int(cfg.trajectory.n_action_steps),
                     "hierarchical": hasattr(self.template, "predictor")}
        self.clients: dict[str, dict[str, Any]] = {}
        self.lock = threading.Lock()  # one inference at a time: torch already uses every core

    def reset(self, client: str) -> dict[str, Any]:
        with self.lock:
            entry = self.clients.get(client)
            if entry is None:
                entry = self.clients[client] = {"policy": copy.deepcopy(self.template), "episode": -1}
            entry["policy"].reset(1)
            entry["episode"] += 1
            entry["t"] = 0
            return {"episode": entry["episode"]}

    def session(self, client: str) -> dict[str, Any]:
        entry = self.clients.get(client)
        if entry is None or "t" not in entry:
            raise LookupError(f"client '{client}' has no episode: POST /reset first")
        return entry

    def act(self, client: str, arrays: dict[str, np.ndarray]) -> tuple[np.ndarray, float]:
        from bikc.data.shards import DataError, resize_image
        from bikc.policy.base import one_env_batch

        entry = self.session(client)
        qpos = np.asarray(arrays.get("qpos", np.zeros(0)), dtype=np.float32).reshape(-1)
        if qpos.shape != (JOINTS,):
            raise BadRequest(f"'qpos' must hold {JOINTS} values (6 joints and the gripper per arm), got shape "
                             f"{arrays['qpos'].shape if 'qpos' in arrays else 'none'}")
        if not np.isfinite(qpos).all():
            raise BadRequest("'qpos' holds NaN or inf")
        images = {}
        for cam in self.cameras:
            img = arrays.get(f"images/{cam}")
            h, w = self.info["resolution"]
            if img is None or img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
                got = "none" if img is None else f"{img.shape} {img.dtype}"
                raise BadRequest(f"'images/{cam}' must be an (H, W, 3) uint8 RGB image ({h}x{w}, or the same "
                                 f"aspect ratio: it is scaled as the training data were), got {got}")
            try:
                images[cam] = resize_image(img, (h, w), f"'images/{cam}'")
            except DataError as err:
                raise BadRequest(str(err)) from None
        obj = arrays.get("object_state")
        if self.object_state and (obj is None or obj.size == 0):
            raise BadRequest("this policy reads 'object_state' (the objects' poses); send it")
        batch = one_env_batch(qpos, entry["t"], obj, images)
        policy = entry["policy"]
        with self.lock:
            logged = hasattr(policy, "inference_log")  # bikc's policies count their network calls
            calls = len(policy.inference_log()[0]) if logged else 0
            tic = time.perf_counter()
            action = np.asarray(policy.act(batch), dtype=np.float32)[0]
            ms = (time.perf_counter() - tic) * 1000.0
            entry["network_calls"] = len(policy.inference_log()[0]) - calls if logged else -1
        entry["t"] += 1
        return action, ms


def make_server(service: PolicyService, host: str = "127.0.0.1", port: int = 8765) -> ThreadingHTTPServer:
    class Handler(BaseHTTPRequestHandler):
        protocol_version = "HTTP/1.1"  # keep-alive: one connection per client
        disable_nagle_algorithm = True  # small replies go out at once (no 40 ms delayed-ACK stall)

        def log_message(self, fmt: str, *args: Any) -> None:  # requests are not logged one by one
            pass

        def _send(self, status: int, body: bytes, kind: str, headers: dict[str, str] | None = None) -> None:
            self.send_response(status)
            self.send_header("Content-Type", kind)
            self.send_header("Content-Length", str(len(body)))
            for k, v in (headers or {}).items():
                self.send_header(k, v)
            self.end_headers()
            self.wfile.write(body)

        def _json(self, status: int, obj: Any) -> None:
            self._send(status, json.dumps(obj).encode(), "application/json")

        def do_GET(self) -> None:  # noqa: N802 - the stdlib's name
            if self.path == "/info":
                self._json(200, service.info)
            else:
                self._json(404, {"error": f"no such endpoint {self.path}: GET /info, POST /reset, POST /act"})

        def do_POST(self) -> None:  # noqa: N802
            body = self.rfile.read(int(self.headers.get("Content-Length") or 0))
            client = self.headers.get(CLIENT_HEADER) or "default"
            try:
                if self.path == "/reset":
                    self._json(200, service.reset(client))
                elif self.path == "/act":
                    service.session(client)  # an episode first, then the body
                    action, ms = service.act(client, decode_npz(body))
                    self._send(200, encode_npz(action=action), "application/octet-stream",
                               {"X-Bikc-Inference-Ms": f"{ms:.3f}",
                                "X-Bikc-Network-Calls": str(service.clients[client]["network_calls"])})
                else:
                    self._json(404, {"error": f"no such endpoint {self.path}: GET /info, POST /reset, POST /act"})
            except BadRequest as err:
                self._json(400, {"error": str(err)})
            except LookupError as err:
                self._json(409, {"error": str(err).strip("'\"")})

    return ThreadingHTTPServer((host, port), Handler)


class RemotePolicy:
    """A client of the server with bikc's policy interface (``reset(n)``, ``act(batch)``), so the runner
    (or a robot loop) drives episodes through it; one env at a time. Standard library only."""

    def __init__(self, url: str, client: str = "sim", timeout: float = 30.0) -> None:
        import http.client
        from urllib.parse import urlparse

        u = urlparse(url)
        self.url, self.client, self.timeout = url, client, timeout
        self._conn = http.client.HTTPConnection(u.hostname, u.port or 80, timeout=timeout)
        self._conn.connect()
        self._conn.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)  # requests go out at once
        self.info = self._request("GET", "/info")

    def __getstate__(self) -> dict[str, Any]:  # picklable for the runner's workers: reconnect there
        return {"url": self.url, "client": self.client, "timeout": self.timeout}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state["url"], state["client"], state["timeout"])

    def _request(self, method: str, path: str, body: bytes = b"") -> Any:
        self._conn.request(method, path, body=body, headers={CLIENT_HEADER: self.client, "Content-Length": str(len(body))})
        resp = self._conn.getresponse()
        data = resp.read()
        if resp.status != 200:
            try:
                msg = json.loads(data)["error"]
            except Exception:  # noqa: BLE001
                msg = data[:200].decode(errors="replace")
            raise BikcError(f"policy server {self.url}{path}: {resp.status} {msg}")
        kind = resp.getheader("Content-Type", "")
        return json.loads(data) if kind.startswith("application/json") else decode_npz(data)

    def reset(self, n: int) -> None:
        if n != 1:
            raise ValueError("RemotePolicy drives one env at a time (RolloutSpec.batch_size=1)")
        self._request("POST", "/reset")

    def act(self, obs: dict[str, Any]) -> np.ndarray:
        arrays = {"qpos": np.asarray(obs["qpos"][0], dtype=np.float32)}
        if self.info.get("object_state"):
            arrays["object_state"] = np.asarray(obs["object_state"][0], dtype=np.float32)
        for cam in self.info.get("cameras") or []:
            arrays[f"images/{cam}"] = np.asarray(obs["images"][cam][0], dtype=np.uint8)
        return self._request("POST", "/act", encode_npz(**arrays))["action"][None]
