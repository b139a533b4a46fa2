from __future__ import annotations

import json
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import numpy as np
import pytest

from bikc.data.shards import Episode, encode_jpeg
from bikc.keyposes.coordination import identify_coordination
from bikc.keyposes.identifiers import IdentifyContext
from bikc.keyposes.rules import EpisodeSignals
from bikc.keyposes.vlm import VLMConfig, VLMError, VLMIdentifier, parse_answer

# The paper's example VLM output (appendix B), verbatim, mixed quotes included.
PAPER = (
    "Initial Graph: [(`cube', table'),(`robot left', `table'),(`robot right', `table' )]\n"
    "ModeChangeDetection: [(15, (`robot right', 'cube'), `Add'), (40, (`table', `cube'), `Remove'), "
    "(60, (`robot left' ,`cube') ,`Add'), (70, (`robot right' ,`cube') ,`Remove'), (80, (`table', `cube'), `Add'))]"
)


class FakeVLM:
    """A real HTTP server on 127.0.0.1 answering chat completions from a script of replies."""

    def __init__(self):
        self.script: list[tuple] = []
        self.requests: list[dict] = []
        outer = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args):
                pass

            def do_POST(self):
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                outer.requests.append({"path": self.path, "auth": self.headers.get("Authorization"), "body": body})
                kind, *rest = outer.script.pop(0) if outer.script else ("ok", PAPER)
                if kind == "sleep":
                    time.sleep(rest[0])
                    kind, rest = "ok", rest[1:]
                if kind == "500":
                    self.send_response(500)
                    self.end_headers()
                    self.wfile.write(b"internal error")
                    return
                payload = json.dumps({"choices": [{"message": {"role": "assistant", "content": rest[0]}}]}).encode()
                self.send_response(200)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(payload)))
                self.end_headers()
                self.wfile.write(payload)

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.thread = threading.Thread(target=self.server.serve_forever, daemon=True)
        self.thread.start()
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}/v1"

    def close(self):
        self.server.shutdown()
        self.server.server_close()


@pytest.fixture
def server():
    s = FakeVLM()
    yield s
    s.close()


def episode(T: int = 400) -> Episode:
    frame = encode_jpeg(np.full((16, 16, 3), 128, dtype=np.uint8))
    arrays = {"qpos": np.zeros((T, 14), np.float32), "action": np.zeros((T, 14), np.float32)}
    meta = {"task": "transfer_cube", "fps": 50, "entities": ["left_gripper", "right_gripper", "table", "cube"]}
    return Episode(key="ep_000", arrays=arrays, frames={"top": [frame] * T}, meta=meta)


def run(server, tmp_path, **cfg):
    ident = VLMIdentifier(VLMConfig(base_url=server.url, timeout=1.0, retries=2, backoff=0.01, **cfg))
    ep = episode()
    ctx = IdentifyContext(signals=EpisodeSignals(ep.arrays["action"], ep.arrays["qpos"]), cache_dir=tmp_path / "cache",
                          task={"name": "transfer_cube", "objects": ["cube"], "surfaces": ["table"]})
    return ident, ident(ep, ctx), (ep, ctx)


def test_paper_example_answer_becomes_a_50hz_contact_sequence(server, tmp_path):
    ident, seq, (ep, ctx) = run(server, tmp_path)
    assert len(server.requests) == 1 and server.requests[0]["path"] == "/v1/chat/completions"
    content = server.requests[0]["body"]["messages"][0]["content"]
    assert sum(c["type"] == "image_url" for c in content) == 80  # 8 s at 10 Hz
    assert "Task-related objects: cube" in content[0]["text"] and "ModeChangeDetection" in content[0]["text"]
    right, left, table = seq.touch("right_gripper", "cube"), seq.touch("left_gripper", "cube"), seq.touch("table", "cube")
    assert not right[74] and right[75] and right[349] and not right[350]  # frame 15 -> step 75, 70 -> 350
    assert table[199] and not table[200] and left[300] and left[-1]
    res = identify_coordination(seq, fill_gap=0)
    assert res.mask[300:350].all() and not res.mask[:299].any()
    assert {iv.principle for iv in res.intervals} == {1, 2}
    # Cached: relabelling costs no call.
    again = ident(ep, ctx)
    assert len(server.requests) == 1
    np.testing.assert_array_equal(again.graph, seq.graph)


def test_malformed_then_good_answer_is_retried(server, tmp_path):
    server.script = [("ok", "I see a robot picking up a cube."), ("ok", PAPER)]
    ident, seq, _ = run(server, tmp_path)
    assert ident.calls == 2 and seq.touch("left_gripper", "cube")[-1]


def test_timeout_and_server_error_are_retried(server, tmp_path):
    server.script = [("sleep", 1.5, PAPER), ("500",), ("ok", PAPER)]
    ident, seq, _ = run(server, tmp_path)
    assert ident.calls == 3 and seq.touch("right_gripper", "cube")[100]


def test_persistent_garbage_is_reported_with_the_raw_text_never_as_no_contacts(server, tmp_path):
    server.script = [("ok", "Initial Graph: [] ModeChangeDetection: []")] * 3
    with pytest.raises(VLMError) as err:
        run(server, tmp_path)
    msg = str(err.value)
    assert "after 3 attempts" in msg and "saved in" in msg
    saved = msg.split("saved in ")[1]
    assert open(saved).read() == "Initial Graph: [] ModeChangeDetection: []"
    assert not list((tmp_path / "cache").glob("*.json"))  # nothing cached as if it were an answer


def test_unknown_entity_is_malformed(server, tmp_path):
    bad = PAPER.replace("`robot left' ,`cube'", "`robot left' ,`banana'")
    server.script = [("ok", bad)] * 3
    with pytest.raises(VLMError, match="unknown entity 'banana'"):
        run(server, tmp_path)


def test_api_key_comes_from_the_environment(server, tmp_path, monkeypatch):
    monkeypatch.setenv("MY_VLM_KEY", "sk-test-123")
    run(server, tmp_path, api_key_env="MY_VLM_KEY")
    assert server.requests[0]["auth"] == "Bearer sk-test-123"
    assert "sk-test" not in json.dumps(VLMConfig().__dict__)


def test_parse_fenced_and_bare_json():
    doc = {"initial_graph": [["cube", "table"]], "ModeChangeDetection": [[15, ["robot right", "cube"], "Add"]]}
    fenced = "Here you go:\n```json\n" + json.dumps(doc) + "\n```"
    for text in (fenced, json.dumps(doc)):
        edges, changes = parse_answer(text)
        assert edges == [("cube", "table")] and changes == [(15, ("robot right", "cube"), "Add")]
    edges, changes = parse_answer(PAPER)
    assert len(edges) == 3 and len(changes) == 5 and changes[2] == (60, ("robot left", "cube"), "Add")
    with pytest.raises(ValueError):
        parse_answer("no idea")
