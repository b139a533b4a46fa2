from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def fit(*args: str, cwd: Path = REPO) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(REPO / "tools" / "fit.py"), *args], cwd=cwd, capture_output=True, text=True, timeout=120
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


def test_unbuilt_stage_fails_loudly_after_saving_config(tmp_path):
    out = fit("--config", "configs/bikc_plus.yaml", f"run.root={tmp_path}", "run.name=r1", "stages=[evaluate]")
    assert out.returncode == 2
    assert "not implemented yet: evaluate" in out.stderr
    assert (tmp_path / "transfer_cube" / "bikc_plus" / "r1" / "config.yaml").is_file()


def test_record_and_label_stages_run_then_skip(tmp_path):
    common = (
        "--config", "configs/bikc_plus.yaml", f"run.root={tmp_path / 'runs'}", f"data.root={tmp_path / 'data'}",
        "stages=[record, label]", "data.episodes=2", "data.workers=1", "task.resolution=[32,40]",
    )
    out = fit(*common, "run.name=a")
    assert out.returncode == 0, out.stderr
    data = tmp_path / "data" / "transfer_cube_top_32x40_fast"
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
    out = subprocess.run([sys.executable, "tools/registry.py"], cwd=REPO, capture_output=True, text=True)
    assert out.returncode == 0 and "heads (" in out.stdout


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


def test_end_to_end_record_label_fit_on_a_tiny_state_config(tmp_path):
    small = "{name: unet1d, down_dims: [16, 32, 64]}"
    out = fit(
        "--config", "configs/bikc_plus.yaml", f"run.root={tmp_path / 'runs'}", f"data.root={tmp_path / 'data'}",
        "run.name=e2e", "stages=[record, label, fit_keypose, fit_trajectory]", "data.episodes=3", "data.workers=1",
        "task.cameras=[]", "keypose_predictor.encoder={name: state}", "trajectory.encoder={name: state}",
        f"keypose_predictor.network={small}", f"trajectory.network={small}", "train.max_steps=3", "train.batch_size=8",
        "train.val_episodes=1", "train.num_workers=0", "train.warmup_steps=1", "train.accelerator=cpu", "train.val_every_steps=3",
    )
    assert out.returncode == 0, out.stderr[-3000:]
    run = tmp_path / "runs" / "transfer_cube" / "bikc_plus" / "e2e"
    for level, metric in (("keypose_predictor", "val/keypose_l2"), ("trajectory", "val/action_mse")):
        info = json.loads((run / level / "fit.json").read_text())
        assert info["steps"] == 3 and metric in info["metrics"]
        assert (run / level / "checkpoints" / "last.ckpt").is_file()
        assert list((run / level / "tensorboard").glob("events.out.tfevents.*"))
