"""Faults a user meets: bad values, interrupted work, corrupt files, hostile inputs. Real files, real
processes (killed with SIGKILL), a crafted checkpoint, NaN data; each probe states what bikc must do."""

from __future__ import annotations

import json
import os
import pickle
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

import bikc.builtins  # noqa: F401
from bikc.config import load_config
from bikc.data.aloha_hdf5 import import_aloha, write_aloha_episode
from bikc.data.datamodule import BikcDataModule, DataSpec
from bikc.data.record import RecordSpec, record_dataset
from bikc.data.shards import DataError, Episode, read_episodes, read_manifest, write_shard
from bikc.data.sidecar import read_sidecar
from bikc.errors import BikcError
from bikc.keyposes.label import label_dataset, stored_settings, validate_section
from bikc.pipeline import dataset_dir
from bikc.policy.load import load_module

REPO = Path(__file__).resolve().parents[1]
STATE_TASK = {"name": "transfer_cube", "cameras": []}


def tool(name: str, *args: str, cwd: Path = REPO, timeout: int = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(REPO / "tools" / name), *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout)


def clean_error(out: subprocess.CompletedProcess, *needles: str) -> None:
    """Exit code 2, one clear message holding every needle, no traceback."""
    assert out.returncode == 2, (out.returncode, out.stderr[-2000:])
    assert "Traceback" not in out.stderr, out.stderr[-2000:]
    for n in needles:
        assert n in out.stderr, (n, out.stderr[-2000:])


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    """Three recorded state-only demonstrations with their keypose labels."""
    root = tmp_path_factory.mktemp("faults")
    data = fit_data(root)  # the folder fit.py records into
    record_dataset(RecordSpec(task=STATE_TASK, episodes=3, episodes_per_shard=1), data)
    label_dataset(data, validate_section({"objects": ["cube"]}))
    return root, data


TINY = ("task.cameras=[]", "keypose_predictor.encoder={name: state, hidden_dims: [16], out_dim: 8}",
        "trajectory.encoder={name: state, hidden_dims: [16], out_dim: 8}", "keypose_predictor.network={name: mlp, hidden_dims: [16]}",
        "trajectory.network={name: mlp, hidden_dims: [16]}", "train.batch_size=8", "train.val_episodes=1", "train.num_workers=0",
        "train.warmup_steps=1", "train.accelerator=cpu", "train.threads=1", "evaluate.episodes=1", "evaluate.seeds=1",
        "evaluate.workers=1", "evaluate.videos=0", "evaluate.device=cpu", "data.episodes=3", "data.episodes_per_shard=1", "keyposes.objects=[cube]")


def fit_args(root: Path, name: str, *extra: str, config: str = "configs/bikc_plus.yaml") -> tuple[str, ...]:
    return ("--config", config, f"run.root={root / 'runs'}", f"data.root={root / 'data'}", f"run.name={name}", *TINY, *extra)


def fit_data(root: Path) -> Path:
    """The dataset folder fit.py records into under ``root`` with TINY's settings (follows the task's naming)."""
    return dataset_dir(load_config(REPO / "configs" / "bikc_plus.yaml", fit_args(root, "x")[2:4] + TINY))


