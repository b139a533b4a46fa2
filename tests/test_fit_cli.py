from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from bikc.config import load_config
from bikc.pipeline import dataset_dir

REPO = Path(__file__).resolve().parents[1]


def fit(*args: str, cwd: Path = REPO, tool: str = "fit.py", timeout: int = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(REPO / "tools" / tool), *args], cwd=cwd, capture_output=True, text=True, timeout=timeout
    )


def test_unknown_key_fails_cleanly():
    out = fit("--config", "configs/bikc_plus.yaml", "foo.bar=1")
    assert out.returncode == 2
    assert "unknown key 'foo'" in out.stderr and "valid keys" in out.stderr
    assert "Traceback" not in out.stderr


def test_misspelled_head_hints():
    out = fit("--config", "configs/bikc_plus.yaml", "trajectory.head.name=consistensy")
    assert out.returncode == 2
    assert "did you mean 'consistency'" in out.stderr and "Traceback" not in out.stderr


def test_evaluate_without_checkpoints_fails_clearly_after_saving_config(tmp_path):
    out = fit("--config", "configs/bikc_plus.yaml", f"run.root={tmp_path}", "run.name=r1", "stages=[evaluate]")
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert "no checkpoint at" in out.stderr and "run the fit stages first" in out.stderr
    assert (tmp_path / "transfer_cube" / "bikc_plus" / "r1" / "config.yaml").is_file()


@pytest.mark.slow
def test_record_and_label_stages_run_then_skip(tmp_path):
    common = (
        "--config", "configs/bikc_plus.yaml", f"run.root={tmp_path / 'runs'}", f"data.root={tmp_path / 'data'}",
        "stages=[record, label]", "data.episodes=2", "data.workers=1", "task.resolution=[32,40]",
    )
    out = fit(*common, "run.name=a")
    assert out.returncode == 0, out.stderr
    data = dataset_dir(load_config(REPO / "configs" / "bikc_plus.yaml", common[2:]))  # where fit.py records
    assert data.parent == tmp_path / "data" and data.name.startswith("transfer_cube_top_32x40_fast")
    assert (data / "manifest.json").is_file() and (data / "keyposes" / "sim_contact-coordination.json").is_file()
    run = tmp_path / "runs" / "transfer_cube" / "bikc_plus" / "a"
    assert '"episodes": 2' in (run / "record.json").read_text() and "keyposes_mean" in (run / "label.json").read_text()
    mtime = (data / "manifest.json").stat().st_mtime_ns
    out = fit(*common, "run.name=b")
    assert out.returncode == 0 and "already complete" in out.stderr and "up to date; skipping" in out.stderr
    assert (data / "manifest.json").stat().st_mtime_ns == mtime  # nothing re-recorded
    out = fit(*common, "run.name=c", "keyposes.min_gap=20")  # other settings: relabelled, demos untouched
    assert out.returncode == 0 and "up to date" not in out.stderr
    assert (data / "manifest.json").stat().st_mtime_ns == mtime


def test_print_config_and_list():
    out = fit("--config", "configs/dp.yaml", "--print-config")
    assert out.returncode == 0, out.stderr
    assert "name: ddpm" in out.stdout
    out = fit("--list")
    assert out.returncode == 0 and "consistency" in out.stdout and "sigma_max: float = 80.0" in out.stdout
    assert "heads (" in out.stdout


def test_console_scripts_and_one_command_line_grammar(tmp_path):
    """The installed entry points run the same tools as ``python tools/<x>.py``; every tool takes its
    key=value overrides before or after its options."""
    bindir = Path(sys.executable).parent
    for script in ("bikc-fit", "bikc-eval", "bikc-record", "bikc-label", "bikc-compare", "bikc-diagnose"):
        assert (bindir / script).is_file(), f"{script} is not installed next to {sys.executable} (pip install -e .)"
    out = subprocess.run([str(bindir / "bikc-fit"), "--list"], cwd=REPO, capture_output=True, text=True)
    assert out.returncode == 0 and "heads (" in out.stdout, out.stderr
    # an override after an option: parsed, then refused for the missing run folder (not "unrecognized arguments")
    out = subprocess.run([sys.executable, "tools/eval.py", "--run", str(tmp_path / "none"), "--label", "x", "evaluate.videos=0"],
                         cwd=REPO, capture_output=True, text=True)
    assert "unrecognized arguments" not in out.stderr and out.returncode == 2 and "none" in out.stderr, out.stderr


