"""Keypose plots: joint trajectories with keypose markers and shaded coordination intervals, the
contact timeline under them, and a strip of camera frames at the keyposes."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from bikc.data.shards import Episode, decode_jpeg

JOINT_NAMES = ["waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate", "gripper"]


def plot_episode(ep: Episode, label: dict[str, Any], out: str | Path, camera: str | None = None) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    qpos = ep.arrays["qpos"]
    T = len(qpos)
    steps, modes = label["steps"], label["modes"]
    cam = camera or (next(iter(ep.frames)) if ep.frames else None)
    contacts = label.get("contacts", [])
    rows = [3, 3, max(1.0, 0.35 * len(contacts) + 0.6)] + ([1.6] if cam else [])
    fig, axes = plt.subplots(len(rows), 1, figsize=(14, sum(rows) + 0.6), gridspec_kw={"height_ratios": rows})
    colors = plt.cm.tab10(np.arange(7))
    for k, (arm, ax) in enumerate(zip(("left", "right"), axes[:2], strict=True)):
        for j in range(7):
            ax.plot(qpos[:, 7 * k + j], color=colors[j], lw=1.2, label=JOINT_NAMES[j])
        for s, e in label["coordination"]["spans"]:
            ax.axvspan(s, e, color="tab:orange", alpha=0.2, lw=0)
        for t in label["arm_steps"][arm]:
            ax.scatter(np.full(7, t), qpos[t, 7 * k : 7 * k + 7], color=colors, s=18, zorder=3, edgecolor="k", lw=0.4)
        for t, m in zip(steps, modes, strict=True):
            ax.axvline(t, color="tab:red" if m else "0.5", lw=0.8, ls="-" if m else "--")
        ax.set_xlim(0, T - 1)
        ax.set_ylabel(f"{arm} arm (rad / gripper 0-1)")
        ax.grid(alpha=0.3)
    axes[0].legend(ncol=7, fontsize=8, loc="upper right")
    axes[0].set_title(
        f"{ep.key}: {len(steps)} keyposes (red: coordination mode, grey dashed: non-coordination); "
        f"orange: coordination intervals"
    )
    ax = axes[2]
    for i, c in enumerate(contacts):
        for s, e in c["runs"]:
            ax.broken_barh([(s, e - s + 1)], (i - 0.4, 0.8), color="tab:blue")
    ax.set_yticks(range(len(contacts)), [" - ".join(c["edge"]) for c in contacts], fontsize=8)
    for s, e in label["coordination"]["spans"]:
        ax.axvspan(s, e, color="tab:orange", alpha=0.2, lw=0)
    ax.set_xlim(0, T - 1)
    ax.set_xlabel("step (50 Hz)")
    ax.set_title("contact timeline", fontsize=9)
    if cam:
        frames = [decode_jpeg(ep.frames[cam][t]) for t in steps]
        strip = np.concatenate(frames, axis=1)
        axes[3].imshow(strip)
        w = frames[0].shape[1]
        axes[3].set_xticks([w * (i + 0.5) for i in range(len(steps))], [f"t={t}" for t in steps], fontsize=8)
        axes[3].set_yticks([])
        axes[3].set_title(f"{cam} camera at the keyposes", fontsize=9)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.stem + ".partial.png")
    fig.savefig(tmp, dpi=90)
    plt.close(fig)
    tmp.replace(out)
    return out
