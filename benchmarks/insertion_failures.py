#!/usr/bin/env python
"""How traced Insertion rollouts fail, and how well the peg meets the socket's opening.

Usage: python benchmarks/insertion_failures.py RUN/rollouts_trace.npz [--json OUT]

Reads the per-step traces ``tools/diagnose.py --run RUN --rollouts N`` writes (object poses and finger
positions of every step) and sorts each failed rollout into one class, the first that applies:

* ``not lifted``: the peg or the socket never rose 3 cm above the table;
* ``dropped``: both were lifted, and the peg or the socket ends below 3 cm;
* ``peg turned``: the peg's axis ends more than 20 degrees off the socket's (it pivoted in the fingers);
* ``jammed``: the peg's tip is inside the socket's 12 cm sleeve but short of the pin;
* ``elsewhere``: none of these (the peg never got into the sleeve).

For every rollout whose peg reaches the sleeve's mouth (the peg's centre 12.5 cm from the socket's along the
socket's axis), it also gives the peg's offset from the socket's axis there (socket frame, across: y and z;
the sleeve leaves 8 mm each side of the 2 cm peg) and, five steps earlier, how far each object hangs below its
gripper's fingers: the medians and 10-90% ranges for successes and failures, and the correlation of the
vertical offset with each hang. Geometry from gym-aloha's insertion scene: peg 12 x 2 x 2 cm, socket sleeve
12 cm long, 3.6 cm inside, pin 8 cm long at its centre; the peg's centre sits 10 cm from the socket's when it
touches the pin. Nothing is simulated; a 300-rollout trace takes a few seconds.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bikc.envs.rotations import quat_conj, quat_rotate  # noqa: E402

LIFT_M = 0.03  # above the table: lifted
MOUTH_M = 0.125  # peg centre to socket centre along the socket's axis at the sleeve's mouth
SLEEVE_M = 0.12  # peg centre closer than this: its tip is inside the sleeve
PIN_M = 0.1005  # peg centre at the pin (10 cm, and half a millimetre of contact)
TURNED_DEG = 20.0
CLASSES = ("not lifted", "dropped", "peg turned", "jammed", "elsewhere")


def rollout_geometry(object_state: np.ndarray) -> dict[str, np.ndarray]:
    """Per step: the peg's centre in the socket's frame (T, 3) and the angle (deg) between their axes."""
    o = np.asarray(object_state, dtype=np.float64)
    peg, peg_q, sock, sock_q = o[:, 0:3], o[:, 3:7], o[:, 7:10], o[:, 10:14]
    rel = quat_rotate(quat_conj(sock_q), peg - sock)
    x = np.tile([1.0, 0.0, 0.0], (len(o), 1))
    axis = quat_rotate(quat_conj(sock_q), quat_rotate(peg_q, x))
    angle = np.degrees(np.arccos(np.clip(np.abs(axis[:, 0]), 0.0, 1.0)))
    return {"rel": rel, "angle": angle}


def classify(object_state: np.ndarray, success: bool) -> str | None:
    """The failure class of one rollout (None for a success)."""
    if success:
        return None
    o = np.asarray(object_state, dtype=np.float64)
    peg_z, sock_z = o[:, 2], o[:, 9]  # the table's top is at z = 0
    if peg_z.max() < LIFT_M or sock_z.max() < LIFT_M:
        return "not lifted"
    if peg_z[-1] < LIFT_M or sock_z[-1] < LIFT_M:
        return "dropped"
    g = rollout_geometry(o[-1:])
    if g["angle"][0] > TURNED_DEG:
        return "peg turned"
    x = g["rel"][0, 0]
    if PIN_M < abs(x) < SLEEVE_M and np.hypot(*g["rel"][0, 1:]) < 0.018:
        return "jammed"
    return "elsewhere"


def mouth_entry(object_state: np.ndarray, fingers: np.ndarray | None, before: int = 5) -> dict[str, float] | None:
    """Where the peg meets the sleeve's mouth: its offset across the socket's axis (m) and, ``before`` steps
    earlier, how far each object hangs below its gripper's fingers (m); None if it never gets there."""
    o = np.asarray(object_state, dtype=np.float64)
    rel = rollout_geometry(o)["rel"]
    near = np.flatnonzero((np.abs(rel[:, 0]) < MOUTH_M) & (np.abs(rel[:, 1]) < 0.05) & (np.abs(rel[:, 2]) < 0.05))
    if not near.size:
        return None
    t = int(near[0])
    out = {"step": float(t), "y": float(rel[t, 1]), "z": float(rel[t, 2])}
    if fingers is not None:
        f = np.asarray(fingers, dtype=np.float64)
        s = max(0, t - before)
        out["peg_hang"] = float(f[s, 1, 2] - o[s, 2])  # the right gripper holds the peg
        out["socket_hang"] = float(f[s, 0, 2] - o[s, 9])
    return out


