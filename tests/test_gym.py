"""The gymnasium environments (bikc/envs/gym.py) against bikc's own runner, on the real simulation."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import bikc.envs.gym  # noqa: F401  - registers bikc/TransferCube-v0 and bikc/Insertion-v0
from bikc.envs.gym import BikcPolicy
from bikc.envs.runner import ExpertPolicy, RolloutSpec, evaluate

SEEDS = list(range(1_000_000_000, 1_000_000_010))


def test_a_plain_gymnasium_loop_and_the_runner_agree_on_the_same_seeds():
    """The scripted expert through BikcPolicy in a plain loop over gymnasium.make's env gives the same
    per-stage success, step by step, as bikc's runner on the same 10 seeds."""
    task = {"name": "transfer_cube", "cameras": []}
    ref = evaluate(ExpertPolicy(task), RolloutSpec(task=task, seeds=SEEDS, workers=1, batch_size=1))["episodes"]
    env = gym.make("bikc/TransferCube-v0", obs_type="state")
    policy = BikcPolicy(ExpertPolicy(task))
    for seed, want in zip(SEEDS, ref, strict=True):
        obs, info = env.reset(seed=seed)
        policy.reset(seed)
        steps, done = 0, False
        while not done:
            obs, reward, terminated, truncated, info = env.step(policy(obs))
            steps += 1
            done = terminated or truncated
        assert list(info["stages"].values()) == want["reached"], seed
        assert info["is_success"] == want["success"] and steps == want["steps"], seed
        assert reward == sum(want["reached"]) and truncated == (not terminated)
    assert sum(e["success"] for e in ref) >= 8  # the comparison is not between two failures
    env.close()


def test_observations_spaces_seeding_and_render():
    env = gym.make("bikc/Insertion-v0", obs_type="pixels_agent_pos", observation_height=48, observation_width=64,
                   visualization_height=60, visualization_width=80)
    obs, info = env.reset(seed=7)
    assert env.observation_space.contains(obs) and obs["pixels"]["top"].shape == (48, 64, 3)
    assert set(info["stages"]) == {"grasp", "contact", "insert"} and info["seed"] == 7 and info["t"] == 0
    again, _ = env.reset(seed=7)
    np.testing.assert_array_equal(obs["agent_pos"], again["agent_pos"])
    np.testing.assert_array_equal(obs["pixels"]["top"], again["pixels"]["top"])  # the same scene for the same seed
    obs, reward, terminated, truncated, info = env.step(obs["agent_pos"].astype(np.float32))  # hold still
    assert env.observation_space.contains(obs) and reward == 0.0 and not terminated and info["t"] == 1
    assert env.render().shape == (60, 80, 3)
    assert env.spec.max_episode_steps == 400
    with pytest.raises(ValueError, match=r"action must have shape \(14,\)"):
        env.step(np.zeros(7))
    env.close()
    top = gym.make("bikc/TransferCube-v0", obs_type="pixels", observation_height=32, observation_width=40)
    obs, _ = top.reset(seed=1)
    assert set(obs) == {"top"} and obs["top"].dtype == np.uint8  # gym-aloha's "pixels" layout
    top.close()


def test_gymnasium_env_checker_passes():
    from gymnasium.utils.env_checker import check_env

    env = bikc.envs.gym.BikcEnv("transfer_cube", obs_type="state")
    check_env(env, skip_render_check=True)
    env.close()


def test_bad_settings_are_clear_errors(tmp_path):
    from bikc.errors import BikcError

    with pytest.raises(ValueError, match="obs_type must be one of"):
        bikc.envs.gym.BikcEnv(obs_type="rgb")
    with pytest.raises(BikcError, match="is not a run folder"):
        BikcPolicy.from_run(tmp_path)