def test_help_documents_options():
    out = fit("--help")
    assert out.returncode == 0 and "--config" in out.stdout and "key=@fragment.yaml" in out.stdout


def test_plugin_dir_from_config_selects_a_plugin_head(tmp_path):
    plugdir = tmp_path / "myplugins"
    plugdir.mkdir()
    (plugdir / "gain_head.py").write_text(
        textwrap.dedent(
            """
            from dataclasses import dataclass
            from bikc.registry import HEADS
            from bikc.models.heads.regression import RegressionHead, RegressionConfig

            @dataclass
            class GainConfig(RegressionConfig):
                gain: float = 2.0

            @HEADS.register("gain_head", config=GainConfig)
            class GainHead(RegressionHead):
                pass
            """
        )
    )
    out = fit(
        "--config", str(REPO / "configs/bikc_plus.yaml"), f"plugin_dirs=[{plugdir}]",
        "trajectory.head={name: gain_head, gain: 3.0}", "--print-config", cwd=tmp_path,
    )
    assert out.returncode == 0, out.stderr
    assert "gain: 3.0" in out.stdout
    (plugdir / "gain_head.py").write_text("raise ValueError('boom')\n")
    out = fit("--config", str(REPO / "configs/bikc_plus.yaml"), f"plugin_dirs=[{plugdir}]", "--print-config", cwd=tmp_path)
    assert out.returncode == 2 and "gain_head.py failed to import: ValueError: boom" in out.stderr


TINY_STATE = (
    "task.cameras=[]", "keypose_predictor.encoder={name: state}", "trajectory.encoder={name: state}",
    "keypose_predictor.network={name: mlp, hidden_dims: [32]}", "trajectory.network={name: mlp, hidden_dims: [32]}",
    "train.max_steps=3", "train.batch_size=8", "train.val_episodes=1", "train.num_workers=0", "train.warmup_steps=1",
    "train.accelerator=cpu", "train.val_every_steps=3", "evaluate.episodes=2", "evaluate.seeds=1", "evaluate.workers=1",
    "evaluate.videos=1", "evaluate.video_resolution=[48,64]", "evaluate.device=cpu",
)


