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
from bikc.errors import ConfigError, RegistryError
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


def test_transfer_expert_revisions_move_only_the_receivers_handover_and_record_apart(tmp_path):
    """task.expert_revision: Transfer Cube's expert 2 (the default) puts the receiver lower at the handover
    than expert 1; both replay successfully, everything before the receiver's approach is the same, and a
    recording says which one made it (revision 1's spec is that of recordings made before the option)."""
    from bikc.data.record import RecordSpec, read_manifest, record_dataset
    from bikc.data.shards import read_episodes
    from bikc.envs.experts import HANDOVER, EndEffectorSim, check_seed

    new, old = make("transfer_cube", cameras=[]), make("transfer_cube", cameras=[], expert_revision=1)
    assert (new.expert_revision(), old.expert_revision()) == (2, 1) and HANDOVER[1] != HANDOVER[2]
    a_new, a_old = plan_episode(new, 4).actions, plan_episode(old, 4).actions
    np.testing.assert_array_equal(a_new[:230], a_old[:230])  # the receiver's approach waypoint (t = 240) is shared
    assert np.abs(a_new[270:300, :6] - a_old[270:300, :6]).max() > 0.01  # its handover pose is not
    assert check_seed(new, 4, EndEffectorSim(type(new)))[1] and check_seed(old, 4, EndEffectorSim(type(old)))[1]
    for revision, version in ((None, "bikc-expert-1-handover2"), (1, "bikc-expert-1")):
        out = tmp_path / f"rev{revision}"
        record_dataset(RecordSpec(task={"name": "transfer_cube", "cameras": [], "expert_revision": revision}, episodes=1), out)
        spec_task = read_manifest(out)["spec"]["task"]
        assert spec_task.get("expert_revision") == (2 if revision is None else None)  # 1: left out, as before the option
        assert next(iter(read_episodes(out))).meta["expert_version"] == version
    with pytest.raises(ConfigError, match=r"task.expert_revision=3: task 'transfer_cube' has scripted expert revision\(s\) \[1, 2\]"):
        make("transfer_cube", cameras=[], expert_revision=3).expert_revision()
    with pytest.raises(ConfigError, match=r"task 'insertion' has scripted expert revision\(s\) \[1, 2\]; give one of them or null \(the default, 2\)"):
        make("insertion", cameras=[], expert_revision=3).expert_revision()


def test_insertion_expert_revision_2_servoes_the_right_arm_onto_the_socket_in_the_replay(tmp_path):
    """task.expert_revision=2 on Insertion (the default; 1 is the earlier expert): the replay's right-arm targets are corrected
    from step 255 on so that the peg's tip meets the socket's axis, the recorded actions are the corrected
    targets (identical to revision 1's before the servo starts, the left arm and grippers untouched), and
    seeds whose revision-1 replay misses the sleeve go in; a recording names the revision."""
    from bikc.data.record import RecordSpec, read_manifest, record_dataset, record_episode
    from bikc.data.shards import read_episodes
    from bikc.envs.experts import EndEffectorSim, InsertionServo

    old, new = make("insertion", cameras=[], expert_revision=1), make("insertion", cameras=[])
    assert (old.expert_revision(), new.expert_revision()) == (1, 2)
    assert old.expert_servo() is None and isinstance(new.expert_servo(), InsertionServo)
    seeds = range(800_000_004, 800_000_007)  # revision 1's replays of these miss the sleeve (measured: 0 of 3)
    ok = {}
    for name, env in (("old", old), ("new", new)):
        ee = EndEffectorSim(type(env))
        ok[name] = [record_episode(env, s, dart=0.01, ee=ee) for s in seeds]
    a_old, a_new = ok["old"][0][0].arrays["action"], ok["new"][0][0].arrays["action"]
    np.testing.assert_array_equal(a_new[:255], a_old[:255])  # the servo starts at step 255
    np.testing.assert_array_equal(a_new[:, :7], a_old[:, :7])  # the left arm and its gripper are untouched
    np.testing.assert_array_equal(a_new[:, 13], a_old[:, 13])  # so is the right gripper
    assert np.abs(a_new[300:, 7:13] - a_old[300:, 7:13]).max() > 1e-3  # the right arm's targets moved
    assert sum(g for _, g in ok["new"]) > sum(g for _, g in ok["old"]), ([g for _, g in ok["old"]], [g for _, g in ok["new"]])
    # the offset across the socket's axis: a peg lying on the axis has none, one 5 mm above it 5 mm up
    state = np.zeros(14)
    state[3] = state[10] = 1.0
    state[0:3], state[7:10] = [0.2, 0.5, 0.15], [0.0, 0.5, 0.15]
    np.testing.assert_allclose(InsertionServo.tip_offset(state), 0.0, atol=1e-12)
    state[2] += 0.005
    np.testing.assert_allclose(InsertionServo.tip_offset(state), [0.0, 0.0, 0.005], atol=1e-12)
    out = tmp_path / "rev2"
    record_dataset(RecordSpec(task={"name": "insertion", "cameras": [], "expert_revision": 2}, episodes=1), out)
    assert read_manifest(out)["spec"]["task"]["expert_revision"] == 2
    assert next(iter(read_episodes(out))).meta["expert_version"] == "bikc-expert-1-servo2"


