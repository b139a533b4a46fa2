"""Plots of a run: the keypose predictor's predictions against the labelled keyposes of a held-out demo."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import numpy as np
import torch

from bikc.config import EvaluateSection
from bikc.robot import JOINTS


def predict_on_episode(predictor, spec_kwargs: dict[str, Any], episode, labels: dict[str, Any], batch: int = 256) -> dict[str, np.ndarray]:
    """Predicted k_{j+1} and P(m_{j+1} = 1) at every step of ``episode``, given the labelled k_j (as in
    validation), next to the labelled targets."""
    from bikc.data.datamodule import DataSpec, EpisodeSamples

    samples = list(EpisodeSamples(DataSpec(mode="keypose", **spec_kwargs), labels)(episode))
    preds, probs = [], []
    gen = torch.Generator().manual_seed(0)
    for i in range(0, len(samples), batch):
        part = samples[i : i + batch]
        b = {"state": torch.as_tensor(np.stack([s["state"] for s in part])),
             "keypose_cur": torch.as_tensor(np.stack([s["keypose_cur"] for s in part]))}
        if "images" in part[0]:
            b["images"] = {c: torch.as_tensor(np.stack([s["images"][c] for s in part])) for c in part[0]["images"]}
        k, p = predictor.predict(b, generator=gen)
        preds.append(k.numpy())
        probs.append(p.numpy())
    return {"predicted": np.concatenate(preds), "p_coordination": np.concatenate(probs),
            "target": np.stack([s["keypose_next"] for s in samples]), "mode": np.array([s["mode_next"] for s in samples]),
            "qpos": episode.arrays["qpos"]}


def plot_predicted_keyposes(run_dir: Path, dataset: Path, labels_name: str, val_episodes: int, ev: EvaluateSection) -> Path:
    """``<run>/report/keyposes_<episode>.png`` (and a TensorBoard image) for the first held-out episode."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from bikc.data.datamodule import episode_keys, split_keys
    from bikc.data.shards import read_manifest, read_shard
    from bikc.data.sidecar import read_sidecar
    from bikc.policy.base import ModelInputs
    from bikc.policy.load import find_checkpoint, load_module

    predictor = load_module(find_checkpoint(run_dir / "keypose_predictor", ev.checkpoint), ema=ev.ema)
    inputs = ModelInputs.of(predictor)
    _, val = split_keys(episode_keys(dataset), val_episodes)
    key = val[0]
    labels = read_sidecar(dataset, labels_name)["episodes"]
    ep = None
    for row in read_manifest(dataset)["shards"]:
        if key in row["keys"]:
            ep = next(e for e in read_shard(Path(dataset) / row["name"]) if e.key == key)
    assert ep is not None
    out = predict_on_episode(predictor, {"folder": str(dataset), "labels": labels_name, "cameras": list(inputs.cameras) or None,
                                         "obs_horizon": inputs.obs_horizon, "use_object_state": inputs.use_object_state}, ep, labels)
    names = [f"{arm} {j}" for arm in ("left", "right") for j in ("waist", "shoulder", "elbow", "forearm", "wrist", "wrist rot", "gripper")]
    fig, axes = plt.subplots(5, 3, figsize=(12, 11), sharex=True)
    t = np.arange(len(out["target"]))
    for d, ax in enumerate(axes.flat[:JOINTS]):
        ax.plot(t, out["qpos"][:, d], color="0.75", lw=1, label="demo joint state")
        ax.step(t, out["target"][:, d], where="post", color="k", lw=1.2, label="labelled $k_{j+1}$")
        ax.plot(t, out["predicted"][:, d], ".", ms=2, color="tab:red", label="predicted $k_{j+1}$")
        ax.set_title(names[d], fontsize=8)
    ax = axes.flat[JOINTS]
    ax.step(t, out["mode"], where="post", color="k", lw=1.2, label="labelled $m_{j+1}$")
    ax.plot(t, out["p_coordination"], ".", ms=2, color="tab:blue", label="predicted P(m=1)")
    ax.set_title("coordination mode", fontsize=8)
    ax.set_ylim(-0.05, 1.05)
    handles = [h for a in (axes.flat[0], ax) for h in a.get_legend_handles_labels()[0]]
    fig.legend(handles, [h.get_label() for h in handles], loc="lower center", ncols=5, fontsize=8)
    err = np.linalg.norm(out["predicted"] - out["target"], axis=1).mean()
    fig.suptitle(f"keypose predictor on held-out demo {key} (mean L2 error {err:.3f})")
    fig.tight_layout(rect=(0, 0.03, 1, 0.97))
    folder = run_dir / "report"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"keyposes_{key}.png"
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(buf.getvalue())
    tmp.replace(path)
    from bikc.results import fresh_writer

    writer = fresh_writer(folder)  # the report's own TensorBoard run, <method>/<run>/report
    writer.add_figure("eval/keyposes_predicted_vs_labelled", fig, global_step=predictor.checkpoint_step)
    writer.close()
    plt.close(fig)
    return path
