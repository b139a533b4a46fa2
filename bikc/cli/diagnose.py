"""Offline diagnostics of a run on its held-out demonstrations: why does a policy fail?

Examples:
  python tools/diagnose.py --run runs/transfer_cube/bikc_plus/sweep
  python tools/diagnose.py --run runs/transfer_cube/cp/sweep --draws 8 --stride 2
  python tools/diagnose.py --run runs/transfer_cube/bikc_plus/sweep evaluate.eps=0.1 --json out.json
  python tools/diagnose.py --run runs/insertion/cp/sweep_s0 --rollouts 100
  python tools/diagnose.py --run runs/insertion/cp/sweep_s0 --rollouts 100 evaluate.chunk_smoothing=5 --trace smooth.npz

For the keypose predictor: per-arm L2 error of random samples (the paper's sampling) and of the
deterministic sample, the spread of random samples around their mean, and the fraction of samples
within eps by the reach rule. For the trajectory generator: the action error of random and
deterministic chunks and the spread of random chunks. For the labels: replaying each demonstration's
own joint states, how often the reach rule fires within a few steps of a sub-stage's start, or never.
With --rollouts N, closed-loop rollouts on tuning seeds with every step recorded: how rough the executed
actions are at new chunks and within them, how low lifted objects hang below the fingers, how far they
slide down the fingers after the lift, when drops begin, in successes against failures, and how the rollouts'
grasps succeed inside and outside the range the demonstrations held each object in; the demonstrations' own
slide beside the rollouts' (traces in <run>/rollouts_trace.npz, or the file --trace names).
Held-out episodes are the run's validation episodes (train.val_episodes, the last ones of the dataset).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from bikc.cli.common import console_script, plugin_dirs, setup_logging
from bikc.files import atomic_write_text
from bikc.robot import ARM


def _fmt(d: dict | None, keys: list[str]) -> str:
    return "–" if d is None else " / ".join(f"{d[k]:.3f}" for k in keys)


def main() -> int:
    p = argparse.ArgumentParser(prog="diagnose.py", description=__doc__.split("\n\n")[0], epilog=__doc__.split("\n\n", 1)[1],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run", type=Path, required=True, help="a run folder (config.yaml and checkpoints)")
    p.add_argument("--draws", type=int, default=8, help="random samples per observation (default 8)")
    p.add_argument("--stride", type=int, default=4, help="use every n-th step of the held-out episodes (default 4)")
    p.add_argument("--early", type=int, default=5, help="'fires early' means within this many steps of a sub-stage's start")
    p.add_argument("--split", choices=["val", "train"], default="val",
                   help="diagnose on the held-out episodes (default) or on the training episodes (over-fitting shows as a gap)")
    p.add_argument("--member", type=int, default=0,
                   help="which trajectory generator of a trajectory.members run to look at (default 0, trajectory/)")
    p.add_argument("--rollouts", type=int, default=0,
                   help="also trace this many closed-loop rollouts on tuning seeds (never evaluation seeds; default 0: none)")
    p.add_argument("--json", type=Path, help="also write the figures as JSON here (default <run>/diagnose.json)")
    p.add_argument("--trace", type=Path, help="with --rollouts: write the per-step traces here (default <run>/rollouts_trace.npz; "
                   "name another file to keep an earlier trace, e.g. one under other evaluate.* overrides)")
    p.add_argument("overrides", nargs="*", metavar="KEY=VALUE", help="config overrides (evaluate.eps, evaluate.checkpoint, ...)")
    args = p.parse_args()
    setup_logging()
    from bikc.config import load_config, raw_plugins, section
    from bikc.data.datamodule import episode_keys, split_keys
    from bikc.data.shards import read_episodes
    from bikc.diagnose import action_step, keypose_diagnostics, label_replay, trajectory_diagnostics
    from bikc.errors import BikcError
    from bikc.pipeline import check_labels_current, dataset_dir, labels_name, member_dir
    from bikc.plugins import load_plugins
    from bikc.policy.load import checkpoint_plugins, find_checkpoint, load_module

    config = args.run / "config.yaml"
    if not config.is_file():
        raise BikcError(f"{args.run} is not a run folder (no config.yaml)")
    modules, dirs = raw_plugins(config, args.overrides)
    cfg = load_config(config, args.overrides)
    ev = section(cfg, "evaluate")
    members = section(cfg, "trajectory").members
    if not 0 <= args.member < members:
        raise BikcError(f"--member {args.member}: {args.run} has trajectory.members={members} (members 0..{members - 1})")

    def trained(folder: Path):
        try:
            return find_checkpoint(folder, ev.checkpoint)
        except BikcError:
            print(f"{folder.relative_to(args.run)}: not trained in this run (no checkpoint); skipped")
            return None

    traj_ckpt = trained(member_dir(args.run, args.member))
    kp_ckpt = trained(args.run / "keypose_predictor") if cfg.trajectory.keypose != "none" else None
    if args.rollouts < 0:
        raise BikcError(f"--rollouts must be >= 0, got {args.rollouts}")
    if args.trace is not None and not args.rollouts:
        raise BikcError("--trace names where --rollouts' traces go: give --rollouts N as well")
    if args.trace is not None and args.trace.suffix != ".npz":
        raise BikcError(f"--trace {args.trace}: the traces are a NumPy .npz archive; name a file ending in .npz")
    if args.rollouts and traj_ckpt is None:
        raise BikcError(f"--rollouts: {args.run} has no trained trajectory generator to roll out")
    if traj_ckpt is None and kp_ckpt is None:
        raise BikcError(f"{args.run} has no trained model yet (run tools/fit.py first)")
    ckpts = [c for c in (traj_ckpt, kp_ckpt) if c is not None]
    load_plugins(plugin_dirs(dirs), list(dict.fromkeys([*modules, *(m for c in ckpts for m in checkpoint_plugins(c))])))
    folder = dataset_dir(cfg)
    train_keys, val_keys = split_keys(episode_keys(folder), cfg.train.val_episodes)
    chosen = val_keys if args.split == "val" else train_keys[: len(val_keys)]
    sidecar = labels_name(cfg)
    # the dataset's labels may be another config's since (a shared folder): refused as training refuses them
    labels = check_labels_current(cfg, folder)["episodes"] if sidecar else None
    # every demonstration, read once, where the label replay or the rollouts' holds need them all
    demonstrations = list(read_episodes(folder)) if labels is not None or args.rollouts else None
    held_out = [ep for ep in (demonstrations if demonstrations is not None else read_episodes(folder)) if ep.key in set(chosen)]
    eps = ev.eps
    report: dict = {"run": str(args.run), "member": args.member, "split": args.split, "episodes": chosen, "eps": eps}
    what = "held-out" if args.split == "val" else "training"
    print(f"run {args.run}: {len(held_out)} {what} episodes, every {args.stride}th step, eps {eps}")
    if kp_ckpt is not None:
        predictor = load_module(kp_ckpt, ema=ev.ema)
        kd = keypose_diagnostics(predictor, held_out, labels, str(folder), sidecar, eps, draws=args.draws,
                                 stride=args.stride, mode_threshold=ev.mode_threshold)
        report["keypose_predictor"] = kd
        r, d = kd["random"], kd.get("deterministic")
        print("keypose predictor (left / right arm, L2 over 7 joint values):")
        print(f"  random samples        error {_fmt(r, ['l2_left', 'l2_right'])}   spread {_fmt(r, ['spread_left', 'spread_right'])}"
              f"   within eps {_fmt(r, ['within_eps_left', 'within_eps_right'])}   by the reach rule {r['within_eps_rule']:.3f}")
        if d:
            print(f"  deterministic sample  error {_fmt(d, ['l2_left', 'l2_right'])}"
                  f"   within eps {_fmt(d, ['within_eps_left', 'within_eps_right'])}   by the reach rule {d['within_eps_rule']:.3f}")
        for i, row in kd["by_keypose"].items():
            rr, dd = row["random"], row.get("deterministic")
            line = f"    next keypose {i} ({row['samples']} samples): random {_fmt(rr, ['l2_left', 'l2_right'])}, rule {rr['within_eps_rule']:.3f}"
            if dd:
                line += f"; deterministic {_fmt(dd, ['l2_left', 'l2_right'])}, rule {dd['within_eps_rule']:.3f}"
            print(line)
            per = row["abs_error_per_joint"]
            print(f"      |error| per joint, left {' '.join(f'{v:.3f}' for v in per[:ARM])}; right {' '.join(f'{v:.3f}' for v in per[ARM:])}"
                  " (the last of each arm: gripper)")
        print(f"  mode accuracy {kd['mode_accuracy']:.3f}")
    if traj_ckpt is not None:
        generator = load_module(traj_ckpt, ema=ev.ema)
        td = trajectory_diagnostics(generator, held_out, labels, str(folder), sidecar, draws=max(2, args.draws // 2),
                                    stride=args.stride)
        report["trajectory"] = td
        r, d = td["random"], td.get("deterministic")
        which = f"member {args.member} of {members}, " if members > 1 else ""
        print(f"trajectory generator ({which}against the demonstrated chunks):")
        print(f"  random chunks         action MSE {r['action_mse']:.5f}   |first action error| {r['first_action_abs']:.4f}"
              f"   spread (std) {r['spread_std']:.4f}")
        print(f"  roughness: |a_(i+1) - a_i| within a random chunk {r['step_abs']:.4f} rad, within the demonstrated "
              f"chunks {td['demonstrated_step_abs']:.4f}")
        if d:
            print(f"  deterministic chunk   action MSE {d['action_mse']:.5f}   |first action error| {d['first_action_abs']:.4f}")
    demo_step = action_step(held_out)
    report["demonstration_action_step_rad"] = demo_step
    if demo_step is not None:
        print(f"the demonstrations' executed arm actions change by {demo_step:.4f} rad a step (compare action_step_rad "
              "in an evaluation's results.json)")
    if labels is not None:
        lr = label_replay(demonstrations, labels, eps, early=args.early)
        report["labels"] = lr
        print(f"labels replayed on the demonstrations' own joint states ({lr['episodes']} episodes, {lr['substages']} sub-stages):")
        print(f"  the reach rule fires within {lr['early_steps']} steps of a sub-stage's start in {lr['fires_early']}, "
              f"never in {lr['never_fires']}; median (fire step - keypose step) {lr['fire_minus_keypose_step_median']}")
        print(f"  median (fire step - keypose step) per keypose: {lr['fire_minus_keypose_step_by_keypose']}")
        print(f"  keyposes per episode: {lr['keyposes_per_episode']}")
    if args.rollouts:
        report["rollouts"] = _trace_rollouts(args.run, cfg, args.rollouts, demonstrations,
                                             args.trace or args.run / "rollouts_trace.npz")
    stem = "diagnose" + ("" if args.split == "val" else "_train") + (f"_member-{args.member}" if args.member else "")
    out = atomic_write_text(args.json or args.run / f"{stem}.json", json.dumps(report, indent=2) + "\n")
    print(f"figures: {out}")
    return 0

def _trace_rollouts(run: Path, cfg, n: int, demonstrations: list, out: Path) -> dict:
    """Closed-loop rollouts of the run's deployed policy on tuning seeds with every step recorded: prints what
    they say about the failures, writes the traces to `out` (an .npz), returns the figures."""
    import numpy as np

    from bikc.config import section
    from bikc.data.record import eval_seeds
    from bikc.diagnose import demonstration_hold_details, hold_values, rollout_diagnostics
    from bikc.envs.runner import RolloutSpec, evaluate
    from bikc.pipeline import policy_plugin_set, run_checkpoints
    from bikc.policy.load import build_policy
    from bikc.progress import progress_bar
    from bikc.registry import TASKS, to_container
    from bikc.results import worker_threads

    ev = section(cfg, "evaluate")
    trajectory, keypose = run_checkpoints(cfg, run)
    policy = build_policy(ev, trajectory, keypose, n_action_steps=cfg.trajectory.n_action_steps, seed=cfg.seed)
    task = to_container(cfg.task)
    stages = list(TASKS.get(task["name"], where="task.name").cls.stages)
    seeds = eval_seeds(n, offset=ev.seed_offset, seed_set="tuning")
    spec = RolloutSpec(task=task, seeds=seeds, workers=ev.workers, batch_size=ev.batch_size, threads=worker_threads(ev.workers),
                       trace=True, setup=policy_plugin_set(cfg, policy))
    with progress_bar(total=n, desc="traced rollouts", unit="rollout") as bar:
        episodes = evaluate(policy, spec, advance=bar.update)["episodes"]
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp.npz")
    np.savez_compressed(tmp, seeds=np.asarray(seeds), success=np.asarray([e["success"] for e in episodes]),
                        **{f"seed{e['seed']}_{k}": v for e in episodes for k, v in e["trace"].items()})
    tmp.replace(out)
    demos = slides = None
    objects = episodes[0].get("trace_objects") if episodes else None
    if objects and "fingers" in episodes[0]["trace"]:  # the demonstrations' own holds, the same measure
        env = TASKS.build(task, where="task")
        try:
            if hasattr(env, "fingers_for"):  # a task of a plugin may not place fingers for recorded states
                details = demonstration_hold_details(demonstrations, env, objects)
                demos, slides = hold_values(details), hold_values(details, "slid_mm")
        finally:
            env.close()
    rd = rollout_diagnostics(episodes, stages, demonstrations=demos, demonstration_slides=slides)
    ok, bad = rd["successes_summary"], rd["failures_summary"]

    def mm(d: dict) -> str:
        return ", ".join(f"{k} {v:.0f} mm" for k, v in d.items() if v is not None) or "–"

    def r4(v) -> str:
        return "–" if v is None else f"{v:.4f}"

    print(f"closed-loop rollouts ({n}, tuning seeds from {seeds[0]}; evaluate.* settings of the run): "
          f"{rd['successes']} succeed; failures by the last stage reached {rd['failures_by_stages_reached'] or '–'}")
    for name, g in (("successes", ok), ("failures", bad)):
        print(f"  {name} ({g['rollouts']}, {g['with_a_drop']} with a drop): executed |a_t - a_(t-1)| {r4(g['action_step'])} rad, "
              f"at a new chunk {r4(g['step_at_new_chunk'])}, within a chunk {r4(g['step_within_chunk'])}; "
              f"lifted objects hang below the fingers by {mm(g['below_fingers_mm'])} (medians)")
    if demos is not None and not any(demos):
        print("  no demonstration lifts an object: no holds to compare the rollouts' with")
    for name, h in rd.get("holds_against_demonstrations", {}).items():
        lo, hi = h["range_mm"]
        bands = "; ".join(f"{label} {h[b]['successes']} of {h[b]['rollouts']} succeed"
                          for b, label in (("closer", f"closer than {lo:.0f} mm"), ("within", "within"),
                                           ("farther", f"farther than {hi:.0f} mm")))
        print(f"  {name}: the demonstrations hold it {lo:.0f}-{hi:.0f} mm below the fingers ({h['percentiles'][0]:.0f}-"
              f"{h['percentiles'][1]:.0f}% of {h['demonstrations']}, median {h['median_mm']:.0f}); rollouts {bands}")
    slid = {n: (ok["slid_mm"].get(n), bad["slid_mm"].get(n)) for n in sorted(set(ok["slid_mm"]) | set(bad["slid_mm"]))}
    if any(v is not None for pair in slid.values() for v in pair):
        in_demos = rd.get("slid_in_demonstrations_mm", {})

        def mm1(v) -> str:
            return "–" if v is None else f"{v:.1f} mm"

        print("  slid down in the fingers between the lift's first 25 steps and 75-100 steps on (medians; successes / "
              "failures / demonstrations): " + "; ".join(f"{n} {mm1(a)} / {mm1(b)} / {mm1(in_demos.get(n))}" for n, (a, b) in slid.items()))
    if rd["fall_onset_median"] is not None:
        print(f"  falls begin at step {rd['fall_onset_median']:.0f} (median); executed |a_t - a_(t-1)| over the "
              f"{rd['window']} steps before them {r4(rd['action_step_before_falls'])} rad")
    print(f"  per-step traces (qpos, object_state, action, fingers, new_chunk per rollout): {out}")
    return rd


cli = console_script(main)


if __name__ == "__main__":
    cli()