def test_dart_recording_executes_perturbed_targets_and_records_the_experts():
    """data.dart: the replay runs the expert's targets plus a smooth offset on the arm joints; the recorded
    actions are the expert's own, the offset is kept, and keyposes are read from the poses less it."""
    from bikc.data.record import dart_offsets, record_episode
    from bikc.envs.experts import EndEffectorSim
    from bikc.keyposes.label import DART_LAG, keypose_poses

    off = dart_offsets(3, 4000, 0.02, 10)
    assert np.all(off[:, [6, 13]] == 0) and abs(off[:, :6].std() - 0.02) < 0.004  # stationary std, grippers untouched
    lag1 = np.mean(off[1:, 0] * off[:-1, 0]) / off[:, 0].var()
    assert 0.85 < lag1 < 0.95  # correlation exp(-1/10) = 0.905 from one step to the next
    np.testing.assert_array_equal(off, dart_offsets(3, 4000, 0.02, 10))  # seeded

    env = make("transfer_cube", cameras=[])
    ee = EndEffectorSim(type(env))
    clean, _ = record_episode(env, 1, ee=ee)
    ep, _ = record_episode(env, 1, ee=ee, dart=0.02)
    np.testing.assert_array_equal(ep.arrays["action"], clean.arrays["action"])  # the expert's targets
    assert "dart_offset" not in clean.arrays and ep.meta["dart"] == 0.02
    moved = np.linalg.norm(ep.arrays["qpos"][:, :6] - clean.arrays["qpos"][:, :6], axis=1).mean()
    assert moved > 0.02  # the states left the demonstrated path
    poses = keypose_poses(ep)
    np.testing.assert_allclose(poses[DART_LAG:], ep.arrays["qpos"][DART_LAG:] - ep.arrays["dart_offset"][:-DART_LAG], rtol=0, atol=1e-6)
    back = np.linalg.norm(poses[:, :6] - clean.arrays["qpos"][:, :6], axis=1).mean()
    assert back < 0.6 * moved  # less the offset, the poses are nearer the expert's own


@pytest.mark.parametrize("task", ["transfer_cube", "insertion"])
def test_variants_change_the_objects_and_add_distractors(task):
    from bikc.envs.variants import DISTRACTOR_REGION

    plain = make(task)
    base = plain.reset(1_000_000_000)
    colour = make(task, variant=["colour"])
    geom = next(iter(colour.variant_colours))
    assert not np.allclose(colour.physics.named.model.geom_rgba[geom], plain.physics.named.model.geom_rgba[geom])
    assert not np.array_equal(colour.reset(1_000_000_000)["images"]["top"], base["images"]["top"])
    size = make(task, variant=["size"], object_scale=0.8)
    np.testing.assert_allclose(size.physics.named.model.geom_size[geom], 0.8 * plain.physics.named.model.geom_size[geom])
    obs = size.reset(1_000_000_000)
    np.testing.assert_allclose(obs["object_state"][2::7], 0.8 * base["object_state"][2::7], atol=1e-3)  # resting lower
    np.testing.assert_allclose(obs["object_state"][0:2], base["object_state"][0:2], atol=1e-3)  # at the same place
    dis = make(task, variant=["distractors"], distractors=3)
    assert dis.physics.model.nq == plain.physics.model.nq + 3 * 7
    obs = dis.reset(1_000_000_000)
    np.testing.assert_array_equal(obs["object_state"], base["object_state"])  # the state configs' input is unchanged
    start = [dis.physics.named.data.xpos[f"distractor_{i}"].copy() for i in range(3)]
    (x0, x1), (y0, y1) = DISTRACTOR_REGION
    assert all(x0 <= p[0] <= x1 and y0 <= p[1] <= y1 for p in start)
    for _ in range(30):
        obs = dis.step(obs["qpos"])
    assert all(np.linalg.norm(dis.physics.named.data.xpos[f"distractor_{i}"] - start[i]) < 2e-3 for i in range(3))  # at rest
    names = dis.contacts.geom_names
    assert all(dis.contacts.geom_to_entity[names.index(f"distractor_{i}")] is None for i in range(3))  # no task entity
    other = make(task, variant=["distractors"], distractors=3)
    other.reset(1_000_000_001)
    assert not np.allclose(other.physics.named.data.xpos["distractor_0"], start[0])  # placed by the seed