@pytest.mark.slow
def test_end_to_end_tiny_state_config_then_skip_and_invalidate(tmp_path):
    common = ("--config", "configs/bikc_plus.yaml", f"run.root={tmp_path / 'runs'}", f"data.root={tmp_path / 'data'}",
              "run.name=e2e", "data.episodes=3", "data.workers=1", *TINY_STATE, "keypose_predictor.max_steps=4",
              "train.threads=1")
    out = fit(*common, "train.snapshot_every_steps=2")  # kept snapshots change no weights: the skip below still skips
    assert out.returncode == 0, out.stderr[-3000:]
    assert "keypose_predictor: training on the CPU with 1 torch threads" in out.stderr
    assert "weights_only` was not set" not in out.stderr  # the final save says what it saves (the whole state)
    run = tmp_path / "runs" / "transfer_cube" / "bikc_plus" / "e2e"
    for level, metric, steps in (("keypose_predictor", "val/keypose_l2", 4), ("trajectory", "val/action_mse", 3)):
        info = json.loads((run / level / "fit.json").read_text())
        assert info["steps"] == steps and metric in info["metrics"]  # a level's own max_steps wins over train's
        assert (run / level / "checkpoints" / "last.ckpt").is_file()
        snaps = sorted(p.name for p in (run / level / "checkpoints").glob("snapshot-*.ckpt"))
        assert snaps == [f"snapshot-step={n}.ckpt" for n in range(2, steps + 1, 2)], snaps
        assert list((run / level).glob("events.out.tfevents.*"))  # TensorBoard names it <method>/<run>/<level>
    res = json.loads((run / "results.json").read_text())
    a = res["aggregate"]
    assert a["rollouts"] == 2 and len(res["episodes"]) == 2 and set(a["stages"]) == {"grasp", "lift", "transfer"}
    assert 0.0 <= a["overall"]["mean"] <= 1.0 and a["latency_ms"]["mean"] > 0
    assert all(e["policy"]["keyposes_predicted"] >= 1 for e in res["episodes"])  # the hierarchical controller ran
    assert res["keyposes"]["predicted_mean"] >= 1 and sum(res["keyposes"]["reached_histogram"].values()) == 2
    assert all(e["seed"] >= 1_000_000_000 for e in res["episodes"])  # evaluation seeds, never demo seeds
    assert a["stages"]["grasp"]["mean"] >= a["stages"]["lift"]["mean"] >= a["stages"]["transfer"]["mean"]  # cumulative
    assert len(a["overall_ci95"]) == 2 and a["overall_ci95"][0] <= a["overall"]["mean"] <= a["overall_ci95"][1]
    assert list((run / "eval" / "videos").glob("*.mp4")) and len(list((run / "eval").glob("events.out.tfevents.*"))) == 1
    assert len(list((run / "report").glob("events.out.tfevents.*"))) == 1
    # no terminal (captured output): no redrawn bars in the log, progress as log lines instead
    assert "Validation DataLoader" not in out.stdout and "it/s" not in out.stdout and "\r" not in out.stderr
    assert "trajectory: training from step 0 to 3" in out.stderr and "evaluate bikc_plus: 2/2 rollout (100%)" in out.stderr
    md = (run / "results.md").read_text()
    assert "| bikc_plus |" in md and "overall (%)" in md and list((run / "report").glob("keyposes_*.png"))
    assert "overall (%)" in out.stdout  # the table is printed
    # the same run drives the gymnasium env from a plain loop
    import gymnasium as gym

    import bikc.envs.gym  # noqa: F401
    from bikc.envs.gym import BikcPolicy

    policy = BikcPolicy.from_run(run)
    env = gym.make("bikc/TransferCube-v0", obs_type="state")
    obs, _ = env.reset(seed=1_000_000_000)
    policy.reset()
    for _ in range(12):  # past the first 8-action chunk
        action = policy(obs)
        assert action.shape == (14,) and np.all(np.isfinite(action))
        obs, *_ = env.step(action)
    assert env.observation_space.contains(obs) and policy.policy.events[0]  # Algorithm 1 predicted a keypose
    env.close()
    ckpt = run / "trajectory" / "checkpoints" / "last.ckpt"
    mtime = ckpt.stat().st_mtime_ns

    out = fit(*common)  # same config, same run folder: every stage is skipped
    assert out.returncode == 0, out.stderr[-3000:]
    for stage in ("fit_keypose", "fit_trajectory", "evaluate", "report"):
        assert f"stage {stage}: done with this config" in out.stderr
    assert ckpt.stat().st_mtime_ns == mtime

    out = fit(*common, "evaluate.eps=0.1")  # a deployment setting: only evaluate and report run again
    assert out.returncode == 0, out.stderr[-3000:]
    assert "stage fit_trajectory: done with this config" in out.stderr and ckpt.stat().st_mtime_ns == mtime
    assert "stage evaluate: redoing it (its config changed)" in out.stderr and "report: redoing it (evaluate was redone)" in out.stderr
    assert list(run.glob("results.json.replaced-*")) and (run / "results.json").is_file()

    out = fit(*common, "trajectory.network={name: mlp, hidden_dims: [16]}")  # the model changed: retrain it
    assert out.returncode == 0, out.stderr[-3000:]
    assert "stage fit_keypose: done with this config" in out.stderr
    assert "stage fit_trajectory: redoing it (its config changed)" in out.stderr
    assert "stage evaluate: redoing it (fit_trajectory was redone)" in out.stderr
    assert list(run.glob("trajectory.replaced-*/checkpoints/last.ckpt"))  # the old model is kept, not deleted
    assert (run / "trajectory" / "checkpoints" / "last.ckpt").is_file()

    out = fit(*common, "--force", "evaluate", "trajectory.network={name: mlp, hidden_dims: [16]}")  # options and overrides mix
    assert out.returncode == 0, out.stderr[-3000:]
    assert "stage fit_trajectory: done with this config" in out.stderr and "stage evaluate: redoing it (forced)" in out.stderr
    assert len(list((run / "eval").glob("events.out.tfevents.*"))) == 1  # an evaluation done again replaces its curves

    # tools/eval.py on the run's checkpoints (on tuning seeds, with the controller's options), tools/diagnose.py
    # and tools/compare.py over the method folder
    out = fit("--run", str(run), "evaluate.episodes=1", "evaluate.seed_set=tuning", "evaluate.repredict=chunk",
              "evaluate.reach_on=action", "evaluate.coordination_norm=joint", "--out", str(tmp_path / "ev"), tool="eval.py")
    assert out.returncode == 0, out.stderr[-3000:]
    ev = json.loads((tmp_path / "ev" / "results.json").read_text())
    assert ev["aggregate"]["rollouts"] == 1 and "| bikc_plus [tuning seeds] |" in out.stdout
    assert 900_000_000 <= ev["episodes"][0]["seed"] < 1_000_000_000 and ev["evaluate"]["repredict"] == "chunk"
    assert ev["episodes"][0]["action_step_rad"] > 0 and ev["aggregate"]["action_step_rad"]["mean"] > 0
    assert isinstance(ev["episodes"][0]["drops"], list) and 0 <= ev["aggregate"]["drop_rate"]["mean"] <= 1
    out = fit("--run", str(run), "--draws", "2", "--stride", "50", "--rollouts", "2", tool="diagnose.py")
    assert out.returncode == 0, out.stderr[-3000:]
    assert "keypose predictor (left / right arm" in out.stdout and "trajectory generator" in out.stdout
    diag = json.loads((run / "diagnose.json").read_text())
    # --rollouts: closed-loop rollouts on tuning seeds, traced step by step
    assert "closed-loop rollouts (2, tuning seeds from 900000000" in out.stdout and diag["rollouts"]["rollouts"] == 2
    traces = np.load(run / "rollouts_trace.npz")
    assert traces["seeds"].tolist() == [900_000_000, 900_000_001] and traces["seed900000000_new_chunk"][0]  # a chunk at t = 0
    assert traces["seed900000001_action"].shape[1] == 14 and not list(run.glob("*.tmp.npz"))
    assert diag["rollouts"]["per_rollout"][0]["step_at_new_chunk"] is not None
    # the rollouts' grasps against the 3 demonstrations' own: how far below the fingers the box hung in each
    held = diag["rollouts"]["holds_against_demonstrations"]["box"]
    assert held["demonstrations"] == 3 and 40 < held["median_mm"] < 90 and "box: the demonstrations hold it" in out.stdout
    lifted = sum("box" in r["holds"] for r in diag["rollouts"]["per_rollout"])
    assert sum(held[b]["rollouts"] for b in ("closer", "within", "farther")) == lifted  # every rollout that lifted it
    bad = fit("--run", str(run), "--rollouts", "-1", tool="diagnose.py")
    assert bad.returncode == 2 and "--rollouts must be >= 0" in bad.stderr and "Traceback" not in bad.stderr
    # --trace and --json elsewhere keep the first trace and figures: one rollout under an override
    before = (run / "rollouts_trace.npz").read_bytes()
    out = fit("--run", str(run), "--draws", "2", "--stride", "50", "--rollouts", "1", "--trace", str(tmp_path / "t" / "smooth.npz"),
              "--json", str(tmp_path / "t" / "smooth.json"), "evaluate.chunk_smoothing=3", tool="diagnose.py")
    assert out.returncode == 0, out.stderr[-3000:]
    assert np.load(tmp_path / "t" / "smooth.npz")["seeds"].tolist() == [900_000_000]
    assert json.loads((tmp_path / "t" / "smooth.json").read_text())["rollouts"]["rollouts"] == 1
    assert (run / "rollouts_trace.npz").read_bytes() == before and json.loads((run / "diagnose.json").read_text()) == diag
    for args, says in ((["--trace", "x.npz"], "give --rollouts N as well"), (["--rollouts", "1", "--trace", "x.csv"], "ending in .npz")):
        bad = fit("--run", str(run), *args, tool="diagnose.py")
        assert bad.returncode == 2 and says in bad.stderr and "Traceback" not in bad.stderr
    assert diag["keypose_predictor"]["random"]["l2_left"] > 0 and diag["keypose_predictor"]["draws"] == 2
    assert diag["trajectory"]["random"]["spread_std"] > 0 and "deterministic" in diag["trajectory"]
    # roughness of one draw and of the demonstrations, and the demonstrations' executed action step
    assert diag["trajectory"]["random"]["step_abs"] > 0 and diag["trajectory"]["demonstrated_step_abs"] > 0
    assert 0 < diag["demonstration_action_step_rad"] < 0.1 and "roughness: |a_(i+1) - a_i|" in out.stdout
    by = diag["keypose_predictor"]["by_keypose"]  # the errors split by target keypose add up to all samples
    assert min(map(int, by)) >= 1 and sum(row["samples"] for row in by.values()) == diag["keypose_predictor"]["samples"]
    assert "next keypose 1 (" in out.stdout
    assert diag["labels"]["episodes"] == 3 and diag["labels"]["substages"] > 0
    # labels that another config has written into the shared dataset since: refused, as training refuses them
    (side,) = (tmp_path / "data").glob("*/keyposes/sim_contact-coordination.json")
    original = side.read_text()
    stored = json.loads(original)
    stored["settings"]["min_gap"] += 1
    side.write_text(json.dumps(stored))
    bad = fit("--run", str(run), "--draws", "2", tool="diagnose.py")
    assert bad.returncode != 0 and "were written with other settings than this run's (keyposes.min_gap differ)" in bad.stderr
    assert "Traceback" not in bad.stderr
    side.write_text(original)
    out = fit(str(run.parent), "--out", str(tmp_path / "cmp" / "table"), tool="compare.py")
    assert out.returncode == 0, out.stderr[-3000:]
    assert "## transfer_cube" in out.stdout and "| bikc_plus |" in out.stdout
    assert (tmp_path / "cmp" / "table.md").is_file() and (tmp_path / "cmp" / "table_transfer_cube.png").stat().st_size > 1000


