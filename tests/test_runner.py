from __future__ import annotations

import numpy as np
import pytest

from bikc.envs.runner import ExpertPolicy, RolloutSpec, evaluate
from bikc.plugins import load_builtins

TASK = {"name": "transfer_cube", "cameras": ["top"], "resolution": [32, 40]}


class HoldPolicy:
    """Keeps the arms where they are: must reach no stage."""

    def reset(self, n):
        self.n = n

    def act(self, obs):
        return obs["qpos"].copy()


class BadShapePolicy(HoldPolicy):
    def act(self, obs):
        return np.zeros((obs["qpos"].shape[0], 13))


@pytest.mark.slow
def test_expert_on_two_seeds_with_two_workers(tmp_path):
    spec = RolloutSpec(task=TASK, seeds=[1_000_000_000, 1_000_000_001], workers=2, batch_size=2, setup=load_builtins,
                       video_first=1, video_dir=str(tmp_path / "videos"), video_resolution=(48, 64))
    out = evaluate(ExpertPolicy(TASK), spec)
    s = out["summary"]
    assert s["n"] == 2 and s["overall"] == 1.0 and s["cumulative"]["transfer"] == 1.0
    assert s["latency_ms"] > 0 and 3.0 < s["duration_s"] < 8.0
    eps = out["episodes"]
    assert [e["seed"] for e in eps] == spec.seeds
    assert all(e["success"] and e["steps_to_success"] <= e["steps"] for e in eps)
    video = tmp_path / "videos" / "rollout_seed1000000000.mp4"
    assert video.is_file() and video.stat().st_size > 1000 and "video" not in eps[1]


def test_a_policy_that_does_nothing_reaches_no_stage():
    spec = RolloutSpec(task={**TASK, "cameras": []}, seeds=[1_000_000_005, 1_000_000_006, 1_000_000_007],
                       workers=1, batch_size=2, max_steps=60)
    s = evaluate(HoldPolicy(), spec)["summary"]
    assert s["n"] == 3 and s["counts"] == {"grasp": 0, "lift": 0, "transfer": 0} and s["overall"] == 0.0
    assert s["duration_s"] is None


class ShakePolicy(HoldPolicy):
    """Holds the start pose, with the arm joints 0.02 rad above and below it on alternate steps."""

    def act(self, obs):
        if not hasattr(self, "start"):
            self.start, self.sign = obs["qpos"].copy(), 1.0
        self.sign = -self.sign
        out = self.start.copy()
        out[:, [i for i in range(14) if i % 7 != 6]] += 0.02 * self.sign
        out[:, [6, 13]] += 0.3 * self.sign  # the grippers' swings are left out of the figure
        return out


def test_action_step_measures_how_much_the_executed_arm_actions_change_per_step():
    spec = RolloutSpec(task={**TASK, "cameras": []}, seeds=[1_000_000_005, 1_000_000_006], workers=1, batch_size=2, max_steps=20)
    out = evaluate(ShakePolicy(), spec)
    assert [e["action_step_rad"] for e in out["episodes"]] == pytest.approx([0.04, 0.04])
    assert out["summary"]["action_step_rad"] == pytest.approx(0.04)
    held = evaluate(HoldPolicy(), spec)
    assert 0 <= held["summary"]["action_step_rad"] < 0.01  # holding the observed joints: the arms barely move


def test_bad_chunk_shape_is_reported():
    spec = RolloutSpec(task={**TASK, "cameras": []}, seeds=[1_000_000_000], max_steps=5)
    with pytest.raises(ValueError, match=r"must return \(B=1, 14\)"):
        evaluate(BadShapePolicy(), spec)


def test_object_drops_need_a_sustained_lift_and_a_landing():
    from bikc.envs.metrics import object_drops

    h = np.zeros((40, 2))
    h[5:7, 0] = 0.05  # up for 2 steps only: not lifted
    h[10:20, 1] = 0.10  # lifted, lands at step 20
    h[25:30, 1] = 0.10
    h[30:, 1] = 0.02  # comes down to 2 cm above its start: not back down
    assert object_drops(h) == [(1, 20)]
    assert object_drops(h, min_steps=2) == [(0, 7), (1, 20)]
    h[35:, 1] = 0.005
    assert object_drops(h) == [(1, 20), (1, 35)]
    with pytest.raises(ValueError, match="steps, objects"):
        object_drops(np.zeros(5))


class ExpertThenLetGo(ExpertPolicy):
    """The scripted expert, opening both grippers from step ``release`` on."""

    def __init__(self, task, release=10_000):
        super().__init__(task)
        self.release = release

    def __getstate__(self):  # the rollout workers get the policy pickled
        return {**super().__getstate__(), "release": self.release}

    def act(self, obs):
        out = super().act(obs)
        late = np.asarray(obs["t"]) >= self.release
        out[np.ix_(late, [6, 13])] = 1.0
        return out


@pytest.mark.slow
def test_a_cube_let_go_in_the_air_is_a_drop_and_the_experts_is_not():
    task = {**TASK, "cameras": []}
    spec = RolloutSpec(task=task, seeds=[1_000_000_003], workers=1, max_steps=260)
    held = evaluate(ExpertThenLetGo(task), spec)
    assert held["episodes"][0]["drops"] == [] and held["summary"]["drop_rate"] == 0.0
    assert held["episodes"][0]["reached"][:2] == [True, True]  # lifted by step 260
    out = evaluate(ExpertThenLetGo(task, release=200), spec)
    drops = out["episodes"][0]["drops"]
    assert [d["object"] for d in drops] == ["box"] and 200 < drops[0]["t"] < 260
    assert out["summary"]["drop_rate"] == 1.0
