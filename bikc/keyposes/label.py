"""Label a dataset with bimanual keyposes: the three stages per episode, written as a sidecar.

The sidecar ``<dataset>/keyposes/<name>.json`` is keyed by episode id and never touches the demo
shards, so relabelling with other thresholds or another identifier is cheap and safe.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from bikc.data.shards import DataError, Episode, read_episodes, read_manifest
from bikc.data.sidecar import SIDECAR_VERSION, read_sidecar, sidecar_path  # noqa: F401  - read_sidecar re-exported
from bikc.files import atomic_write_text
from bikc.keyposes.coordination import identify_coordination
from bikc.keyposes.identifiers import IdentifyContext
from bikc.keyposes.kinematics import ArmKinematics
from bikc.keyposes.merging import enforce_bimanual_gap
from bikc.keyposes.rules import EpisodeSignals, arm_keyposes
from bikc.keyposes.settings import (  # noqa: F401  - KeyposeSection, resolve_task_choice, validate_section re-exported
    DEFAULT_BIMANUAL_MERGE,
    DEFAULT_KEYPOSE_VALUES,
    KeyposeSection,
    resolve_task_choice,
    validate_section,
    without_later_defaults,
)
from bikc.registry import KEYPOSE_RULES, MERGE_STRATEGIES, MODE_IDENTIFIERS

# Control steps between a perturbed target and the joints showing it. Measured on Transfer Cube (6 seeds,
# data.dart 0.02): the poses less the offset miss the clean replay's by 0.028 per arm at lag 0, 0.018 at
# lag 2, 0.025 at lag 4 (0.046 without the correction).
DART_LAG = 2


def keypose_poses(ep: Episode) -> np.ndarray:
    """The joint values keyposes are read from: the observed ``qpos``, less the perturbation a DART-style
    recording (``data.dart``) added to the executed targets at that step (``dart_offset``), so that a
    keypose is the pose the expert aimed for, not the random displacement it happened to carry."""
    qpos = ep.arrays["qpos"]
    offset = ep.arrays.get("dart_offset")
    if offset is None:
        return qpos
    # the joints trail their targets: the offset of DART_LAG steps earlier is the one qpos shows now
    lagged = np.concatenate([np.zeros_like(offset[:DART_LAG]), offset[:-DART_LAG]], axis=0)  # none shows at t = 0
    return qpos - lagged


def load_preset(preset: str | Path | None, task: str | None, overrides: list[str], repo: Path) -> KeyposeSection:
    """Keypose settings from ``preset`` (default ``configs/keyposes/<task>.yaml`` under ``repo``, else the
    built-in defaults) with ``key=value`` overrides applied, validated."""
    import logging

    from omegaconf import OmegaConf

    from bikc.config import apply_overrides, read_yaml
    from bikc.registry import to_container

    path = Path(preset) if preset else repo / "configs" / "keyposes" / f"{task}.yaml"
    if path.is_file():
        node = read_yaml(path, what="keypose preset")
        logging.getLogger("bikc").info("keyposes: settings from %s (task %s)", path, task)
    elif preset:
        raise DataError(f"keypose preset not found: {path}")
    else:
        logging.getLogger(__name__).warning("no keypose preset %s for task %s; using the built-in defaults", path, task)
        node = OmegaConf.create({})
    apply_overrides(node, overrides)
    return validate_section(resolve_task_choice(to_container(node), task))


def stored_settings(section: KeyposeSection) -> dict[str, Any]:
    """The settings as written into a sidecar (and compared with it): the section, with a VLM endpoint's
    credentials (``user:password@`` in ``base_url``) redacted."""
    from bikc.keyposes.vlm import redact_url

    out = dataclasses.asdict(section)
    out["rules"] = [without_later_defaults(r) for r in out.get("rules") or []]  # likewise (closing: stop)
    if out.get("bimanual_merge") == DEFAULT_BIMANUAL_MERGE:  # the default: sidecars written before the setting existed stay valid
        out.pop("bimanual_merge")
    if out.get("values") == DEFAULT_KEYPOSE_VALUES:  # likewise
        out.pop("values")
    ident = out.get("identifier") or {}
    if isinstance(ident.get("base_url"), str):
        ident["base_url"] = redact_url(ident["base_url"])
    return out


class Labeller:
    """Runs stages 1-3 on episodes with one set of settings."""

    def __init__(self, section: KeyposeSection, cache_dir: Path | None = None) -> None:
        self.section = validate_section(section)
        self.section.check_resolved()
        self.rules = [KEYPOSE_RULES.build(r, where=f"keyposes.rules[{i}]") for i, r in enumerate(self.section.rules)]
        self.identifier = MODE_IDENTIFIERS.build(self.section.identifier, where="keyposes.identifier")
        self.merge = MERGE_STRATEGIES.build(self.section.merge, where="keyposes.merge")
        self.cache_dir = cache_dir
        self.kinematics = ArmKinematics()

    def label(self, ep: Episode) -> dict[str, Any]:
        s = self.section
        sig = EpisodeSignals(ep.arrays["action"], ep.arrays["qpos"], ep.meta.get("fps", 50), self.kinematics)
        raw = arm_keyposes(self.rules, sig, s.min_gap)
        task = {"name": ep.meta.get("task"), "objects": s.objects, "surfaces": s.surfaces, "entities": ep.meta.get("entities")}
        seq = self.identifier(ep, IdentifyContext(signals=sig, cache_dir=self.cache_dir, task=task))
        if seq.length != sig.length:
            raise DataError(f"episode {ep.key}: the identifier gave {seq.length} contact graphs for {sig.length} steps")
        coord = identify_coordination(seq, s.principles, s.handover_max_gap, s.fill_gap)
        poses = keypose_poses(ep) if s.values == DEFAULT_KEYPOSE_VALUES else np.asarray(ep.arrays["action"], dtype=np.float64)
        merged = enforce_bimanual_gap(self.merge(raw, coord.mask, poses), poses, s.bimanual_min_gap,
                                      share=s.bimanual_merge == "share")
        warnings = []
        for arm, steps in raw.items():
            if len(steps) <= 2:
                warnings.append(f"{arm} arm has no keypose besides the first and last step")
        if not coord.mask.any():
            warnings.append("no coordination interval found")
        return {
            **merged.as_dict(),
            "arm_steps_raw": raw,
            "coordination": {"spans": coord.spans(), "intervals": [iv.as_dict() for iv in coord.intervals],
                             "fraction": float(coord.mask.mean())},
            "contacts": contact_timeline(seq),
            "length": sig.length,
            "warnings": warnings,
        }


def contact_timeline(seq) -> list[dict[str, Any]]:
    """Each edge that ever appears, with the inclusive step runs during which it holds."""
    from bikc.keyposes.coordination import runs

    out = []
    for k, pair in enumerate(seq.pairs):
        r = runs(seq.graph[:, k])
        if r:
            out.append({"edge": list(pair), "runs": [[int(a), int(b)] for a, b in r]})
    return out


def summarize(labels: dict[str, dict[str, Any]]) -> dict[str, Any]:
    counts = [len(v["steps"]) for v in labels.values()]
    return {
        "episodes": len(labels),
        "keyposes_min": int(min(counts)) if counts else 0,
        "keyposes_mean": float(np.mean(counts)) if counts else 0.0,
        "keyposes_max": int(max(counts)) if counts else 0,
        "coordination_fraction": float(np.mean([v["coordination"]["fraction"] for v in labels.values()])) if labels else 0.0,
        "episodes_with_warnings": sum(1 for v in labels.values() if v["warnings"]),
    }


def label_dataset(folder: str | Path, section: KeyposeSection, advance: Callable[[int], object] | None = None) -> tuple[Path, dict]:
    """Label every episode of a dataset; write the sidecar atomically; return (path, summary)."""
    folder = Path(folder)
    manifest = read_manifest(folder)
    labeller = Labeller(section, cache_dir=folder / "keyposes" / "vlm_cache")
    labels: dict[str, dict[str, Any]] = {}
    for ep in read_episodes(folder):
        labels[ep.key] = labeller.label(ep)
        if advance:
            advance(1)
    summary = summarize(labels)
    doc = {
        "format_version": SIDECAR_VERSION,
        "settings": stored_settings(labeller.section),
        "dataset": {"task": manifest.get("task"), "episodes": manifest.get("episodes"),
                    "shards": [r["sha256"] for r in manifest.get("shards", [])]},
        "summary": summary,
        "episodes": labels,
    }
    path = sidecar_path(folder, labeller.section.sidecar_name())
    atomic_write_text(path, json.dumps(doc) + "\n")
    return path, summary
