"""The paper's VLM-assisted contact identifier (Sec. IV-B, appendix B).

Frames sampled at 10 Hz from the chosen camera(s) go, with the appendix prompt, to an OpenAI-compatible
chat-completions endpoint (vLLM, or any server hosting Qwen2.5-VL-72B-Instruct). The answer (an initial
contact graph plus ModeChangeDetection: frame index, edge, Add/Remove) is parsed robustly (fenced or
bare JSON, or the paper's tuple notation) and turned into a contact graph at every 50 Hz step.

Answers are cached on disk, keyed by episode, prompt and model, so relabelling costs no calls. A
malformed answer is retried; after the last retry the raw text is saved and a VLMError names the file;
it is never read as "no contacts". The API key comes from an environment variable, never the config.
"""

from __future__ import annotations

import base64
import hashlib
import json
import logging
import os
import re
import time
import urllib.error
import urllib.request
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from bikc.errors import BikcError
from bikc.files import atomic_write_text
from bikc.keyposes.coordination import ContactSequence
from bikc.registry import MODE_IDENTIFIERS

log = logging.getLogger(__name__)

PROMPT = """Task: {task}
Task-related objects: {objects}
Supporting surfaces: {surfaces}
Video duration: {duration:.1f} seconds

You will analyze a sequence of video frames to detect contact relationship changes, given the information below:

FRAME INDEXING GUIDE:
The files are named as {{frame_00000.jpg, frame_00001.jpg, ...}}. The frame index <frame_idx> corresponds to the value in the filename.

CRITICAL CONTACT DETECTION RULES:
1. Grasp (robot-object): Only when robot gripper/fingers are PHYSICALLY CLOSED around the object AND the object moves with the robot
2. Approach vs Grasp: Robot moving toward object != grasping. Only report grasp when contact is ESTABLISHED and MAINTAINED
3. Visual Confirmation: Look for:
   - Both of gripper fingers touching/enclosing the object
   - Object displacement/movement caused by robot action
   - Clear physical contact, not just proximity

Answer the following questions step by step based on the given frame sequence:
1. Using objects, robots, and surfaces as nodes, and the contact relationship among them as edges, construct a graph to describe the initial contact relationship among them. The <initial_graph> is made up of a list of edges and nodes of the whole scene. Initially, all objects should connect to the surface.
2. Starting from <initial_graph>, detect contact mode changes by analyzing each video frame in sequence.
Only report contact changes when you can CLEARLY observe:
   - Physical contact establishment or breaking
   - Object state changes (lifted, moved, released)
Establishing contact between entities corresponds to an Add operation, while breaking contact corresponds to a Remove operation.

Provide the final output in the following format, without additional explanation:

Initial Graph: <initial_graph>
ModeChangeDetection: [(<frame_idx>, <edge>, <Add> or <Remove>)]
"""

# What a VLM may call each entity, normalized (lower case, spaces), -> our entity names.
ARM_ALIASES = {
    "left_gripper": ("robot left", "left robot", "left arm", "robot left arm", "left gripper", "left hand", "arm left"),
    "right_gripper": ("robot right", "right robot", "right arm", "robot right arm", "right gripper", "right hand", "arm right"),
}


class VLMError(BikcError):
    """The VLM endpoint failed, or kept answering in a form that cannot be parsed."""


def scrub(text: str, url: str) -> str:
    """``text`` with the credentials of ``url`` (its ``user:password@``) removed wherever they appear."""
    from urllib.parse import urlsplit

    try:
        netloc = urlsplit(url).netloc
    except ValueError:
        return text.replace(url, "<url>")
    text = text.replace(url, redact_url(url))
    if "@" in netloc:
        text = text.replace(netloc.rsplit("@", 1)[0] + "@", "***@")
    return text


def redact_url(url: str) -> str:
    """``url`` with any ``user:password@`` replaced by ``***@`` (for messages and stored settings)."""
    from urllib.parse import urlsplit, urlunsplit

    try:
        parts = urlsplit(url)
    except ValueError:
        return "<unparsable url>"
    if "@" not in parts.netloc:
        return url
    host = parts.netloc.rsplit("@", 1)[1]
    return urlunsplit(parts._replace(netloc=f"***@{host}"))


