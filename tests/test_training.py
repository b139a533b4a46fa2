from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

import bikc.builtins  # noqa: F401
from bikc.data.datamodule import BikcDataModule, DataSpec, chunk_indices, substage_index
from bikc.keyposes.label import label_dataset, load_preset
from bikc.models.keypose_predictor import KeyposePredictor
from bikc.models.training import make_trainer
from bikc.models.trajectory_generator import TrajectoryGenerator

REPO = Path(__file__).resolve().parents[1]
LABELS = "sim_contact-coordination"


@pytest.fixture(scope="module")
def shard(copy_recorded):
    """Three recorded, labelled transfer_cube episodes with a small top camera (two train, one val)."""
    folder = copy_recorded("train")
    label_dataset(folder, load_preset(None, "transfer_cube", [], REPO))
    return folder


def test_chunks_never_cross_a_substage_boundary():
    j, bound = substage_index([0, 10, 30, 49], 50)
    assert j[0] == 0 and j[9] == 0 and j[10] == 1 and j[49] == 2 and bound[5] == 10 and bound[49] == 50
    assert chunk_indices(5, 8, 10).tolist() == [5, 6, 7, 8, 9, 9, 9, 9]  # padded with a_{t_{j+1}-1}
    assert chunk_indices(45, 8, 50).tolist() == [45, 46, 47, 48, 49, 49, 49, 49]


def test_reach_boundaries_move_switches_to_where_the_reach_rule_fires():
    import numpy as np

    from bikc.reach import reach_boundaries

    q = np.zeros((50, 14), np.float32)
    q[:, 0] = np.linspace(0.0, 1.0, 50)  # the left arm moves; the right one stays at 0
    q[:, 7] = np.linspace(0.0, 2.0, 50)
    kp = np.zeros((4, 14), np.float32)
    kp[1, 0], kp[1, 7] = q[20, 0], 9.0  # sub-stage 1: only the left arm can reach (either arm suffices)
    kp[2, 0], kp[2, 7] = q[40, 0], q[40, 7]  # coordination: both arms must be within eps
    kp[3] = 5.0
    steps = [0, 25, 45, 49]
    out = reach_boundaries(q, steps, kp, np.array([0, 0, 1, 0]), eps=0.05)
    assert out[0] == 0 and out[-1] == 49
    assert 17 <= out[1] < 25 and abs(q[out[1], 0] - kp[1, 0]) < 0.05 and abs(q[out[1] - 1, 0] - kp[1, 0]) >= 0.05
    assert out[1] < out[2] <= 45 and np.hypot(q[out[2], 0] - kp[2, 0], 0) < 0.05 and abs(q[out[2], 7] - kp[2, 7]) < 0.05
    kp[2, 7] = 9.0  # never reached: the labelled step stays
    assert reach_boundaries(q, steps, kp, np.array([0, 0, 1, 0]), eps=0.05)[2] == 45
    kp[2, 7], kp[2, 13] = q[40, 7], 9.0  # the right gripper far off: only a test without the grippers fires
    assert reach_boundaries(q, steps, kp, np.array([0, 0, 1, 0]), eps=0.05)[2] == 45
    assert reach_boundaries(q, steps, kp, np.array([0, 0, 1, 0]), eps=0.05, joints="arm")[2] == out[2]


def test_the_sub_stage_clock_counts_steps_since_the_sub_stage_began_and_conditions_the_generator(shard):
    import numpy as np

    from bikc.data.datamodule import EpisodeSamples
    from bikc.data.shards import read_episodes

    labels = json.loads((Path(shard) / "keyposes" / f"{LABELS}.json").read_text())["episodes"]
    ep = next(iter(read_episodes(shard)))
    for switch_eps in (None, 0.06):
        spec = DataSpec(folder=str(shard), labels=LABELS, switch_eps=switch_eps)
        samples = list(EpisodeSamples(spec, labels)(ep))
        tau = np.array([s["stage_time"] for s in samples])
        changed = [t for t in range(1, len(samples)) if not np.array_equal(samples[t]["keypose_next"], samples[t - 1]["keypose_next"])]
        assert tau[0] == 0 and changed and all(tau[t] == 0 for t in changed)  # 0 where each sub-stage begins
        assert all(tau[t] == tau[t - 1] + 1 for t in range(1, len(tau)) if t not in changed)
    flat = list(EpisodeSamples(DataSpec(folder=str(shard)), None)(ep))
    assert [s["stage_time"] for s in flat] == list(range(len(flat)))  # no keyposes: one sub-stage, the episode

    dm = BikcDataModule(DataSpec(folder=str(shard), labels=LABELS, val_episodes=1, batch_size=4))
    dm.setup()
    spec, enc, _, train = _modules(dm, False)
    net = {"name": "mlp", "hidden_dims": [32], "input_gain": True}
    gen = TrajectoryGenerator({"keypose": "next", "horizon": 16, "encoder": enc, "network": net, "head": {"name": "consistency"},
                               "clock_steps": 100}, spec, dm.stats, train)
    batch = next(iter(dm.val_dataloader()))
    early, late = (gen.condition({**batch, "stage_time": torch.full((len(batch["state"]),), v)}) for v in (0, 150))
    assert torch.equal(early[:, -14:], late[:, -14:])  # the keypose stays last, where the networks look for it
    assert (early[:, -15] == -1).all() and (late[:, -15] == 1).all()  # 0 -> -1, clamped at clock_steps -> 1
    with pytest.raises(KeyError, match="clock_steps"):
        gen.condition({k: v for k, v in batch.items() if k != "stage_time"})
    # tools/diagnose.py's generator figures give such a generator its clock, on the sub-stages it trained on
    from bikc.diagnose import _spec_for, trajectory_diagnostics

    out = trajectory_diagnostics(gen, [ep], labels, str(shard), LABELS, draws=1, stride=50)
    assert out["samples"] == len(range(0, ep.length, 50)) and np.isfinite(out["random"]["action_mse"])
    aligned = TrajectoryGenerator({"keypose": "next", "horizon": 16, "encoder": enc, "network": net, "head": {"name": "consistency"},
                                   "switch_eps": 0.06}, spec, dm.stats, train)
    assert _spec_for(aligned, "trajectory", str(shard), LABELS).switch_eps == 0.06 and _spec_for(gen, "trajectory", str(shard), LABELS).switch_eps is None


