from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from bikc.data.aloha_hdf5 import export_aloha, import_aloha, read_aloha_episode
from bikc.data.shards import DataError, decode_jpeg, encode_jpeg, read_episodes

REPO = Path(__file__).resolve().parents[1]
CAMS = ["cam_high", "cam_low", "cam_left_wrist", "cam_right_wrist"]
T, H, W = 12, 24, 32


def gradient(t: int, c: int) -> np.ndarray:
    y, x = np.mgrid[0:H, 0:W]
    img = np.stack([x * 6 + t * 2, y * 8 + c * 20, np.full_like(x, 60 * c)], -1)  # smooth: JPEG-friendly
    return img.astype(np.uint8)


def write_episode(path: Path, compress: bool, seed: int = 0, drop: str | None = None, qpos_dim: int = 14) -> dict:
    rng = np.random.default_rng(seed)
    data = {"qpos": rng.normal(size=(T, qpos_dim)), "qvel": rng.normal(size=(T, 14)), "action": rng.normal(size=(T, 14))}
    with h5py.File(path, "w") as f:
        f.attrs["sim"] = False
        f.attrs["compress"] = compress
        obs = f.create_group("observations")
        if drop != "observations/qpos":
            obs.create_dataset("qpos", data=data["qpos"])
        obs.create_dataset("qvel", data=data["qvel"])
        if drop != "action":
            f.create_dataset("action", data=data["action"])
        images = obs.create_group("images")
        lens = []
        for c, cam in enumerate(CAMS):
            frames = [gradient(t, c) for t in range(T)]
            if compress:
                blobs = [encode_jpeg(img, 95) for img in frames]
                rows = np.zeros((T, max(map(len, blobs)) + 100), dtype=np.uint8)  # padded, as ALOHA stores
                for t, b in enumerate(blobs):
                    rows[t, : len(b)] = np.frombuffer(b, dtype=np.uint8)
                images.create_dataset(cam, data=rows)
                lens.append([len(b) for b in blobs])
            else:
                images.create_dataset(cam, data=np.stack(frames))
        if compress:
            f.create_dataset("compress_len", data=np.array(lens))
    return data


@pytest.mark.parametrize("compress", [False, True], ids=["raw", "jpeg"])
def test_import_four_cameras(tmp_path, compress):
    src = tmp_path / "src"
    src.mkdir()
    truth = [write_episode(src / f"episode_{i}.hdf5", compress, seed=i) for i in (0, 1, 2)]
    manifest = import_aloha(src, tmp_path / "out", episodes_per_shard=2)
    assert manifest["episodes"] == 3 and manifest["cameras"] == sorted(CAMS) and len(manifest["shards"]) == 2
    eps = list(read_episodes(tmp_path / "out"))
    for ep, want in zip(eps, truth, strict=True):
        for key in ("qpos", "qvel", "action"):
            np.testing.assert_array_equal(ep.arrays[key], want[key].astype(np.float32))
        assert set(ep.frames) == set(CAMS) and ep.meta["resolution"] == [H, W] and ep.meta["source"] == "aloha_hdf5"
        img = decode_jpeg(ep.frames["cam_low"][3]).astype(float)
        assert np.abs(img - gradient(3, 1)).mean() < 6.0


def test_pick_cameras_and_missing_camera(tmp_path):
    path = tmp_path / "episode_0.hdf5"
    write_episode(path, compress=True)
    ep = read_aloha_episode(path, cameras=["cam_high", "cam_left_wrist"])
    assert list(ep.frames) == ["cam_high", "cam_left_wrist"]
    with pytest.raises(DataError, match=r"episode_0.hdf5: missing key 'observations/images/cam_top'"):
        read_aloha_episode(path, cameras=["cam_top"])


@pytest.mark.parametrize("drop", ["observations/qpos", "action"])
def test_missing_key_names_file_and_key(tmp_path, drop):
    path = tmp_path / "episode_7.hdf5"
    write_episode(path, compress=False, drop=drop)
    with pytest.raises(DataError, match=rf"episode_7.hdf5: missing key '{drop}'"):
        read_aloha_episode(path)


def test_wrong_shape_and_corrupt_file(tmp_path):
    path = tmp_path / "episode_0.hdf5"
    write_episode(path, compress=False, qpos_dim=12)
    with pytest.raises(DataError, match=r"'observations/qpos' has shape \(12, 12\), expected \(T, 14\)"):
        read_aloha_episode(path)
    bad = tmp_path / "episode_1.hdf5"
    write_episode(bad, compress=False)
    bad.write_bytes(bad.read_bytes()[:3000])  # truncated
    with pytest.raises(DataError, match="episode_1.hdf5"):
        read_aloha_episode(bad)


