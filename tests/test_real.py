"""The real-robot path: the rig's observation layout (task aloha_real), downscaled imports, configs/real/,
and a trained run answering full-size camera frames through a real server on 127.0.0.1."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import urllib.request
from pathlib import Path

import h5py
import numpy as np
import pytest

from bikc.data.shards import DataError, decode_jpeg, read_episodes, resize_image

REPO = Path(__file__).resolve().parents[1]
CAMS = ["cam_high", "cam_low", "cam_left_wrist", "cam_right_wrist"]


def test_resize_keeps_the_picture_and_refuses_another_aspect_ratio():
    y, x = np.mgrid[0:48, 0:64]
    img = np.stack([x * 4, y * 5, np.full_like(x, 90)], -1).astype(np.uint8)
    small = resize_image(img, (12, 16))
    assert small.shape == (12, 16, 3) and small.dtype == np.uint8
    # area averaging: each output pixel is the mean of its 4x4 block
    np.testing.assert_allclose(small.astype(float), img.reshape(12, 4, 16, 4, 3).mean(axis=(1, 3)), atol=1.0)
    assert resize_image(img, (48, 64)) is img  # already the size: untouched
    with pytest.raises(DataError, match=r"48x64, which does not scale to 48x48"):
        resize_image(img, (48, 48), "the frame")


def test_real_task_has_the_rigs_cameras_and_no_simulator():
    import bikc.builtins  # noqa: F401
    from bikc.errors import BikcError
    from bikc.registry import TASKS

    entry, cfg = TASKS.validate({"name": "aloha_real"}, where="task")
    assert cfg.cameras == CAMS and cfg.resolution == [120, 160] and entry.cls.object_dim == 0
    with pytest.raises(Exception, match="unknown camera.*for the real rig"):
        TASKS.validate({"name": "aloha_real", "cameras": ["top"]}, where="task")
    with pytest.raises(BikcError, match="no simulator.*tools/serve.py"):
        TASKS.build({"name": "aloha_real"}, where="task")


def write_rig_episodes(src: Path, episodes, size=(48, 64)) -> None:
    """The recorded sim episodes as the real rig's HDF5 files: four cameras of JPEG rows padded with zeros
    (ALOHA's recorder), every camera showing the sim's top frame at ``size``."""
    import cv2

    src.mkdir(parents=True)
    for i, ep in enumerate(episodes):
        with h5py.File(src / f"episode_{i}.hdf5", "w") as f:
            f.attrs["sim"] = False
            f.attrs["compress"] = True
            obs = f.create_group("observations")
            obs.create_dataset("qpos", data=ep.arrays["qpos"].astype(np.float64))
            obs.create_dataset("qvel", data=ep.arrays["qvel"].astype(np.float64))
            f.create_dataset("action", data=ep.arrays["action"].astype(np.float64))
            images = obs.create_group("images")
            frames = [cv2.resize(decode_jpeg(b), size[::-1]) for b in ep.frames["top"]]
            blobs = [cv2.imencode(".jpg", img[..., ::-1])[1].tobytes() for img in frames]
            rows = np.zeros((len(blobs), max(map(len, blobs)) + 64), dtype=np.uint8)
            for t, b in enumerate(blobs):
                rows[t, : len(b)] = np.frombuffer(b, dtype=np.uint8)
            for cam in CAMS:
                images.create_dataset(cam, data=rows)


@pytest.mark.slow
def test_rig_episodes_import_train_with_configs_real_and_serve_full_size_frames(recorded_transfer, tmp_path):
    from bikc.serve import PolicyService, decode_npz, encode_npz, make_server

    write_rig_episodes(tmp_path / "rig", list(read_episodes(recorded_transfer)))
    out = subprocess.run([sys.executable, str(REPO / "tools" / "import_aloha.py"), "--src", str(tmp_path / "rig"),
                          "--out", str(tmp_path / "data"), "--task", "aloha_real", "--resize", "24x32"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "3 episodes of task aloha_real" in out.stdout and "at 24x32" in out.stdout, out.stdout
    ep = next(read_episodes(tmp_path / "data"))
    assert sorted(ep.frames) == sorted(CAMS) and decode_jpeg(ep.frames["cam_low"][0]).shape == (24, 32, 3)

    enc = "{name: resnet18, width: 8, feature_dim: 16, crop_ratio: 0.9}"
    tiny = ("keypose_predictor.network={name: mlp, hidden_dims: [32]}", "trajectory.network={name: mlp, hidden_dims: [32]}",
            f"keypose_predictor.encoder={enc}", f"trajectory.encoder={enc}", "train.max_steps=2", "train.val_every_steps=2",
            "train.batch_size=8", "train.val_episodes=1", "train.num_workers=0", "train.warmup_steps=1", "train.accelerator=cpu")
    fit = [sys.executable, str(REPO / "tools" / "fit.py"), "--config", "configs/real/bikc_plus.yaml", f"run.root={tmp_path / 'runs'}",
           "run.name=rig", *tiny]
    out = subprocess.run([*fit, f"data.path={tmp_path / 'data'}", "task.resolution=[24,32]"], cwd=REPO, capture_output=True,
                         text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    run = tmp_path / "runs" / "aloha_real" / "bikc_plus" / "rig"
    assert (run / "trajectory").is_dir() and not (run / "results.json").exists()  # trained; nothing to evaluate
    labels = json.loads(next((tmp_path / "data" / "keyposes").glob("gripper-*.json")).read_text())["episodes"]
    assert len(labels) == 3 and all(len(v["steps"]) >= 3 for v in labels.values())  # start, keyposes, end

    service = PolicyService(run)
    assert service.info["cameras"] == sorted(CAMS) and service.info["resolution"] == [24, 32]
    assert service.template.eps == pytest.approx(0.2)
    server = make_server(service, port=0)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    url = f"http://127.0.0.1:{server.server_address[1]}"
    try:
        def post(path, body=b""):
            req = urllib.request.Request(url + path, data=body, method="POST", headers={"X-Bikc-Client": "rig"})
            try:
                with urllib.request.urlopen(req, timeout=60) as r:
                    return r.status, r.read()
            except urllib.error.HTTPError as err:
                return err.code, err.read()

        assert post("/reset")[0] == 200
        frames = {f"images/{c}": decode_jpeg(ep.frames[c][0]).repeat(2, 0).repeat(2, 1) for c in CAMS}  # a 48x64 camera
        status, body = post("/act", encode_npz(qpos=ep.arrays["qpos"][0], **frames))
        assert status == 200, body
        action = decode_npz(body)["action"]
        assert action.shape == (14,) and np.isfinite(action).all()
        status, body = post("/act", encode_npz(qpos=ep.arrays["qpos"][1], **{**frames, "images/cam_low": np.zeros((48, 48, 3), np.uint8)}))
        assert status == 400 and "does not scale to 24x32" in json.loads(body)["error"]
    finally:
        server.shutdown()
        server.server_close()

    # without data.path the rig has nothing to record: one clear line, no traceback
    out = subprocess.run([*fit, "run.name=nodata", f"data.root={tmp_path / 'nodata'}"], cwd=REPO, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode != 0 and "no simulator" in out.stderr and "data.path" in out.stderr, out.stderr[-2000:]
    assert "Traceback" not in out.stderr and not (tmp_path / "nodata").exists()  # refused before anything is written
    # a full-size import: told to import again downscaled
    out = subprocess.run([*fit, "run.name=big", f"data.path={tmp_path / 'data'}"], cwd=REPO, capture_output=True, text=True,
                         timeout=300)
    assert out.returncode != 0 and "--resize 120x160" in out.stderr, out.stderr[-2000:]