@dataclass
class VLMConfig:
    base_url: str = "http://127.0.0.1:8000/v1"
    model: str = "Qwen/Qwen2.5-VL-72B-Instruct"
    api_key_env: str = "BIKC_VLM_API_KEY"  # the key is read from this environment variable (may be unset)
    timeout: float = 120.0  # seconds per request
    retries: int = 3  # attempts after the first, on timeouts, HTTP errors and malformed answers
    backoff: float = 2.0  # seconds before a retry, doubled each time
    fps: float = 10.0  # frames sampled per second of video (paper: 10 Hz)
    cameras: list[str] = field(default_factory=list)  # default: the episode's first camera
    max_frames: int = 200  # cap on frames per request (sampling is thinned beyond it)
    temperature: float = 0.0
    jpeg_quality: int = 85

    def __post_init__(self) -> None:
        if self.fps <= 0 or self.timeout <= 0 or self.retries < 0 or self.max_frames < 1:
            raise ValueError("vlm: fps and timeout must be > 0, retries >= 0, max_frames >= 1")


# -- parsing --------------------------------------------------------------------------------------
_NAME = r"[`'\"]?\s*([A-Za-z][\w \-]*?)\s*[`'\"]?"
_EDGE = rf"\(\s*{_NAME}\s*,\s*{_NAME}\s*\)"
_CHANGE = rf"\(\s*(\d+)\s*,\s*{_EDGE}\s*,\s*[`'\"]?\s*<?(add|remove)>?\s*[`'\"]?\s*\)"


def _norm(name: str) -> str:
    return re.sub(r"[\s_\-]+", " ", name.strip().strip("`'\"<>").lower())


def _section(text: str, header: str, next_header: str | None) -> str:
    m = re.search(header, text, flags=re.I)
    if not m:
        return ""
    rest = text[m.end() :]
    if next_header:
        n = re.search(next_header, rest, flags=re.I)
        if n:
            rest = rest[: n.start()]
    return rest


def _from_json(obj: Any) -> tuple[list, list] | None:
    if not isinstance(obj, dict):
        return None
    keys = {_norm(k).replace(" ", ""): v for k, v in obj.items()}
    init = keys.get("initialgraph")
    changes = keys.get("modechangedetection")
    if init is None or changes is None:
        return None
    edges = [tuple(e) for e in init if isinstance(e, list | tuple) and len(e) == 2]
    out = []
    for c in changes:
        if isinstance(c, dict):
            c = (c.get("frame") or c.get("frame_idx"), c.get("edge"), c.get("op") or c.get("operation"))
        if not (isinstance(c, list | tuple) and len(c) == 3 and isinstance(c[1], list | tuple) and len(c[1]) == 2):
            raise ValueError(f"cannot read the change {c!r}")
        out.append((int(c[0]), (str(c[1][0]), str(c[1][1])), str(c[2])))
    return edges, out


def parse_answer(text: str) -> tuple[list[tuple[str, str]], list[tuple[int, tuple[str, str], str]]]:
    """(initial edges, changes) from a VLM answer: fenced JSON, bare JSON, or the tuple notation of
    the paper's example (with its mixed quotes). Raises ValueError when the answer has neither part."""
    for chunk in re.findall(r"```(?:json)?\s*(.*?)```", text, flags=re.S) + [text]:
        try:
            got = _from_json(json.loads(chunk.strip()))
        except (json.JSONDecodeError, TypeError):
            got = None
        if got is not None:
            return got
    body = text.replace("’", "'").replace("‘", "'").replace("“", '"').replace("”", '"')
    init_text = _section(body, r"initial[\s_]*graph\W*?(?=[\[(]|$)", r"mode[\s_]*change[\s_]*detection")
    change_text = _section(body, r"mode[\s_]*change[\s_]*detection\W*?(?=[\[(]|$)", None)
    if not init_text or not change_text:
        raise ValueError("the answer has no 'Initial Graph' and 'ModeChangeDetection' parts")
    edges = [(a, b) for a, b in re.findall(_EDGE, init_text)]
    changes = [(int(f), (a, b), op) for f, a, b, op in re.findall(_CHANGE, change_text, flags=re.I)]
    if not edges:
        raise ValueError("the initial graph lists no edges (every object should at least rest on a surface)")
    if not changes and re.search(r"\(\s*\d+", change_text):
        raise ValueError("ModeChangeDetection lists entries that cannot be read as (frame, (a, b), Add|Remove)")
    return edges, changes