def test_variant_errors_and_recording_refuses_them(tmp_path):
    from bikc.data.record import RecordSpec, record_dataset
    from bikc.data.shards import DataError

    with pytest.raises(Exception, match=r"unknown task.variant \['shiny'\]"):
        TASKS.validate({"name": "transfer_cube", "variant": ["shiny"]}, where="task")
    with pytest.raises(DataError, match="evaluation only"):
        record_dataset(RecordSpec(task={"name": "transfer_cube", "cameras": [], "variant": ["size"]}, episodes=1), tmp_path / "d")
    assert not (tmp_path / "d").exists()


def test_multi_modal_task_records_both_modes_and_detects_the_one_a_rollout_took():
    env = make("transfer_cube_modes", cameras=[], mode_ratio=0.5)
    modes = [env.demo_mode(s) for s in range(200)]
    assert set(modes) == {"right_first", "left_first"} and 0.4 < modes.count("right_first") / 200 < 0.6
    assert make("transfer_cube_modes", cameras=[], mode_ratio=1.0).demo_mode(7) == "right_first"
    for seed in (modes.index("right_first"), modes.index("left_first")):
        plan, obs = replay(env, seed)
        flags = np.stack([o["stages"] for o in obs[1:]])
        assert episode_stages(flags, env.cfg.stage_min_steps).success, seed  # grasp, lift, handed over
        assert env.behaviour_mode() == modes[seed]
        env.reset(seed)
        assert env.behaviour_mode() is None  # a new episode forgets the last one's mode
    # the expert's end-effector rollout reads the same predicates: the last replay's mode must not leak in
    from bikc.envs.experts import EndEffectorSim, check_seed

    ee = EndEffectorSim(type(env))
    replay(env, modes.index("right_first"))
    flags = plan_episode(env, modes.index("left_first"), ee=ee).ee_stage_flags
    assert first_sustained(flags[:, 2], 3) > 280  # "transfer" after the handover (t ~ 300), not when the left arm lifts
    replay(env, modes.index("right_first"))
    assert check_seed(env, modes.index("left_first"), ee) == (True, True)


def test_mode_summary_and_table():
    from bikc.results import mode_summary, modes_table

    eps = [{"mode": "right_first", "success": True}, {"mode": "right_first", "success": False},
           {"mode": "left_first", "success": True}, {"mode": None, "success": False}]
    s = mode_summary(eps, ("right_first", "left_first"))
    assert s["right_first"] == {"rollouts": 2, "share": 0.5, "success": 0.5}
    assert s["none"]["rollouts"] == 1 and s["left_first"]["success"] == 1.0
    assert mode_summary(eps, None) is None
    table = modes_table([{"method": "cp", "results": {"modes": s}}])
    assert "| cp | 50 | 25 | 25 | 50 | 100 |" in table


def test_expert_policy_plays_insertion_revision_2_as_the_replay_does():
    """ExpertPolicy (the expert as a rollout policy) applies revision 2's servo from the observations: its
    actions are the targets the recorder's replay (no DART) records for the same seed."""
    from bikc.data.record import record_episode
    from bikc.envs.runner import ExpertPolicy, RolloutSpec, evaluate

    task = {"name": "insertion", "cameras": [], "expert_revision": 2}
    seed = 800_000_004
    recorded = record_episode(make("insertion", cameras=[], expert_revision=2), seed)[0].arrays["action"]
    out = evaluate(ExpertPolicy(task), RolloutSpec(task=task, seeds=[seed], workers=1, batch_size=1, trace=True))
    played = out["episodes"][0]["trace"]["action"]
    assert np.abs(recorded[300:, 7:13] - plan_episode(make("insertion", cameras=[], expert_revision=1), seed).actions[300:, 7:13]).max() > 1e-3
    np.testing.assert_allclose(played, recorded[: len(played)], atol=1e-5)


def test_quat_rotate_one_vector_or_row_by_row():
    """quat_rotate is q v q* for one quaternion and, row by row, for stacked ones (insertion_failures.py rotates whole
    traces at once): each row agrees with the Hamilton product, a rotation keeps lengths and the conjugate undoes it."""
    from bikc.envs.rotations import quat_conj, quat_from_axis_angle, quat_mul, quat_rotate

    rng = np.random.default_rng(0)
    q = rng.normal(size=(6, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    v = rng.normal(size=(6, 3))
    batched = quat_rotate(q, v)
    for qi, vi, out in zip(q, v, batched, strict=True):
        product = quat_mul(quat_mul(qi, np.concatenate([[0.0], vi])), quat_conj(qi))
        assert np.allclose(out, product[1:]) and abs(product[0]) < 1e-12
        assert np.allclose(quat_rotate(qi, vi), out)
    assert np.allclose(np.linalg.norm(batched, axis=1), np.linalg.norm(v, axis=1))
    assert np.allclose(quat_rotate(quat_conj(q), batched), v)
    assert np.allclose(quat_rotate(quat_from_axis_angle([0, 0, 1], 90), [1.0, 0.0, 0.0]), [0.0, 1.0, 0.0])
