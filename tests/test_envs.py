from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

import bikc.builtins  # noqa: F401
from bikc.envs import gl
from bikc.envs.aloha import first_sustained
from bikc.envs.experts import plan_episode
from bikc.envs.metrics import EpisodeStages, episode_stages, summarize
from bikc.errors import RegistryError
from bikc.registry import TASKS

SMALL = {"cameras": ["top"], "resolution": [48, 64]}


def make(name: str, **kw):
    return TASKS.build({"name": name, **SMALL, **kw})


def replay(env, seed):
    plan = plan_episode(env, seed)
    obs = [env.reset(seed)]
    for a in plan.actions:
        obs.append(env.step(a))
    return plan, obs


def test_tasks_are_registered_and_unknown_lists_them():
    assert {"transfer_cube", "insertion"} <= set(TASKS.names())
    with pytest.raises(RegistryError, match=r"unknown task 'transfer_cub'; did you mean 'transfer_cube'.*insertion"):
        TASKS.build({"name": "transfer_cub"})


def test_observation_layout_and_resolution():
    env = make("insertion", cameras=["top", "left_wrist"])
    obs = env.reset(3)
    assert obs["qpos"].shape == (14,) and obs["qvel"].shape == (14,)
    assert obs["object_state"].shape == (14,)  # peg and socket poses
    assert obs["images"]["top"].shape == (48, 64, 3) and obs["images"]["left_wrist"].dtype == np.uint8
    assert obs["qpos"][6] == pytest.approx(0.0998, abs=2e-3)  # START_ARM_POSE fingers, normalized
    with pytest.raises(ValueError, match=r"shape \(14,\)"):
        env.step(np.zeros(13))


def test_reset_is_deterministic_and_envs_do_not_interfere():
    a, b = make("transfer_cube", cameras=[]), make("transfer_cube", cameras=[])
    oa = a.reset(7)
    b.reset(8)
    assert not np.allclose(a.object_state(), b.object_state())
    np.testing.assert_array_equal(a.object_state(), oa["object_state"])  # b's reset left a alone
    again = a.reset(7)
    np.testing.assert_array_equal(again["object_state"], oa["object_state"])
    np.testing.assert_array_equal(again["qpos"], oa["qpos"])


def test_object_pose_ranges():
    tc, ins = make("transfer_cube", cameras=[]), make("insertion", cameras=[])
    for s in range(20):
        cube = tc.object_pose_for_seed(s)
        assert 0.0 <= cube[0] <= 0.2 and 0.4 <= cube[1] <= 0.6
        peg, sock = ins.object_pose_for_seed(s)[:3], ins.object_pose_for_seed(s)[7:10]
        assert 0.1 <= peg[0] <= 0.2 and -0.2 <= sock[0] <= -0.1 and 0.4 <= peg[1] <= 0.6 and 0.4 <= sock[1] <= 0.6


@pytest.mark.parametrize("task", ["transfer_cube", "insertion"])
def test_expert_succeeds_in_joint_replay(task):
    env = make(task, cameras=[])
    for seed in (11, 12):
        _, obs = replay(env, seed)
        result = episode_stages(np.stack([o["stages"] for o in obs[1:]]), env.cfg.stage_min_steps)
        assert result.success, (task, seed, result)
        assert result.first_step == sorted(result.first_step)  # stages are reached in order


def test_contact_graph_edges_at_grasp_transfer():
    env = make("transfer_cube", cameras=[])
    _, obs = replay(env, 5)
    edges0 = env.contacts.edges(obs[0]["contacts"])
    assert ("table", "cube") in edges0 and ("right_gripper", "cube") not in edges0
    stages = np.stack([o["stages"] for o in obs[1:]])
    grasp = episode_stages(stages).first_step[0]
    held = env.contacts.edges(obs[grasp + 20]["contacts"])
    assert ("right_gripper", "cube") in held
    handed = env.contacts.edges(obs[-1]["contacts"])
    assert ("left_gripper", "cube") in handed and ("table", "cube") not in handed


def test_contact_graph_edges_at_grasp_insertion():
    env = make("insertion", cameras=[])
    _, obs = replay(env, 6)
    stages = np.stack([o["stages"] for o in obs[1:]])
    grasp = episode_stages(stages).first_step[0]
    edges = env.contacts.edges(obs[grasp + 5]["contacts"])
    assert ("left_gripper", "socket") in edges and ("right_gripper", "peg") in edges
    assert ("table", "peg") not in edges and ("table", "socket") not in edges
    assert any(("peg", "socket") in env.contacts.edges(o["contacts"]) for o in obs[grasp:])


def test_first_sustained_ignores_one_step_flicker():
    flags = np.array([0, 1, 0, 1, 1, 0, 1, 1, 1, 1])
    assert first_sustained(flags, 3) == 6
    assert first_sustained(flags, 1) == 1
    assert first_sustained(np.zeros(5), 1) == -1


def test_stage_summary_conditional_and_cumulative():
    eps = [
        EpisodeStages([True, True, True], [1, 2, 3]),
        EpisodeStages([True, True, False], [1, 2, -1]),
        EpisodeStages([True, False, False], [1, -1, -1]),
        EpisodeStages([False, False, False], [-1, -1, -1]),
    ]
    s = summarize(["a", "b", "c"], eps)
    assert s["cumulative"] == {"a": 0.75, "b": 0.5, "c": 0.25}
    assert s["conditional"] == {"a": 0.75, "b": pytest.approx(2 / 3), "c": 0.5}
    assert s["overall"] == pytest.approx(np.prod(list(s["conditional"].values())))


def test_later_stage_without_earlier_does_not_count():
    flags = np.zeros((20, 3), dtype=np.uint8)
    flags[5:15, 1] = 1  # "lift" without "grasp" (impossible physically; must not count)
    assert episode_stages(flags).reached == [False, False, False]


def test_gl_picks_a_backend_when_unset():
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    code = "import logging; logging.basicConfig(level=logging.INFO); from bikc.envs.gl import ensure_gl; print(ensure_gl())"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() in ("egl", "osmesa")
    assert "MUJOCO_GL was unset: using" in out.stderr


def test_gl_missing_stack_names_debian_packages(monkeypatch):
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.setattr(gl, "_loadable", lambda names: False)
    with pytest.raises(gl.GLError, match="apt-get install libegl1"):
        gl.ensure_gl()
    monkeypatch.setenv("MUJOCO_GL", "egl")
    with pytest.raises(gl.GLError, match="MUJOCO_GL=egl but"):
        gl.ensure_gl()


def test_noise_injection_varies_the_demo_and_keeps_it_valid():
    from bikc.envs.experts import EndEffectorSim, check_seed

    env = make("transfer_cube", cameras=[])
    base = plan_episode(env, 4).actions
    noisy = plan_episode(env, 4, noise=0.01).actions
    again = plan_episode(env, 4, noise=0.01).actions
    assert np.abs(noisy - base).max() > 1e-3  # the waypoints moved
    np.testing.assert_array_equal(noisy, again)  # noise is seeded: deterministic per (seed, noise)
    assert check_seed(env, 4, EndEffectorSim(type(env)), noise=0.01)[1]