# -- security -------------------------------------------------------------------------------------
class Payload:
    """Unpickling this runs a shell command: what a crafted checkpoint would do with pickle."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_a_crafted_checkpoint_runs_nothing(tmp_path):
    marker = tmp_path / "pwned"
    ckpt = tmp_path / "evil.ckpt"
    with open(ckpt, "wb") as f:
        pickle.dump({"state_dict": {}, "hyper_parameters": Payload(marker)}, f)
    with pytest.raises(BikcError, match="cannot read checkpoint"):
        load_module(ckpt)
    out = tool("eval.py", "--config", "configs/state/cp.yaml", "--trajectory", str(ckpt))
    clean_error(out, "cannot read checkpoint", str(ckpt))
    assert not marker.exists()  # nothing ran


def test_vlm_credentials_are_redacted_in_errors_and_stored_settings(tmp_path):
    from bikc.data.shards import encode_jpeg
    from bikc.keyposes.identifiers import IdentifyContext
    from bikc.keyposes.rules import EpisodeSignals
    from bikc.keyposes.vlm import VLMConfig, VLMError, VLMIdentifier

    url = "http://alice:s3cret-pw@127.0.0.1:9/v1"  # port 9: nothing listens
    section = validate_section({"identifier": {"name": "vlm", "base_url": url}, "objects": ["cube"]})
    assert "s3cret" not in json.dumps(stored_settings(section)) and "***@127.0.0.1:9" in json.dumps(stored_settings(section))
    T = 20
    frame = encode_jpeg(np.full((8, 8, 3), 100, np.uint8))
    ep = Episode(key="ep", arrays={"qpos": np.zeros((T, 14), np.float32), "action": np.zeros((T, 14), np.float32)},
                 frames={"top": [frame] * T}, meta={"task": "transfer_cube", "fps": 50,
                                                    "entities": ["left_gripper", "right_gripper", "table", "cube"]})
    ident = VLMIdentifier(VLMConfig(base_url=url, timeout=0.5, retries=0, backoff=0.0))
    ctx = IdentifyContext(signals=EpisodeSignals(ep.arrays["action"], ep.arrays["qpos"]), cache_dir=tmp_path,
                          task={"name": "transfer_cube", "objects": ["cube"], "surfaces": ["table"]})
    with pytest.raises(VLMError) as err:
        ident(ep, ctx)
    assert "s3cret" not in str(err.value) and "alice" not in str(err.value) and "***@127.0.0.1" in str(err.value)


# -- silent wrong results ------------------------------------------------------------------------
def test_nan_in_imported_actions_is_refused_naming_file_key_and_step(demos, tmp_path):
    _, data = demos
    ep = next(read_episodes(data))
    ep.arrays["action"][17, 3] = np.nan
    src = tmp_path / "aloha"
    src.mkdir()
    write_aloha_episode(ep, src / "episode_0.hdf5")
    with pytest.raises(DataError) as err:
        import_aloha(src, tmp_path / "imported")
    msg = str(err.value)
    assert "episode_0.hdf5" in msg and "'action'" in msg and "step 17" in msg
    assert not (tmp_path / "imported" / "manifest.json").exists()


def test_inf_in_a_recorded_episode_is_refused_before_writing(demos, tmp_path):
    _, data = demos
    ep = next(read_episodes(data))
    ep.arrays["qpos"][5, 0] = np.inf
    with pytest.raises(DataError, match=r"episode transfer_cube_\d+: 'qpos' holds inf at step 5"):
        write_shard(tmp_path / "shard-000000.tar", [ep])
    assert not list(tmp_path.glob("shard-*"))


@pytest.mark.slow
def test_a_diverging_training_stops_with_the_step_and_nan_weights_are_not_evaluated(demos, tmp_path):
    root, _ = demos
    out = tool("fit.py", *fit_args(root, "nan", "train.lr=1.0e+12", "train.max_steps=50", "train.val_every_steps=50",
                                   "stages=[record, label, fit_keypose]"))
    clean_error(out, "training stopped at step", "not finite")
    assert "done:" not in out.stdout
    ckpts = root / "runs" / "transfer_cube" / "bikc_plus" / "nan" / "keypose_predictor" / "checkpoints"
    for path in ckpts.glob("*.ckpt"):  # whatever was saved holds finite weights
        state = torch.load(path, weights_only=True)["state_dict"]
        assert all(torch.isfinite(v).all() for v in state.values() if v.is_floating_point())
    # a checkpoint whose weights are NaN is refused by evaluation
    good = tool("fit.py", *fit_args(root, "ok", "train.max_steps=2", "train.val_every_steps=2", "stages=[record, label, fit_trajectory]",
                                    config="configs/state/cp.yaml"))
    assert good.returncode == 0, good.stderr[-2000:]
    src = root / "runs" / "transfer_cube" / "cp" / "ok" / "trajectory" / "checkpoints" / "last.ckpt"
    ckpt = torch.load(src, weights_only=True)
    for sd in (ckpt["state_dict"], ckpt.get("ema_state_dict") or {}):
        k = next(k for k, v in sd.items() if v.is_floating_point())
        sd[k] = torch.full_like(sd[k], float("nan"))
    bad = tmp_path / "nan.ckpt"
    torch.save(ckpt, bad)
    out = tool("eval.py", "--config", "configs/state/cp.yaml", "--trajectory", str(bad), "evaluate.episodes=1", "evaluate.workers=1")
    clean_error(out, "non-finite weights", str(bad))


@pytest.mark.slow
def test_eval_honours_checkpoint_best_from_the_command_line(demos, tmp_path):
    root, _ = demos
    out = tool("fit.py", *fit_args(root, "best", "train.max_steps=4", "train.val_every_steps=2", config="configs/state/cp.yaml"))
    assert out.returncode == 0, out.stderr[-2000:]
    run = root / "runs" / "transfer_cube" / "cp" / "best"
    out = tool("eval.py", "--run", str(run), "evaluate.checkpoint=best", "evaluate.episodes=1", "--out", str(tmp_path / "ev"))
    assert out.returncode == 0, out.stderr[-2000:]
    res = json.loads((tmp_path / "ev" / "results.json").read_text())
    assert res["checkpoint"] == "best" and "best-step=" in res["checkpoints"]["trajectory"]
    # two checkpoints given: deployed as one ensemble (the mean of their chunks), both recorded
    best, last = res["checkpoints"]["trajectory"], str(run / "trajectory" / "checkpoints" / "last.ckpt")
    out = tool("eval.py", "--run", str(run), "--trajectory", best, "--trajectory", last, "--sampling", "sample_average=2",
               "evaluate.episodes=1", "--out", str(tmp_path / "ens"))
    assert out.returncode == 0, out.stderr[-2000:]
    res = json.loads((tmp_path / "ens" / "results.json").read_text())
    assert res["checkpoints"]["trajectory"] == [best, last] and res["nfe"] == 2 and res["aggregate"]["rollouts"] == 1
    assert res["checkpoint_steps"] == [res["checkpoint_step"], 4]
    other = tool("fit.py", *fit_args(root, "h8", "train.max_steps=2", "trajectory.horizon=8", "trajectory.n_action_steps=4",
                                     "stages=[record, label, fit_trajectory]", config="configs/state/cp.yaml"))
    assert other.returncode == 0, other.stderr[-2000:]
    h8 = root / "runs" / "transfer_cube" / "cp" / "h8" / "trajectory" / "checkpoints" / "last.ckpt"
    out = tool("eval.py", "--run", str(run), "--trajectory", last, "--trajectory", str(h8), "evaluate.episodes=1",
               "--out", str(tmp_path / "bad"))
    clean_error(out, "cannot be deployed as one ensemble", str(h8), "horizon differ (8 against 16)")
    assert not (tmp_path / "bad").exists()  # nothing evaluated, no folder left


def test_labels_of_another_recording_are_refused_and_relabelled_by_fit(tmp_path):
    data = fit_data(tmp_path)
    record_dataset(RecordSpec(task=STATE_TASK, episodes=2, episodes_per_shard=1), data)
    label_dataset(data, validate_section({"objects": ["cube"]}))
    record_dataset(RecordSpec(task=STATE_TASK, episodes=3, episodes_per_shard=1), data, overwrite=True)  # keeps keyposes/
    dm = BikcDataModule(DataSpec(folder=str(data), labels="sim_contact-coordination", val_episodes=1))
    with pytest.raises(DataError, match="made for another recording"):
        dm.setup()
    out = tool("fit.py", *fit_args(tmp_path, "relabel", "stages=[record, label]"))
    assert out.returncode == 0, out.stderr[-2000:]
    assert "up to date" not in out.stderr
    assert len(read_sidecar(data, "sim_contact-coordination", check_dataset=True)["episodes"]) == 3


def test_a_truncated_sidecar_counts_as_missing(demos, tmp_path):
    root, data = demos
    sidecar = data / "keyposes" / "sim_contact-coordination.json"
    original = sidecar.read_text()
    try:
        sidecar.write_text(original[: len(original) // 2])
        with pytest.raises(DataError, match="truncated or not JSON"):
            read_sidecar(data, "sim_contact-coordination")
        out = tool("fit.py", *fit_args(root, "trunc", "stages=[record, label]"))
        assert out.returncode == 0 and "truncated or not JSON" in out.stderr and "labelling again" in out.stderr
        assert read_sidecar(data, "sim_contact-coordination", check_dataset=True)["episodes"]
    finally:
        if not json.loads(sidecar.read_text() or "null"):
            sidecar.write_text(original)


def test_expert_success_counts_only_attempts_that_were_needed(tmp_path):
    # 2 workers, 1 episode: a parallel batch launches 2 attempts, of which only the first is needed
    out = tool("record_demos.py", "--task", "transfer_cube", "--episodes", "1", "--cameras", "none", "--out",
               str(tmp_path / "d"), "--workers", "2")
    assert out.returncode == 0, out.stderr[-2000:]
    m = read_manifest(tmp_path / "d")
    assert m["episodes"] == 1 and m["expert_attempts"] == 1 and m["expert_success_rate"] == 1.0
    assert "expert success 100.0% over 1 attempts" in out.stdout + out.stderr


def _weights(run: Path, level: str) -> dict[str, torch.Tensor]:
    return torch.load(run / level / "checkpoints" / "last.ckpt", weights_only=True)["state_dict"]


@pytest.mark.slow
def test_a_fit_killed_and_resumed_ends_bit_identical_to_an_uninterrupted_one(demos):
    root, _ = demos
    steps = ("train.max_steps=240", "train.val_every_steps=120", "stages=[record, label, fit_trajectory]",
             "trajectory.network={name: mlp, hidden_dims: [256, 256]}")
    out = tool("fit.py", *fit_args(root, "straight", *steps, config="configs/state/cp.yaml"))
    assert out.returncode == 0, out.stderr[-2000:]
    run = root / "runs" / "transfer_cube" / "cp" / "killed"
    ckpt = run / "trajectory" / "checkpoints" / "last.ckpt"
    proc = subprocess.Popen([sys.executable, str(REPO / "tools" / "fit.py"), *fit_args(root, "killed", *steps, config="configs/state/cp.yaml")],
                            cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 300
    while not ckpt.is_file() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.01)
    time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)  # mid-run, after the step-120 checkpoint
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the fit finished before it could be killed"
    assert torch.load(ckpt, weights_only=True)["global_step"] == 120
    out = tool("fit.py", *fit_args(root, "killed", *steps, config="configs/state/cp.yaml"))
    assert out.returncode == 0, out.stderr[-2000:]
    assert "resuming an interrupted run" in out.stderr
    a, b = _weights(root / "runs" / "transfer_cube" / "cp" / "straight", "trajectory"), _weights(run, "trajectory")
    assert a.keys() == b.keys()
    worst = max(float((a[k].float() - b[k].float()).abs().max()) for k in a if a[k].is_floating_point())
    assert worst == 0.0, f"resumed weights differ from the uninterrupted run by up to {worst}"


@pytest.mark.slow
def test_a_recording_killed_mid_way_resumes_to_the_same_dataset(tmp_path):
    args = ["--task", "transfer_cube", "--episodes", "4", "--cameras", "none", "--episodes-per-shard", "1", "--workers", "1"]
    straight = tool("record_demos.py", *args, "--out", str(tmp_path / "a"))
    assert straight.returncode == 0, straight.stderr[-2000:]
    out = tmp_path / "b"
    proc = subprocess.Popen([sys.executable, str(REPO / "tools" / "record_demos.py"), *args, "--out", str(out)], cwd=REPO,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while not (out / "shard-000001.tar").is_file() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (out / "manifest.json").exists()  # nothing looks finished
    again = tool("record_demos.py", *args, "--out", str(out))
    assert again.returncode == 0, again.stderr[-2000:]
    assert read_manifest(out)["episodes"] == 4
    a, b = list(read_episodes(tmp_path / "a")), list(read_episodes(out))  # the same episodes, value for value
    assert [e.key for e in a] == [e.key for e in b]
    for ea, eb in zip(a, b, strict=True):
        assert ea.arrays.keys() == eb.arrays.keys()
        assert all(np.array_equal(ea.arrays[k], eb.arrays[k]) for k in ea.arrays)


# -- data loss -----------------------------------------------------------------------------------
def test_overwrite_deletes_only_the_recording(tmp_path):
    out = tmp_path / "d"
    record_dataset(RecordSpec(task=STATE_TASK, episodes=2, episodes_per_shard=1), out)
    (out / "my_notes.json").write_text('{"mine": true}')
    (out / "backup.tar").write_bytes(b"not a shard")
    record_dataset(RecordSpec(task=STATE_TASK, episodes=1, episodes_per_shard=1), out, overwrite=True)
    assert (out / "my_notes.json").read_text() == '{"mine": true}' and (out / "backup.tar").read_bytes() == b"not a shard"
    assert read_manifest(out)["episodes"] == 1 and not (out / "shard-000001.tar").exists()


# -- tracebacks and unchecked values ---------------------------------------------------------------
@pytest.mark.parametrize("override,needle", [
    ("train.val_every_steps=0", "train.val_every_steps must be >= 1"),
    ("trajectory.encoder.hidden_dims=[-5]", "hidden_dims and out_dim must be >= 1"),
    ("trajectory.encoder.out_dim=0", "hidden_dims and out_dim must be >= 1"),
    ("train.warmup_steps=-1", "train.warmup_steps must be >= 0"),
    ("train.val_episodes=0", "train.val_episodes must be >= 1"),
    ("train.grad_clip=-1", "train.grad_clip must be >= 0"),
    ("train.weight_decay=-0.1", "train.weight_decay must be >= 0"),
    ("data.noise=-0.01", "data.noise"),
    ("train.num_workers=-1", "train.num_workers must be >= 0"),
    ("evaluate.videos=-1", "evaluate.videos must be >= 0"),
    ("evaluate.video_resolution=[0,0]", "evaluate.video_resolution"),
    ("trajectory.network={name: mlp, hidden_dims: [0]}", "hidden_dims must be >= 1"),
    ("train.lr=0", "train.lr > 0"),
])
def test_bad_values_are_refused_at_config_time(override, needle):
    out = tool("fit.py", "--config", "configs/state/bikc_plus.yaml", override, "--print-config")
    clean_error(out, needle)


def test_a_manifest_without_shards_is_a_clear_error(tmp_path):
    (tmp_path / "manifest.json").write_text('{"episodes": 3}')
    with pytest.raises(DataError, match="no valid 'shards' list"):
        read_manifest(tmp_path)
    out = tool("label_keyposes.py", "--data", str(tmp_path))
    clean_error(out, "no valid 'shards' list")


@pytest.mark.slow
def test_a_truncated_last_checkpoint_is_noticed_and_the_best_one_used(demos, tmp_path):
    root, _ = demos
    args = fit_args(root, "trunc_ckpt", "train.max_steps=4", "train.val_every_steps=2", config="configs/state/cp.yaml")
    assert tool("fit.py", *args).returncode == 0
    last = root / "runs" / "transfer_cube" / "cp" / "trunc_ckpt" / "trajectory" / "checkpoints" / "last.ckpt"
    last.write_bytes(last.read_bytes()[:1000])
    out = tool("eval.py", "--run", str(last.parents[2]), "evaluate.episodes=1", "--out", str(tmp_path / "ev"))
    assert out.returncode == 0 and "unreadable" in out.stderr and "best-step=" in out.stderr, out.stderr[-2000:]
    out = tool("fit.py", *args)  # the finished run notices and trains that level again
    assert out.returncode == 0, out.stderr[-2000:]
    assert "is unreadable (truncated?); running it again" in out.stderr
    assert torch.load(last, weights_only=True)["global_step"] == 4
    assert list(last.parent.glob("last.ckpt.unreadable-*"))  # the bad file is kept aside, not deleted


def test_imported_data_without_object_state_is_refused_before_training(demos, tmp_path):
    _, data = demos
    src = tmp_path / "aloha"
    src.mkdir()
    for i, ep in enumerate(read_episodes(data)):
        write_aloha_episode(ep, src / f"episode_{i}.hdf5")
    import_aloha(src, tmp_path / "untagged")  # without --task: the config's task cannot be checked
    args = ("--config", "configs/state/cp.yaml", f"run.root={tmp_path / 'runs'}", "run.name=x", "train.val_episodes=1",
            "stages=[record, fit_trajectory]")
    out = tool("fit.py", *args, f"data.path={tmp_path / 'untagged'}")
    clean_error(out, "holds episodes of task 'aloha'", "--task transfer_cube")
    import_aloha(src, tmp_path / "imported", task="transfer_cube")
    out = tool("fit.py", *args, f"data.path={tmp_path / 'imported'}")
    clean_error(out, "has no object state", "use_object_state=false")
    out = tool("fit.py", *args, f"data.path={tmp_path / 'imported'}", "task.name=insertion")
    clean_error(out, "holds episodes of task 'transfer_cube'", "task.name=transfer_cube")


@pytest.mark.slow
def test_a_missing_plugin_head_names_the_plugin_the_checkpoint_needs(demos, tmp_path):
    root, _ = demos
    out = tool("fit.py", *fit_args(root, "flow", "train.max_steps=2", "train.val_every_steps=2", "stages=[record, fit_trajectory]",
                                   "trajectory.head={name: flow_matching, steps: 2}", config="configs/state/cp.yaml"))
    assert out.returncode == 0, out.stderr[-2000:]
    ckpt = root / "runs" / "transfer_cube" / "cp" / "flow" / "trajectory" / "checkpoints" / "last.ckpt"
    empty = tmp_path / "noplugins"
    empty.mkdir()
    code = ("import sys; sys.path.insert(0, sys.argv[2]); import bikc.builtins\n"
            "from bikc.policy.load import load_module\nfrom bikc.errors import BikcError\n"
            "try:\n    load_module(sys.argv[1])\nexcept BikcError as e:\n    print(e)\n")
    res = subprocess.run([sys.executable, "-c", code, str(ckpt), str(REPO)], cwd=empty, capture_output=True, text=True)
    assert "unknown head 'flow_matching'" in res.stdout and "plugin module bikc_plugins.flow_matching" in res.stdout, res


# -- probes that already passed (kept so they stay passing) ----------------------------------------
def test_a_corrupt_shard_is_a_clear_error(demos, tmp_path):
    _, data = demos
    copy = tmp_path / "copy"
    copy.mkdir()
    for p in data.iterdir():
        if p.is_file():
            (copy / p.name).write_bytes(p.read_bytes())
    shard = copy / "shard-000000.tar"
    shard.write_bytes(shard.read_bytes()[:-100] + b"x" * 100)
    out = tool("label_keyposes.py", "--data", str(copy))
    clean_error(out, "does not match its checksum")


def test_unknown_keys_and_names_are_clear_errors():
    clean_error(tool("fit.py", "--config", "configs/state/cp.yaml", "train.max_stepz=3", "--print-config"), "train.max_stepz")
    clean_error(tool("fit.py", "--config", "configs/state/cp.yaml", "trajectory.head.name=consistensy", "--print-config"),
                "did you mean 'consistency'")
    clean_error(tool("fit.py", "--config", "configs/nope.yaml"), "configs/nope.yaml")
