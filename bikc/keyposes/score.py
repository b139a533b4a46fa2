"""Judge a coordination-mode identifier against the simulator's contacts on recorded sim demos."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from bikc.data.shards import read_episodes
from bikc.keyposes.coordination import identify_coordination
from bikc.keyposes.identifiers import IdentifyContext
from bikc.keyposes.kinematics import ArmKinematics
from bikc.keyposes.label import KeyposeSection, validate_section
from bikc.keyposes.rules import EpisodeSignals
from bikc.registry import MODE_IDENTIFIERS


def agreement(pred: np.ndarray, ref: np.ndarray) -> dict[str, float]:
    """Per-step agreement of two coordination masks, and precision / recall / F1 of ``pred``."""
    pred, ref = np.asarray(pred, dtype=bool), np.asarray(ref, dtype=bool)
    tp = float((pred & ref).sum())
    precision = tp / pred.sum() if pred.sum() else float(not ref.any())
    recall = tp / ref.sum() if ref.sum() else float(not pred.any())
    f1 = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
    return {"agreement": float((pred == ref).mean()), "precision": precision, "recall": recall, "f1": f1}


def score_identifier(
    folder: str | Path, section: KeyposeSection, advance: Callable[[int], object] | None = None
) -> dict[str, Any]:
    """Per-episode and overall agreement of ``section.identifier``'s coordination labels with
    ``sim_contact``'s, both through the same principles."""
    section = validate_section(section)
    ident = MODE_IDENTIFIERS.build(section.identifier, where="identifier")
    ref_ident = MODE_IDENTIFIERS.build({"name": "sim_contact"})
    kin = ArmKinematics()
    cache = Path(folder) / "keyposes" / "vlm_cache"
    per_episode, preds, refs = {}, [], []
    for ep in read_episodes(folder):
        sig = EpisodeSignals(ep.arrays["action"], ep.arrays["qpos"], ep.meta.get("fps", 50), kin)
        task = {"name": ep.meta.get("task"), "objects": section.objects, "surfaces": section.surfaces, "entities": ep.meta.get("entities")}
        ctx = IdentifyContext(signals=sig, cache_dir=cache, task=task)
        args = (section.principles, section.handover_max_gap, section.fill_gap)
        pred = identify_coordination(ident(ep, ctx), *args).mask
        ref = identify_coordination(ref_ident(ep, ctx), *args).mask
        per_episode[ep.key] = agreement(pred, ref)
        preds.append(pred)
        refs.append(ref)
        if advance:
            advance(1)
    overall = agreement(np.concatenate(preds), np.concatenate(refs)) if preds else {}
    return {"identifier": section.identifier["name"], "episodes": len(per_episode), "overall": overall, "per_episode": per_episode}