def test_a_run_with_several_generator_members_trains_each_with_its_own_seed_and_deploys_their_ensemble(tmp_path):
    """trajectory.members=2: member 0 in trajectory/, member 1 in trajectory/member-1/ (seed + 1000), both
    evaluated as one ensemble by the evaluate stage, tools/eval.py --run and the gymnasium wrapper;
    trajectory.members=1 at evaluation deploys member 0 alone."""
    import torch

    common = ("--config", "configs/bikc_plus.yaml", f"run.root={tmp_path / 'runs'}", f"data.root={tmp_path / 'data'}",
              "run.name=ens", "data.episodes=3", "data.workers=1", *TINY_STATE, "keypose_predictor.max_steps=2",
              "train.threads=1", "evaluate.videos=0", "trajectory.members=2")
    out = fit(*common)
    assert out.returncode == 0, out.stderr[-3000:]
    run = tmp_path / "runs" / "transfer_cube" / "bikc_plus" / "ens"
    assert "trajectory member 1 (seed 1000): 3 steps" in out.stderr
    ckpts = [run / "trajectory" / "checkpoints" / "last.ckpt", run / "trajectory" / "member-1" / "checkpoints" / "last.ckpt"]
    weights = [torch.load(c, map_location="cpu", weights_only=True)["state_dict"] for c in ckpts]
    shared = [k for k, v in weights[0].items() if v.dtype.is_floating_point and v.ndim == 2]
    assert shared and any(not torch.equal(weights[0][k], weights[1][k]) for k in shared)  # two seeds, two networks
    res = json.loads((run / "results.json").read_text())
    assert res["checkpoints"]["trajectory"] == [str(c) for c in ckpts] and res["aggregate"]["rollouts"] == 2

    out = fit(*common)  # done: nothing is trained again
    assert out.returncode == 0 and "stage fit_trajectory: done with this config" in out.stderr, out.stderr[-3000:]
    stamps = json.loads((run / "stages.json").read_text())
    del stamps["fit_trajectory"]["finished"]  # as if killed after the last member: the members trained stay
    (run / "stages.json").write_text(json.dumps(stamps))
    mtimes = [c.stat().st_mtime_ns for c in ckpts]
    out = fit(*common)
    assert out.returncode == 0 and "stage fit_trajectory: resuming an interrupted run" in out.stderr, out.stderr[-3000:]
    assert "trajectory member 1: trained before" in out.stderr and [c.stat().st_mtime_ns for c in ckpts] == mtimes
    for members, expect in ((None, ckpts), ("1", ckpts[:1])):
        extra = [] if members is None else [f"trajectory.members={members}"]
        dest = tmp_path / f"ev{members}"
        out = fit("--run", str(run), "evaluate.episodes=1", "evaluate.seed_set=tuning", *extra, "--out", str(dest), tool="eval.py")
        assert out.returncode == 0, out.stderr[-3000:]
        got = json.loads((dest / "results.json").read_text())["checkpoints"]["trajectory"]
        assert (got if isinstance(got, list) else [got]) == [str(c) for c in expect]

    out = fit(*common[:-1], "trajectory.members=3")  # a larger ensemble trains only the member it lacks
    assert out.returncode == 0 and "training member(s) 2" in out.stderr, out.stderr[-3000:]
    assert "trajectory member 1: trained before" in out.stderr and [c.stat().st_mtime_ns for c in ckpts] == mtimes
    third = run / "trajectory" / "member-2" / "checkpoints" / "last.ckpt"
    got = json.loads((run / "results.json").read_text())["checkpoints"]["trajectory"]
    assert third.is_file() and got == [str(c) for c in (*ckpts, third)]
    out = fit(*common)  # and a smaller one trains nothing: only the evaluation changes
    assert out.returncode == 0 and "stage fit_trajectory: done with this config" in out.stderr, out.stderr[-3000:]
    assert "stage evaluate: redoing it" in out.stderr and third.is_file()
    assert json.loads((run / "results.json").read_text())["checkpoints"]["trajectory"] == [str(c) for c in ckpts]

    out = fit("--run", str(run), "--member", "1", "--draws", "2", tool="diagnose.py")  # one member's diagnostics
    assert out.returncode == 0 and "trajectory generator (member 1 of 2," in out.stdout, out.stderr[-3000:]
    assert json.loads((run / "diagnose_member-1.json").read_text())["member"] == 1
    out = fit("--run", str(run), "--member", "2", tool="diagnose.py")
    assert out.returncode != 0 and "trajectory.members=2" in out.stderr and "Traceback" not in out.stderr, out.stderr[-2000:]

    from bikc.envs.gym import BikcPolicy
    from bikc.policy.ensemble import GeneratorEnsemble

    assert isinstance(BikcPolicy.from_run(run).policy.generator, GeneratorEnsemble)
    ckpts[1].unlink()  # a member missing: a clear error naming its folder
    out = fit("--run", str(run), "evaluate.episodes=1", "--out", str(tmp_path / "evx"), tool="eval.py")
    assert out.returncode != 0 and "member-1" in out.stderr and "Traceback" not in out.stderr, out.stderr[-2000:]

