from __future__ import annotations

from collections import deque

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


class OpenRightAt(ExpertPolicy):
    """The scripted expert, but its right gripper (the picker's) opens from step ``t_open`` on."""

    t_open = 215

    def act(self, obs):
        out = np.array(super().act(obs), dtype=np.float64)
        out[np.asarray(obs["t"]) >= self.t_open, 13] = 1.0
        return out


class ChunkHold(HoldPolicy):
    """Holds the start pose in chunks of 4 actions, each chunk 0.01 rad above or below it (alternating):
    a jump of 0.02 rad at every new chunk, no change within one."""

    def reset(self, n):
        self.n, self.queues, self.sign = n, [deque() for _ in range(n)], 1.0

    def act(self, obs):
        if not hasattr(self, "start"):
            self.start = obs["qpos"].copy()
        out = np.zeros_like(self.start)
        for i, q in enumerate(self.queues):
            if not q:
                self.sign = -self.sign if i == 0 else self.sign
                chunk = self.start[i].copy()
                chunk[[j for j in range(14) if j % 7 != 6]] += 0.01 * self.sign
                q.extend([chunk] * 4)
            out[i] = q.popleft()
        return out


def test_traced_rollouts_record_each_step_and_say_where_objects_hang_and_fall():
    from bikc.diagnose import rollout_diagnostics

    task = {"name": "transfer_cube", "cameras": []}
    spec = RolloutSpec(task=task, seeds=[900_000_000], trace=True)
    ok = evaluate(ExpertPolicy(task), spec)["episodes"][0]
    tr = ok["trace"]
    steps = ok["steps"]
    assert ok["success"] and ok["trace_objects"] == ["box"] and "new_chunk" not in tr  # the expert keeps no queues
    assert tr["qpos"].shape == (steps, 14) and tr["action"].shape == (steps, 14) and tr["fingers"].shape == (steps, 2, 3)
    assert tr["object_state"].shape == (steps, 7) and np.allclose(tr["qpos"][0, :6], tr["qpos"][1, :6], atol=0.05)
    dropped = evaluate(OpenRightAt(task), spec)["episodes"][0]
    assert not dropped["success"] and dropped["drops"]
    rd = rollout_diagnostics([ok, dropped], ["grasp", "lift", "transfer"])
    held = rd["per_rollout"][0]["holds"]["box"]
    assert held["gripper"] == "right" and 40 < held["below_fingers_mm"] < 90  # the picker holds the cube under its fingers
    fall = rd["per_rollout"][1]["falls"][0]
    assert OpenRightAt.t_open <= fall["fall_onset"] < fall["landed_at"] == dropped["drops"][0]["t"]
    assert rd["successes"] == 1 and rd["failures_summary"]["with_a_drop"] == 1 and rd["successes_summary"]["with_a_drop"] == 0
    assert rd["failures_by_stages_reached"] == {"lift": 1}  # grasped and lifted, never transferred


