from __future__ import annotations

import json

import numpy as np
import pytest

import bikc.builtins  # noqa: F401
from bikc.data.record import (
    EVAL_SEED_BASE,
    RecordSpec,
    check_seeds_disjoint,
    eval_seeds,
    record_dataset,
    record_episode,
)
from bikc.data.shards import DataError, decode_jpeg, read_episodes, read_manifest, verify_dataset
from bikc.registry import TASKS

TASK = {"name": "transfer_cube", "cameras": ["top"], "resolution": [48, 64]}


@pytest.fixture(scope="module")
def dataset(recorded_transfer):
    """The session's recording (conftest.py: 3 episodes of TASK, one per shard); read only here."""
    return recorded_transfer, read_manifest(recorded_transfer)


def test_manifest_counts_and_checksums(dataset):
    out, manifest = dataset
    assert manifest["episodes"] == 3 and len(manifest["shards"]) == 3
    assert manifest["frames"] == 1200
    assert manifest["expert_success_rate"] == 1.0
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json", "shard-000000.tar", "shard-000001.tar", "shard-000002.tar"]
    assert verify_dataset(out)["episodes"] == 3


def test_round_trip_is_bit_identical_for_arrays_and_close_for_frames(dataset):
    out, manifest = dataset
    episodes = list(read_episodes(out))
    assert [e.key for e in episodes] == [k for row in manifest["shards"] for k in row["keys"]]
    env = TASKS.build(TASK)
    again, ok = record_episode(env, episodes[0].meta["seed"])
    assert ok
    for key in ("qpos", "qvel", "action", "object_state", "contacts", "stages"):
        np.testing.assert_array_equal(episodes[0].arrays[key], again.arrays[key], err_msg=key)
        assert episodes[0].arrays[key].dtype == again.arrays[key].dtype
    meta = episodes[0].meta
    assert meta["task"] == "transfer_cube" and meta["fps"] == 50 and meta["cameras"] == ["top"]
    assert meta["resolution"] == [48, 64] and meta["success"] is True and meta["expert_version"]
    # Frames: JPEG-compressed, within tolerance of the raw render of the same state.
    env.reset(meta["seed"])
    raw = env.render("top").astype(np.float32)
    decoded = decode_jpeg(episodes[0].frames["top"][0]).astype(np.float32)
    assert decoded.shape == (48, 64, 3)
    assert np.abs(decoded - raw).mean() < 4.0
    assert episodes[0].images("top").shape == (400, 48, 64, 3)


def test_refuses_non_empty_folder_and_overwrites_on_request(tmp_path):
    out = tmp_path / "busy"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    with pytest.raises(DataError, match="is not empty"):
        record_dataset(RecordSpec(task=TASK, episodes=1), out)
    assert (out / "notes.txt").read_text() == "mine"  # nothing lost
    record_dataset(RecordSpec(task={**TASK, "cameras": []}, episodes=1), out, overwrite=True)
    assert read_manifest(out)["episodes"] == 1


def test_interrupted_run_leaves_no_complete_looking_output_and_resumes(tmp_path):
    out = tmp_path / "resume"
    spec = RecordSpec(task={**TASK, "cameras": []}, episodes=3, episodes_per_shard=1)
    kept = []

    def interrupt_after_two(n):
        kept.append(n)
        if sum(kept) >= 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        record_dataset(spec, out, advance=interrupt_after_two)
    assert not (out / "manifest.json").exists()
    assert not list(out.glob("*.partial"))
    first = out / "shard-000000.tar"
    assert first.is_file() and not (out / "shard-000002.tar").exists()
    mtime = first.stat().st_mtime_ns
    # A rerun with other settings is refused, the same settings resume.
    with pytest.raises(DataError, match="unfinished recording with other settings"):
        record_dataset(RecordSpec(task={**TASK, "cameras": []}, episodes=5, episodes_per_shard=1), out)
    manifest = record_dataset(spec, out)
    assert manifest["episodes"] == 3 and first.stat().st_mtime_ns == mtime
    assert [r["seeds"][0] for r in manifest["shards"]] == [0, 100_000, 200_000]


def test_corrupt_shard_is_detected(dataset, tmp_path):
    out, _ = dataset
    copy = tmp_path / "copy"
    copy.mkdir()
    for p in out.iterdir():
        copy.joinpath(p.name).write_bytes(p.read_bytes())
    shard = copy / "shard-000001.tar"
    data = bytearray(shard.read_bytes())
    data[2000] ^= 0xFF
    shard.write_bytes(bytes(data))
    with pytest.raises(DataError, match="does not match its checksum"):
        verify_dataset(copy)
    (copy / "manifest.json").unlink()
    with pytest.raises(DataError, match="has no manifest.json"):
        list(read_episodes(copy))


def test_demo_and_eval_seeds_never_overlap(dataset):
    _, manifest = dataset
    seeds = eval_seeds(10)
    assert min(seeds) >= EVAL_SEED_BASE
    check_seeds_disjoint(seeds, manifest)
    with pytest.raises(DataError, match="used to record demonstrations"):
        check_seeds_disjoint([0, 5], manifest)
    assert json.dumps(manifest)  # plain JSON
    tuning = eval_seeds(50, offset=99_999_950, seed_set="tuning")  # the last 50 tuning seeds
    assert max(tuning) == EVAL_SEED_BASE - 1
    with pytest.raises(DataError, match="would reach the evaluation seeds"):
        eval_seeds(50, offset=99_999_951, seed_set="tuning")