def entity_names(objects: list[str], surfaces: list[str]) -> dict[str, str]:
    names = {_norm(a): ent for ent, aliases in ARM_ALIASES.items() for a in aliases}
    names.update({_norm(e): e for e in ARM_ALIASES})
    for e in [*objects, *surfaces]:
        names[_norm(e)] = e
    return names


def to_contact_sequence(
    edges: list[tuple[str, str]],
    changes: list[tuple[int, tuple[str, str], str]],
    entities: list[str],
    names: dict[str, str],
    steps: int,
    steps_per_frame: float,
    surfaces: tuple[str, ...],
) -> ContactSequence:
    """The contact graph at every step: the initial edges, then each change from its frame's step on."""
    pairs = [(a, b) for i, a in enumerate(entities) for b in entities[i + 1 :]]
    index = {frozenset(p): k for k, p in enumerate(pairs)}

    def key(a: str, b: str) -> int:
        ea, eb = names.get(_norm(a)), names.get(_norm(b))
        if ea is None or eb is None:
            unknown = a if ea is None else b
            raise ValueError(f"unknown entity '{unknown}' (known: {sorted(set(names.values()))})")
        if ea == eb:
            raise ValueError(f"an edge joins '{a}' to itself")
        return index[frozenset((ea, eb))]

    state = np.zeros(len(pairs), dtype=np.uint8)
    for a, b in edges:
        state[key(a, b)] = 1
    graph = np.zeros((steps, len(pairs)), dtype=np.uint8)
    t = 0
    for frame, (a, b), op in sorted(changes, key=lambda c: c[0]):
        step = min(steps, int(round(frame * steps_per_frame)))
        graph[t:step] = state
        t = max(t, step)
        state[key(a, b)] = 1 if op.lower() == "add" else 0
    graph[t:] = state
    return ContactSequence(graph=graph, pairs=pairs, surfaces=surfaces)


# -- the client -----------------------------------------------------------------------------------
class VLMClient:
    """A minimal OpenAI-compatible chat-completions client over urllib (no vendor SDK)."""

    def __init__(self, cfg: VLMConfig) -> None:
        self.cfg = cfg

    def complete(self, prompt: str, images: list[bytes]) -> str:
        content: list[dict[str, Any]] = [{"type": "text", "text": prompt}]
        for i, jpg in enumerate(images):
            content.append({"type": "text", "text": f"frame_{i:05d}.jpg"})
            url = "data:image/jpeg;base64," + base64.b64encode(jpg).decode()
            content.append({"type": "image_url", "image_url": {"url": url}})
        body = json.dumps(
            {"model": self.cfg.model, "messages": [{"role": "user", "content": content}], "temperature": self.cfg.temperature}
        ).encode()
        headers = {"Content-Type": "application/json"}
        key = os.environ.get(self.cfg.api_key_env)
        if key:
            headers["Authorization"] = f"Bearer {key}"
        req = urllib.request.Request(self.cfg.base_url.rstrip("/") + "/chat/completions", data=body, headers=headers)
        with urllib.request.urlopen(req, timeout=self.cfg.timeout) as resp:
            payload = json.loads(resp.read().decode())
        try:
            return payload["choices"][0]["message"]["content"]
        except (KeyError, IndexError, TypeError):
            raise ValueError(f"the response has no choices[0].message.content: {str(payload)[:200]}") from None


def sample_frames(frames: list[bytes], fps_in: float, fps_out: float, max_frames: int) -> tuple[list[bytes], float]:
    """Every k-th frame for ``fps_out`` (thinned further to ``max_frames``); returns (frames, steps per frame)."""
    stride = max(1, int(round(fps_in / fps_out)))
    while len(frames[::stride]) > max_frames:
        stride += 1
    return frames[::stride], float(stride)


@dataclass
class TaskDescription:
    name: str
    objects: list[str]
    surfaces: list[str]