def _band(values: list[float]) -> dict[str, float] | None:
    if not values:
        return None
    v = np.asarray(values)
    return {"median": float(np.median(v)), "p10": float(np.percentile(v, 10)), "p90": float(np.percentile(v, 90))}


def summarize(traces: dict[str, np.ndarray]) -> dict:
    """The figures for one trace file's arrays (as ``np.load`` gives them)."""
    seeds, success = [int(s) for s in traces["seeds"]], [bool(x) for x in traces["success"]]
    classes = dict.fromkeys(CLASSES, 0)
    per: list[dict] = []
    for s, ok in zip(seeds, success, strict=True):
        o = traces[f"seed{s}_object_state"]
        f = traces.get(f"seed{s}_fingers")
        c = classify(o, ok)
        if c is not None:
            classes[c] += 1
        per.append({"seed": s, "success": ok, "class": c, "entry": mouth_entry(o, f)})
    entry: dict = {}
    for name, want in (("successes", True), ("failures", False)):
        rows = [r["entry"] for r in per if r["success"] == want and r["entry"] is not None]
        entry[name] = {"rollouts": len(rows), **{k: _band([r[k] for r in rows if k in r]) for k in ("y", "z", "peg_hang", "socket_hang")}}
    rows = [r["entry"] for r in per if r["entry"] is not None and "socket_hang" in r["entry"]]
    corr = {}
    if len(rows) > 2:
        z = np.array([r["z"] for r in rows])
        for k in ("peg_hang", "socket_hang"):
            v = np.array([r[k] for r in rows])
            corr[k] = float(np.corrcoef(z, v)[0, 1]) if z.std() > 0 and v.std() > 0 else None
    band = {}
    if rows:  # success by the entry's vertical offset
        for lo, hi in ((-1.0, -0.008), (-0.008, 0.008), (0.008, 1.0)):
            g = [r for r in per if r["entry"] is not None and lo <= r["entry"]["z"] < hi]
            band[f"{lo * 1000:+.0f}..{hi * 1000:+.0f} mm"] = {"rollouts": len(g), "successes": sum(r["success"] for r in g)}
    return {"rollouts": len(seeds), "successes": sum(success), "failure_classes": classes, "entry": entry,
            "entry_z_correlation": corr, "success_by_entry_z": band, "per_rollout": per}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("trace", type=Path, help="a rollouts_trace.npz of an Insertion run (tools/diagnose.py --rollouts N)")
    p.add_argument("--json", type=Path, help="also write the figures as JSON here")
    args = p.parse_args()
    if not args.trace.is_file():
        raise SystemExit(f"{args.trace}: no such file (tools/diagnose.py --run RUN --rollouts N writes RUN/rollouts_trace.npz)")
    with np.load(args.trace, allow_pickle=False) as z:
        traces = {k: z[k] for k in z.files}
    if "seeds" not in traces or "success" not in traces:
        raise SystemExit(f"{args.trace}: not a rollout trace (no 'seeds' / 'success' arrays)")
    missing = [s for s in traces["seeds"] if f"seed{s}_object_state" not in traces]
    if missing:
        raise SystemExit(f"{args.trace}: no object_state for seed(s) {missing[:5]}")
    width = traces[f"seed{traces['seeds'][0]}_object_state"].shape[1]
    if width != 14:
        raise SystemExit(f"{args.trace}: object_state has {width} values a step, not Insertion's 14 (peg and socket poses)")
    res = summarize(traces)

    def mm(b) -> str:
        return "–" if b is None else f"{b['median'] * 1000:.1f} mm ({b['p10'] * 1000:.1f} to {b['p90'] * 1000:.1f})"

    print(f"{args.trace}: {res['successes']} of {res['rollouts']} succeed; failures: "
          + ", ".join(f"{k} {v}" for k, v in res["failure_classes"].items()))
    for name in ("successes", "failures"):
        e = res["entry"][name]
        print(f"  {name} at the sleeve's mouth ({e['rollouts']}): offset across y {mm(e['y'])}, z {mm(e['z'])}; "
              f"5 steps before, the peg hangs {mm(e['peg_hang'])} below the right fingers, the socket {mm(e['socket_hang'])} "
              "below the left (median, 10-90%)")
    c = res["entry_z_correlation"]
    if c:
        print("  correlation of the vertical offset with the peg's hang "
              f"{c.get('peg_hang') if c.get('peg_hang') is None else round(c['peg_hang'], 2)}, with the socket's "
              f"{c.get('socket_hang') if c.get('socket_hang') is None else round(c['socket_hang'], 2)}")
    if res["success_by_entry_z"]:
        print("  success by vertical offset at the mouth (the sleeve leaves 8 mm each side): "
              + "; ".join(f"{k}: {v['successes']} of {v['rollouts']}" for k, v in res["success_by_entry_z"].items()))
    if args.json:
        args.json.write_text(json.dumps(res, indent=2) + "\n")
        print(f"figures: {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