def test_failed_import_leaves_nothing_that_looks_valid(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    write_episode(src / "episode_0.hdf5", compress=False)
    write_episode(src / "episode_1.hdf5", compress=False, drop="action")
    out = tmp_path / "out"
    with pytest.raises(DataError, match="episode_1.hdf5: missing key 'action'"):
        import_aloha(src, out, episodes_per_shard=1)
    assert not (out / "manifest.json").exists() and not list(out.glob("*.tar"))


def test_task_is_recorded_and_checked(tmp_path):
    src = tmp_path / "h5"
    src.mkdir()
    write_episode(src / "episode_0.hdf5", compress=False)
    manifest = import_aloha(src, tmp_path / "tagged", task="transfer_cube")
    assert manifest["task"] == "transfer_cube" and next(read_episodes(tmp_path / "tagged")).meta["task"] == "transfer_cube"
    assert import_aloha(src, tmp_path / "untagged")["task"] == "aloha"
    with pytest.raises(DataError, match="--task 'my task': use letters"):
        import_aloha(src, tmp_path / "bad", task="my task")
    assert not (tmp_path / "bad").exists()


def test_export_round_trip(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    write_episode(src / "episode_0.hdf5", compress=True)
    import_aloha(src, tmp_path / "shards")
    for compress in (False, True):
        back = tmp_path / f"back_{compress}"
        (path,) = export_aloha(tmp_path / "shards", back, compress=compress)
        ep = read_aloha_episode(path)
        orig = read_aloha_episode(src / "episode_0.hdf5")
        np.testing.assert_array_equal(ep.arrays["qpos"], orig.arrays["qpos"])
        assert set(ep.frames) == set(CAMS)


def test_cli_reports_bad_input_in_one_line(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    write_episode(src / "episode_0.hdf5", compress=False, drop="observations/qpos")
    out = subprocess.run(
        [sys.executable, str(REPO / "tools/import_aloha.py"), "--src", str(src), "--out", str(tmp_path / "o")],
        capture_output=True, text=True,
    )
    assert out.returncode == 2
    assert "missing key 'observations/qpos'" in out.stderr and "Traceback" not in out.stderr


@pytest.mark.slow
def test_act_format_demos_import_label_fit_and_evaluate_in_the_sim_task(recorded_transfer, tmp_path):
    """The path of a user with ACT's scripted sim episodes: HDF5 files (here exported by bikc itself) ->
    import with --task -> label with the gripper identifier (the task's presets) -> fit -> evaluate in the
    simulated task."""
    import json

    export_aloha(recorded_transfer, tmp_path / "act")
    run = [sys.executable, str(REPO / "tools" / "import_aloha.py"), "--src", str(tmp_path / "act"), "--out", str(tmp_path / "data"),
           "--task", "transfer_cube"]
    out = subprocess.run(run, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "3 episodes of task transfer_cube" in out.stdout and "at 48x64" in out.stdout
    out = subprocess.run([sys.executable, str(REPO / "tools" / "label_keyposes.py"), "--data", str(tmp_path / "data"),
                          "--identifier", "gripper"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    # the task's presets apply (configs/keyposes/transfer_cube.yaml), not the generic ones
    assert "configs/keyposes/transfer_cube.yaml" in out.stdout + out.stderr, out.stdout + out.stderr
    enc = "{name: resnet18, width: 8, feature_dim: 16, crop_ratio: 0.9}"
    tiny = ("keypose_predictor.network={name: mlp, hidden_dims: [32]}", "trajectory.network={name: mlp, hidden_dims: [32]}",
            f"keypose_predictor.encoder={enc}", f"trajectory.encoder={enc}", "train.max_steps=2", "train.val_every_steps=2",
            "train.batch_size=8", "train.val_episodes=1", "train.num_workers=0", "train.warmup_steps=1", "train.accelerator=cpu",
            "evaluate.episodes=1", "evaluate.seeds=1", "evaluate.workers=1", "evaluate.videos=0", "evaluate.device=cpu")
    out = subprocess.run([sys.executable, str(REPO / "tools" / "fit.py"), "--config", "configs/bikc_plus.yaml",
                          f"data.path={tmp_path / 'data'}", "task.resolution=[48,64]", "keyposes.identifier={name: gripper}",
                          f"run.root={tmp_path / 'runs'}", "run.name=act", *tiny],
                         cwd=REPO, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    res = json.loads((tmp_path / "runs" / "transfer_cube" / "bikc_plus" / "act" / "results.json").read_text())
    assert res["task"] == "transfer_cube" and res["aggregate"]["rollouts"] == 1
    assert res["episodes"][0]["seed"] >= 1_000_000_000  # rolled out in the sim task on evaluation seeds
    # the frames' size must be the one the sim renders: a clear error before training otherwise
    out = subprocess.run([sys.executable, str(REPO / "tools" / "fit.py"), "--config", "configs/bikc_plus.yaml",
                          f"data.path={tmp_path / 'data'}", "keyposes.identifier={name: gripper}",
                          f"run.root={tmp_path / 'runs'}", "run.name=act2", *tiny], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert out.returncode == 2 and "48x64 frames" in out.stderr and "task.resolution=[48,64]" in out.stderr, out.stderr[-2000:]