def test_the_demonstrations_holds_are_measured_as_the_rollouts_and_the_rollouts_banded_against_them():
    from bikc.data.record import record_episode
    from bikc.diagnose import (
        SLIDE_AFTER,
        _holds,
        demonstration_hold_details,
        demonstration_holds,
        hold_values,
        holds_against_demonstrations,
        rollout_diagnostics,
    )
    from bikc.registry import TASKS

    task = {"name": "transfer_cube", "cameras": []}
    e = evaluate(ExpertPolicy(task), RolloutSpec(task=task, seeds=[900_000_000], trace=True))["episodes"][0]
    env = TASKS.build(task, where="task")
    try:
        tr = e["trace"]
        # forward kinematics of the recorded joint states puts the fingers where the simulation had them (a
        # recorded state keeps one finger of each gripper, the other mirrored: off by a few mm while one grasps)
        off = np.abs(env.fingers_for(tr["qpos"]) - tr["fingers"])
        assert np.median(off) < 1e-4 and off.max() < 5e-3
        before, fingers = env.physics.data.qpos.copy(), env.finger_positions()
        with pytest.raises(ValueError, match=r"\(T, 14\)"):
            env.fingers_for(tr["qpos"][:, :13])
        env.fingers_for(tr["qpos"][100:105])
        # the env's own state is put back, its body poses with it
        assert np.array_equal(env.physics.data.qpos, before) and np.array_equal(env.finger_positions(), fingers)
        ep, ok = record_episode(env, 900_000_000)  # the expert's own demonstration of the same seed
        demo = demonstration_holds([ep], env, ["box"])
        details = demonstration_hold_details([ep], env, ["box"])
    finally:
        env.close()
    assert ok and set(demo[0]) == {"box"} and hold_values(details) == demo
    slides = hold_values(details, "slid_mm")
    rolled = rollout_diagnostics([e], ["grasp", "lift", "transfer"], demonstrations=demo, demonstration_slides=slides)
    held = rolled["per_rollout"][0]["holds"]["box"]
    assert demo[0]["box"] == pytest.approx(held["below_fingers_mm"], abs=1.0)
    # the expert's smooth arms do not shake the box down its fingers; the rollout's slide is the recording's
    assert abs(slides[0]["box"]) < 2.0 and held["slid_mm"] == pytest.approx(slides[0]["box"], abs=1.0)
    assert rolled["slid_in_demonstrations_mm"] == {"box": slides[0]["box"]}
    assert rolled["successes_summary"]["slid_mm"] == {"box": held["slid_mm"]}
    # a slide on a synthetic trace: lifted at step 10, the object 5 mm lower in the fingers from step 60 on
    z = np.r_[np.zeros(10), np.linspace(0.04, 0.2, 110)]
    state = np.zeros((120, 7))
    state[:, 2] = z - np.where(np.arange(120) >= 60, 0.005, 0.0)
    fingers = np.zeros((120, 2, 3))
    fingers[:, 1, 2] = z + 0.06
    fingers[:, 0, 2] = 5.0  # the other gripper far away
    h = _holds(state, fingers, ["box"], 0.03, 25, later=50)["box"]
    assert h["gripper"] == "right" and h["lifted_at"] == 10 and h["below_fingers_mm"] == pytest.approx(60.0)
    assert h["slid_mm"] == pytest.approx(5.0)
    assert "slid_mm" not in _holds(state[:80], fingers[:80], ["box"], 0.03, 25, later=50)["box"]  # too short to tell
    # an object that falls out of the fingers before the slide's window ends has no slide, only where it fell
    n = 10 + SLIDE_AFTER + 25 + 20
    z = np.r_[np.zeros(10), np.full(50, 0.1), np.linspace(0.1, 0.0, 10), np.zeros(n - 70)]
    state = np.zeros((n, 7))
    state[:, 2] = z
    fingers = np.zeros((n, 2, 3))
    fingers[:, 1, 2] = np.r_[np.full(10, 0.06), np.full(n - 10, 0.16)]
    fingers[:, 0, 2] = 5.0
    fell = {"seed": 0, "success": False, "reached": [True, True, False], "trace_objects": ["box"],
            "trace": {"action": np.zeros((n, 14)), "object_state": state, "fingers": fingers},
            "drops": [{"object": "box", "t": 70}]}
    assert "slid_mm" in _holds(state, fingers, ["box"], 0.03, 25)["box"]  # measured on the height alone, the fall
    row = rollout_diagnostics([fell], ["grasp", "lift", "transfer"])["per_rollout"][0]
    assert row["falls"][0]["fall_onset"] == 62 and row["holds"]["box"]["fell_at"] == 62  # 2 cm below its top
    assert "slid_mm" not in row["holds"]["box"] and row["holds"]["box"]["below_fingers_mm"] == pytest.approx(60.0)
    banded = rolled["holds_against_demonstrations"]["box"]
    assert banded["demonstrations"] == 1 and sum(banded[b]["successes"] for b in ("closer", "within", "farther")) == 1
    # banding: the demonstrations' 10-90% range, rollouts closer, within, farther (one without a lift is left out)
    demos = [{"box": float(v)} for v in range(50, 60)]
    rows = [{"holds": {"box": {"below_fingers_mm": mm}}, "success": ok_} for mm, ok_ in ((45.0, True), (55.0, False), (55.5, True), (70.0, False))]
    rows.append({"holds": {}, "success": False})
    h = holds_against_demonstrations(rows, demos)["box"]
    assert h["range_mm"] == pytest.approx([50.9, 58.1]) and h["demonstrations"] == 10 and h["median_mm"] == 54.5
    assert h["closer"] == {"rollouts": 1, "successes": 1} and h["within"] == {"rollouts": 2, "successes": 1}
    assert h["farther"] == {"rollouts": 1, "successes": 0}


def test_traced_rollouts_mark_new_chunks_and_split_the_action_change_there():
    from bikc.diagnose import rollout_diagnostics

    spec = RolloutSpec(task={"name": "transfer_cube", "cameras": []}, seeds=[1_000_000_005], max_steps=20, trace=True)
    e = evaluate(ChunkHold(), spec)["episodes"][0]
    assert e["trace"]["new_chunk"].tolist() == [t % 4 == 0 for t in range(20)]
    row = rollout_diagnostics([e], ["grasp", "lift", "transfer"])["per_rollout"][0]
    assert row["step_at_new_chunk"] == pytest.approx(0.02, abs=1e-6) and row["step_within_chunk"] == pytest.approx(0.0, abs=1e-6)