def test_split_is_by_episode_and_normalization_uses_training_data_only(shard):
    dm = BikcDataModule(DataSpec(folder=str(shard), labels=LABELS, val_episodes=1, batch_size=8))
    dm.setup()
    assert len(dm.train_keys) == 2 and len(dm.val_keys) == 1 and not set(dm.train_keys) & set(dm.val_keys)
    val_eps = {int(b) for batch in dm.val_dataloader() for b in batch["episode"]}
    train_eps = {int(b) for batch in dm.train_dataloader() for b in batch["episode"]}
    assert val_eps == {2} and train_eps == {0, 1}
    import numpy as np

    from bikc.data.shards import read_episodes

    eps = list(read_episodes(shard))
    train_min = np.minimum(eps[0].arrays["action"].min(0), eps[1].arrays["action"].min(0))
    assert dm.stats["action"][0] == train_min.tolist()  # fitted on episodes 0 and 1 only


def _modules(dm, images: bool):
    spec = {"state_dim": dm.meta["state_dim"], "obs_horizon": 2, "cameras": ["top"] if images else [],
            "image_shape": tuple(dm.meta["image_shape"])}
    enc = {"name": "resnet18", "width": 8, "feature_dim": 16} if images else {"name": "state"}
    net = {"name": "unet1d", "down_dims": [16, 32, 64]}
    train = {"max_steps": 20, "warmup_steps": 2}
    return spec, enc, net, train


@pytest.mark.parametrize("images", [False, True], ids=["state", "images"])
def test_fast_dev_run_both_modules(shard, images, tmp_path):
    for mode in ("trajectory", "keypose"):
        dm = BikcDataModule(DataSpec(folder=str(shard), mode=mode, labels=LABELS, cameras=["top"] if images else None,
                                     val_episodes=1, batch_size=4))
        dm.setup()
        spec, enc, net, train = _modules(dm, images)
        if mode == "trajectory":
            model = TrajectoryGenerator({"keypose": "next", "horizon": 16, "encoder": enc, "network": net,
                                         "head": {"name": "consistency"}}, spec, dm.stats, train)
            metric = "val/action_mse"
        else:
            model = KeyposePredictor({"encoder": enc, "network": net, "head": {"name": "consistency"}}, spec, dm.stats, train)
            metric = "val/keypose_l2"
        trainer = make_trainer(tmp_path / mode, max_steps=20, monitor=metric, fast_dev_run=2, accelerator="cpu", progress=False)
        trainer.fit(model, datamodule=dm)
        assert trainer.global_step == 2 and metric in trainer.callback_metrics
        assert torch.isfinite(trainer.callback_metrics["train/loss"])


def test_resume_continues_the_step_count_and_ema(shard, tmp_path):
    dm = BikcDataModule(DataSpec(folder=str(shard), labels=LABELS, val_episodes=1, batch_size=8))
    dm.setup()
    spec, enc, net, train = _modules(dm, False)
    build = lambda: TrajectoryGenerator({"keypose": "next", "horizon": 16, "encoder": enc, "network": net,  # noqa: E731
                                         "head": {"name": "consistency"}}, spec, dm.stats, {**train, "max_steps": 8})
    first = make_trainer(tmp_path, max_steps=4, monitor="val/action_mse", accelerator="cpu", progress=False, snapshot_every_steps=2)
    first.fit(build(), datamodule=dm)
    for n in (2, 4):  # train.snapshot_every_steps: kept checkpoints, each with its EMA weights
        snap = torch.load(tmp_path / "checkpoints" / f"snapshot-step={n}.ckpt", weights_only=False)
        assert snap["global_step"] == n and "ema_state_dict" in snap
    ckpt = tmp_path / "checkpoints" / "last.ckpt"
    state = torch.load(ckpt, weights_only=False)
    assert state["global_step"] == 4 and "ema_state_dict" in state
    ema_state = next(v for k, v in state["callbacks"].items() if k.startswith("EMA"))
    assert ema_state["updates"] == 4
    second = make_trainer(tmp_path, max_steps=8, monitor="val/action_mse", accelerator="cpu", progress=False)
    model = build()
    second.fit(model, datamodule=dm, ckpt_path=str(ckpt))
    assert second.global_step == 8
    ema = next(c for c in second.callbacks if type(c).__name__ == "EMA")
    assert ema.updates == 8  # the average continued, not restarted
    sched = second.lr_scheduler_configs[0].scheduler
    assert sched.last_epoch == 8  # the schedule continued too