@MODE_IDENTIFIERS.register("vlm", config=VLMConfig)
class VLMIdentifier:
    """Contact graphs from a vision-language model watching the demonstration."""

    def __init__(self, cfg: VLMConfig, **_: object) -> None:
        self.cfg = cfg
        self.client = VLMClient(cfg)
        self.calls = 0  # HTTP requests made (tests and summaries read it)

    def describe(self, episode, ctx) -> TaskDescription:
        task = ctx.task or {}
        entities = list(episode.meta.get("entities") or task.get("entities") or [])
        surfaces = list(task.get("surfaces") or ["table"])
        objects = list(task.get("objects") or [e for e in entities if e not in ARM_ALIASES and e not in surfaces])
        if not objects:
            raise VLMError(f"episode {episode.key}: no task objects known; list them under keyposes.objects in the config")
        return TaskDescription(name=str(task.get("name") or episode.meta.get("task", "task")), objects=objects, surfaces=surfaces)

    def prompt(self, desc: TaskDescription, duration: float) -> str:
        return PROMPT.format(task=desc.name.replace("_", " "), objects=", ".join(desc.objects),
                             surfaces=", ".join(desc.surfaces), duration=duration)

    def __call__(self, episode, ctx) -> ContactSequence:
        cams = self.cfg.cameras or list(episode.frames)[:1]
        if not cams or any(c not in episode.frames for c in cams):
            raise VLMError(f"episode {episode.key} has no frames of camera(s) {cams or '(none)'} for the VLM")
        fps = float(episode.meta.get("fps", 50))
        T = episode.length
        desc = self.describe(episode, ctx)
        prompt = self.prompt(desc, T / fps)
        images: list[bytes] = []
        per_frame = 1.0
        for cam in cams:  # several cameras: their frame sequences one after the other, same indices
            sampled, per_frame = sample_frames(episode.frames[cam], fps, self.cfg.fps, self.cfg.max_frames)
            images += sampled
        n_frames = len(images) // len(cams)
        if len(cams) > 1:
            prompt += f"\nThe first {n_frames} images are camera {cams[0]}; the same frame indices repeat for cameras {', '.join(cams[1:])}.\n"
        names = entity_names(desc.objects, desc.surfaces)
        entities = ["left_gripper", "right_gripper", *desc.surfaces, *desc.objects]
        cache_key = hashlib.sha256(json.dumps([episode.key, prompt, self.cfg.model, cams]).encode()).hexdigest()[:24]
        cache_dir = Path(ctx.cache_dir) if ctx.cache_dir else None
        cached = cache_dir / f"{cache_key}.json" if cache_dir else None
        if cached is not None and cached.is_file():
            text = json.loads(cached.read_text())["answer"]
            edges, changes = parse_answer(text)
            return to_contact_sequence(edges, changes, entities, names, T, per_frame, tuple(desc.surfaces))
        last_error, text = "", ""
        for attempt in range(self.cfg.retries + 1):
            if attempt:
                time.sleep(self.cfg.backoff * 2 ** (attempt - 1))
            try:
                self.calls += 1
                text = self.client.complete(prompt, images)
                edges, changes = parse_answer(text)
                seq = to_contact_sequence(edges, changes, entities, names, T, per_frame, tuple(desc.surfaces))
            except (urllib.error.URLError, TimeoutError, ConnectionError, OSError) as err:
                last_error = f"request failed: {err}"
            except (ValueError, json.JSONDecodeError) as err:
                last_error = f"malformed answer: {err}"
            else:
                if cached is not None:
                    atomic_write_text(cached, json.dumps({"episode": episode.key, "model": self.cfg.model, "answer": text}))
                return seq
            last_error = scrub(last_error, self.cfg.base_url)
            log.warning("vlm: episode %s attempt %d/%d: %s", episode.key, attempt + 1, self.cfg.retries + 1, last_error)
        saved = ""
        if text and cache_dir is not None:
            path = atomic_write_text(cache_dir / "failed" / f"{episode.key}-{cache_key}.txt", text)
            saved = f"; the last raw answer is saved in {path}"
        raise VLMError(
            f"vlm: episode {episode.key}: no usable answer from {redact_url(self.cfg.base_url)} (model {self.cfg.model}) "
            f"after {self.cfg.retries + 1} attempts ({last_error}){saved}"
        )