@pytest.mark.slow
def test_end_to_end_tiny_image_config(tmp_path):
    """Images from the top camera at 32x40, a narrow ResNet-18, one short epoch, 2 rollouts."""
    enc = "{name: resnet18, width: 8, feature_dim: 16, crop_ratio: 0.9}"
    out = fit("--config", "configs/bikc_plus.yaml", f"run.root={tmp_path / 'runs'}", f"data.root={tmp_path / 'data'}",
              "run.name=img", "data.episodes=2", "data.workers=1", "task.resolution=[32,40]", *TINY_STATE[1:],
              f"keypose_predictor.encoder={enc}", f"trajectory.encoder={enc}", "train.max_steps=2", "train.val_every_steps=2",
              "evaluate.videos=0", timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    run = tmp_path / "runs" / "transfer_cube" / "bikc_plus" / "img"
    res = json.loads((run / "results.json").read_text())
    assert res["aggregate"]["rollouts"] == 2 and res["checkpoint_step"] == 2
    cfg = (run / "config.yaml").read_text()
    assert "cameras:\n  - top" in cfg and "name: resnet18" in cfg


def test_task_shorthand_switches_the_task_and_keeps_its_settings():
    out = fit("--config", "configs/state/bikc_plus.yaml", "task=insertion", "--print-config")
    assert out.returncode == 0, out.stderr
    assert "name: insertion" in out.stdout and "cameras: []" in out.stdout