@pytest.mark.slow
def test_two_process_ddp_sees_disjoint_samples(shard, tmp_path):
    out = subprocess.run([sys.executable, str(REPO / "tests/_ddp_script.py"), str(shard), str(tmp_path)],
                         capture_output=True, text=True, timeout=600, cwd=REPO)
    assert out.returncode == 0, out.stderr[-3000:]
    ranks = [json.loads((tmp_path / f"rank{r}.json").read_text()) for r in (0, 1)]
    a, b = ({tuple(x) for x in r["ids"]} for r in ranks)
    assert a and b and not (a & b)  # disjoint samples
    assert len(ranks[0]["ids"]) == len(ranks[1]["ids"])  # the same number of batches on each rank


def test_loader_workers_see_disjoint_episodes(shard):
    dm = BikcDataModule(DataSpec(folder=str(shard), labels=LABELS, val_episodes=1, batch_size=8, num_workers=2))
    dm.setup()
    seen = [(int(e), int(t)) for batch in dm.train_dataloader() for e, t in zip(batch["episode"], batch["t"], strict=True)]
    assert len(seen) == len(set(seen))  # no sample twice in an epoch
    assert {e for e, _ in seen} == {0, 1}  # both training episodes, one per worker


@pytest.mark.parametrize("workers", [0, 2])
def test_image_loader_reshuffles_every_epoch_and_a_resumed_run_sees_the_same_order(shard, workers):
    """The image stream with persistent workers: every epoch a new order of the same samples, and a stream
    started at epoch 1 (a resumed run) serves what the uninterrupted one served in its second epoch."""

    def order(loader):
        return [(int(e), int(t)) for batch in loader for e, t in zip(batch["episode"], batch["t"], strict=True)]

    spec = DataSpec(folder=str(shard), labels=LABELS, cameras=["top"], val_episodes=1, batch_size=8, num_workers=workers)
    dm = BikcDataModule(spec)
    dm.setup()
    loader = dm.train_dataloader()
    assert loader.persistent_workers == (workers > 0)
    first, second = order(loader), order(loader)
    assert sorted(first) == sorted(second) and len(set(first)) == len(first)
    assert first != second  # reshuffled (before: the same order every epoch)
    resumed = BikcDataModule(spec)
    resumed.setup()
    per_epoch = len(first) // spec.batch_size
    resumed.load_state_dict({"global_step": per_epoch})  # resumed at the start of epoch 1
    assert order(resumed.train_dataloader()) == second


@pytest.mark.parametrize("switches", [{"precision": "bf16-mixed"}, {"channels_last": True},
                                      pytest.param({"compile": True}, marks=pytest.mark.slow)],  # inductor compiles for a while
                         ids=["bf16-mixed", "channels_last", "compile"])
def test_precision_and_layout_switches_train_on_cpu(shard, switches, tmp_path):
    """train.precision / channels_last / compile: two real steps of the image trajectory generator on the CPU."""
    from bikc.config import TrainSection

    dm = BikcDataModule(DataSpec(folder=str(shard), labels=LABELS, cameras=["top"], val_episodes=1, batch_size=4))
    dm.setup()
    spec, enc, net, train = _modules(dm, True)
    model = TrajectoryGenerator({"keypose": "next", "horizon": 16, "encoder": enc, "network": net, "head": {"name": "consistency"}},
                                spec, dm.stats, {**train, **switches})
    names = sorted(k for k, _ in model.named_parameters())
    trainer = make_trainer(tmp_path, max_steps=20, monitor="val/action_mse", fast_dev_run=2, accelerator="cpu", progress=False,
                           precision=switches.get("precision", "32"))
    trainer.fit(model, datamodule=dm)
    assert trainer.global_step == 2 and torch.isfinite(trainer.callback_metrics["train/loss"])
    assert sorted(k for k, _ in model.named_parameters()) == names  # checkpoints keep their keys (compiled in place)
    conv = next(m for m in model.encoder.modules() if isinstance(m, torch.nn.Conv2d)).weight
    assert conv.is_contiguous(memory_format=torch.channels_last) == bool(switches.get("channels_last"))
    if "precision" in switches:
        assert trainer.precision == "bf16-mixed"
    with pytest.raises(ValueError, match="train.precision must be one of"):
        TrainSection(precision="fp8")
