"""The deployed controllers: Algorithm 1's switching, batching, resets; chunk execution and ACT's
temporal ensembling. The networks here are scripted stand-ins with the LightningModules' interface
(``predict``, ``predict_chunk``, saved hyper-parameters), so each test controls exactly which keypose
is predicted and which joint state is observed; the controllers themselves are the real ones."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import torch

from bikc.config import EvaluateSection
from bikc.policy import ChunkPolicy, HierarchicalPolicy, TemporalEnsemblePolicy, keypose_reached
from bikc.policy.base import smoothing_matrix
from bikc.policy.ensemble import GeneratorEnsemble

HP = {"model": {"obs_horizon": 2, "use_object_state": False}, "obs_spec": {"cameras": []}}
SECTION = SimpleNamespace(obs_horizon=2, use_object_state=False)  # what a policy reads of a module's config section


class ScriptedPredictor(torch.nn.Module):
    """The j-th call for an env returns keypose ``targets[j]`` (the same for every env), with mode
    ``modes[j]``; records which rows (by their k_cur) were asked."""

    def __init__(self, targets: np.ndarray, modes: list[int]) -> None:
        super().__init__()
        self.hparams, self.section = HP, SECTION
        self.targets, self.modes = targets, modes
        self.calls: list[int] = []  # batch sizes
        self.k_cur_seen: list[np.ndarray] = []
        self.count: dict[bytes, int] = {}

    def predict(self, batch, generator=None):
        k_cur = batch["keypose_cur"].numpy()
        self.calls.append(len(k_cur))
        self.k_cur_seen.append(k_cur.copy())
        j = np.array([self._index(k) for k in k_cur])
        return torch.as_tensor(self.targets[j]), torch.as_tensor(np.array(self.modes, dtype=np.float32)[j])

    def _index(self, k_cur: np.ndarray) -> int:
        # k_cur is the start pose (zeros here) or the previous target: its index + 1
        for j, t in enumerate(self.targets):
            if np.allclose(k_cur, t):
                return min(j + 1, len(self.targets) - 1)
        return 0


class ScriptedGenerator(torch.nn.Module):
    """Chunks of H actions whose value at step h is (h + 1) * 100 + the conditioning keypose's first value."""

    horizon = 16

    def __init__(self, use_keypose: bool = True) -> None:
        super().__init__()
        self.hparams, self.section = HP, SECTION
        self.use_keypose = use_keypose
        self.calls: list[int] = []
        self.stage_times: list[list[int]] = []  # what each call was told of its sub-stage's age

    def predict_chunk(self, batch, generator=None):
        b = batch["state"].shape[0]
        self.calls.append(b)
        self.stage_times.append(batch["stage_time"].tolist())
        base = batch["keypose_next"][:, :1].numpy() if self.use_keypose else batch["state"][:, -1, :1].numpy()
        steps = (np.arange(self.horizon)[None, :, None] + 1) * 100.0
        return torch.as_tensor(np.broadcast_to(steps + base[:, :, None], (b, self.horizon, 14)).astype(np.float32))


def obs(qpos: np.ndarray, t: int | np.ndarray, active=None):
    n = len(qpos)
    return {"qpos": np.asarray(qpos, dtype=np.float32), "qvel": np.zeros((n, 14)), "object_state": np.zeros((n, 7)),
            "images": {}, "t": np.full(n, t) if np.isscalar(t) else t, "seed": np.arange(n),
            "active": np.ones(n, bool) if active is None else np.asarray(active)}


def hierarchical(modes: list[int], n: int, n_action_steps: int = 8, **options):
    """A controller over the scripted networks, reset for ``n`` envs."""
    pred, gen = ScriptedPredictor(_targets(), modes=modes), ScriptedGenerator()
    pol = HierarchicalPolicy(pred, gen, n_action_steps=n_action_steps, eps=0.06, **options)
    pol.reset(n)
    return pol, pred, gen


def test_reached_needs_both_arms_in_coordination_and_either_arm_otherwise():
    k = np.zeros((4, 14))
    q = np.zeros((4, 14))
    q[0, 7:] = 1.0  # left arm at the keypose, right arm far
    q[1, :7] = 1.0  # right arm at the keypose, left arm far
    q[2] = 0.01  # both within eps: L2 over 7 values of 0.01 = 0.026
    q[3] = 1.0  # neither
    assert keypose_reached(q, k, np.zeros(4, bool), eps=0.06).tolist() == [True, True, True, False]
    assert keypose_reached(q, k, np.ones(4, bool), eps=0.06).tolist() == [False, False, True, False]
    q[2, 6] = 0.06  # the gripper value counts as one of the arm's 7 joint values
    assert keypose_reached(q[2:3], k[:1], np.ones(1, bool), eps=0.06).tolist() == [False]


def test_coordination_rule_is_one_for_the_controller_and_the_diagnostic():
    from bikc.reach import coordination_from_probability
    p = np.array([0.0, 0.2, 0.5, 0.9, 1.0])
    assert coordination_from_probability(p, 0.5).tolist() == [False, False, False, True, True]
    assert coordination_from_probability(p, 0.0).all()  # 0 puts every keypose in coordination, p == 0 too
    assert not coordination_from_probability(p, 1.0).any()
    for threshold in (0.0, 0.5, 1.0):
        pol, _, _ = hierarchical([0, 1], 2, mode_threshold=threshold)
        assert pol._coordination(p).tolist() == coordination_from_probability(p, threshold).tolist()


def test_reach_joints_arm_leaves_the_grippers_out():
    k = np.zeros((1, 14))
    q = np.zeros((1, 14))
    q[0, 6], q[0, 13] = 0.07, 0.07  # both grippers 0.07 off (a grasp stopped by the object), the joints on the keypose
    coord = np.ones(1, bool)
    assert keypose_reached(q, k, coord, eps=0.06).tolist() == [False]
    assert keypose_reached(q, k, coord, eps=0.06, joints="arm").tolist() == [True]
    q[0, 12] = 0.07  # an arm joint off still counts
    assert keypose_reached(q, k, coord, eps=0.06, joints="arm").tolist() == [False]
    with pytest.raises(ValueError, match="reach joints must be one of"):
        keypose_reached(q, k, coord, eps=0.06, joints="gripper")
    with pytest.raises(ValueError, match="reach_joints must be one of"):
        hierarchical([0, 0], n=1, reach_joints="grip")


def test_joint_norm_in_coordination_is_one_l2_over_both_arms():
    k = np.zeros((2, 14))
    q = np.zeros((2, 14))
    q[0, 0], q[0, 7] = 0.05, 0.05  # each arm 0.05 < eps, together sqrt(2) * 0.05 = 0.071 > eps
    q[1, 0], q[1, 7] = 0.04, 0.04  # together 0.057 < eps
    coord = np.ones(2, bool)
    assert keypose_reached(q, k, coord, eps=0.06).tolist() == [True, True]
    assert keypose_reached(q, k, coord, eps=0.06, coordination_norm="joint").tolist() == [False, True]
    assert keypose_reached(q, k, ~coord, eps=0.06, coordination_norm="joint").tolist() == [True, True]  # either arm


def test_reach_on_action_compares_the_executed_action():
    pol, pred, gen = hierarchical([0, 0, 0, 0], n=1, reach_on="action")
    pol.act(obs(np.zeros((1, 14)), 0))  # executes 101 + ...: far from keypose 1 (all ones)
    pol.act(obs(np.ones((1, 14)), 1))  # the joint state is at keypose 1, the last action is not
    assert pred.calls == [1]
    pol.last_action[0] = 1.0  # as if the executed action had been keypose 1
    pol.act(obs(np.zeros((1, 14)), 2))
    assert pred.calls == [1, 1]
    with pytest.raises(ValueError, match="reach_on"):
        hierarchical([0], n=1, reach_on="velocity")


def test_repredict_each_chunk_redraws_the_unreached_keypose():
    pol, pred, gen = hierarchical([0, 0, 0, 0], n=2, n_action_steps=4, repredict="chunk")
    far = np.full((2, 14), -5.0)
    for t in range(9):
        pol.act(obs(far if t else np.zeros((2, 14)), t))
    # the first prediction at t = 0, then a redraw before the chunks of t = 4 and t = 8; k_cur stays the start
    assert pred.calls == [2, 2, 2] and gen.calls == [2, 2, 2]
    assert all(np.allclose(k, 0.0) for k in pred.k_cur_seen)
    info = pol.episode_info(0)
    assert info["keyposes_predicted"] == 1 and info["keypose_redraws"] == 2 and info["events"][0]["first_t"] == 0
    never, _, _ = hierarchical([0, 0, 0, 0], n=2, n_action_steps=4)
    for t in range(9):
        never.act(obs(far if t else np.zeros((2, 14)), t))
    assert never.episode_info(0)["keypose_redraws"] == 0


def _targets(n: int = 4) -> np.ndarray:
    t = np.zeros((n, 14), dtype=np.float32)
    for j in range(n):
        t[j] = j + 1.0  # keypose j: every joint value j + 1
    return t


def test_switching_in_coordination_waits_for_both_arms():
    targets = _targets()
    pol, pred, gen = hierarchical([1, 0, 0, 0], n=1)
    o = obs(np.zeros((1, 14)), 0)
    a = pol.act(o)
    assert pred.calls == [1] and np.allclose(pred.k_cur_seen[0], 0.0)  # k_0 = the start pose
    assert a[0, 0] == pytest.approx(100 + 1.0)  # the chunk is conditioned on the first keypose
    q = np.zeros((1, 14))
    q[0, :7] = 1.0  # only the left arm at keypose 1 (coordination mode): no switch
    o = obs(q, 1)
    pol.act(o)
    assert pred.calls == [1]
    q[0, 7:] = 1.0  # both arms there: switch, predict from k_cur = keypose 1
    o = obs(q, 2)
    a = pol.act(o)
    assert pred.calls == [1, 1] and np.allclose(pred.k_cur_seen[1], targets[0])
    assert a[0, 0] == pytest.approx(100 + 2.0)  # the old chunk was dropped; new one aims at keypose 2
    info = pol.episode_info(0)
    assert info["keyposes_predicted"] == 2 and info["keyposes_reached"] == 1 and info["events"][0]["reached_at"] == 2


def test_each_keypose_event_keeps_each_arms_closest_approach():
    pol, pred, gen = hierarchical([1, 0, 0, 0], n=1)  # keypose 1 (all values 1.0) in coordination mode
    pol.act(obs(np.zeros((1, 14)), 0))
    assert "closest" not in pol.episode_info(0)["events"][0]  # nothing observed yet under this target
    path = [(0.9, 0.5), (0.97, 0.8), (0.95, 0.99)]  # (left, right) joint values: the left arm passes by, then backs off
    for t, (left, right) in enumerate(path, start=1):
        q = np.zeros((1, 14))
        q[0, :7], q[0, 7:] = left, right
        pol.act(obs(q, t))
    info = pol.episode_info(0)
    assert info["keyposes_reached"] == 0  # never both arms within eps at once
    closest = info["events"][0]["closest"]
    assert closest == pytest.approx([0.03 * np.sqrt(7), 0.01 * np.sqrt(7)], abs=1e-4)  # each arm's own best step
    q = np.ones((1, 14))  # both arms on keypose 1: reached; keypose 2's event starts its own record
    pol.act(obs(q, 4))
    info = pol.episode_info(0)
    assert info["events"][0]["closest"] == [0.0, 0.0] and info["events"][0]["reached_at"] == 4
    assert "closest" not in info["events"][1]
    pol.act(obs(q, 5))
    assert pol.episode_info(0)["events"][1]["closest"] == pytest.approx([np.sqrt(7), np.sqrt(7)], abs=1e-4)


def test_switching_out_of_coordination_takes_either_arm():
    pol, pred, gen = hierarchical([0, 0, 0, 0], n=1)
    pol.act(obs(np.zeros((1, 14)), 0))
    q = np.zeros((1, 14))
    q[0, 7:] = 1.0  # the right arm alone reaches keypose 1
    pol.act(obs(q, 1))
    assert pred.calls == [1, 1]


@pytest.mark.parametrize("threshold, modes, switches", [(0.0, [0, 0, 0, 0], False), (1.0, [1, 1, 1, 1], True),
                                                        (0.5, [0, 0, 0, 0], True), (0.5, [1, 1, 1, 1], False)])
def test_mode_threshold_0_puts_every_keypose_in_coordination_and_1_none(threshold, modes, switches):
    # the scripted predictor says P(m = 1) = 0 or 1 exactly: only the ends of [0, 1] override it
    pol, pred, gen = hierarchical(modes, n=1, mode_threshold=threshold)
    pol.act(obs(np.zeros((1, 14)), 0))
    q = np.zeros((1, 14))
    q[0, 7:] = 1.0  # the right arm alone reaches keypose 1: a switch only outside coordination mode
    pol.act(obs(q, 1))
    assert pred.calls == ([1, 1] if switches else [1])
    assert pol.episode_info(0)["coordination_keyposes"] == (0 if switches else 1)
    with pytest.raises(ValueError, match=r"mode_threshold must lie in \[0, 1\]"):
        EvaluateSection(mode_threshold=1.5)


def test_batch_keeps_separate_state_and_only_switched_rows_are_predicted():
    targets = _targets()
    pol, pred, gen = hierarchical([0, 0, 0, 0], n=3)
    pol.act(obs(np.zeros((3, 14)), 0))
    assert pred.calls == [3] and gen.calls == [3]
    q = np.zeros((3, 14))
    q[1] = 1.0  # env 1 reaches keypose 1; envs 0 and 2 do not
    a = pol.act(obs(q, 1))
    assert pred.calls == [3, 1] and gen.calls == [3, 1]  # one row predicted and regenerated
    assert np.allclose(pol.k_cur[1], targets[0]) and np.allclose(pol.k_cur[[0, 2]], 0.0)
    assert a[1, 0] == pytest.approx(102.0) and a[0, 0] == pytest.approx(200 + 1.0) and a[2, 0] == pytest.approx(201.0)
    # an inactive env (its episode ended) is never predicted for, even when "at" its keypose
    q[2] = 1.0
    pol.act(obs(q, 2, active=[True, True, False]))
    assert pred.calls == [3, 1] and np.allclose(pol.k_cur[2], 0.0)


def test_chunks_execute_n_action_steps_then_regenerate():
    pol, pred, gen = hierarchical([0, 0, 0, 0], n=1, n_action_steps=4)
    far = np.full((1, 14), -5.0)
    acts = [pol.act(obs(far if t else np.zeros((1, 14)), t))[0, 0] for t in range(9)]
    assert gen.calls == [1, 1, 1]  # steps 0, 4 and 8
    assert acts[:5] == pytest.approx([101, 201, 301, 401, 101])


def test_the_generator_is_told_the_steps_since_the_last_switch():
    pol, pred, gen = hierarchical([0, 0, 0, 0], n=2, n_action_steps=4)
    far, q = np.full((2, 14), -5.0), np.full((2, 14), -5.0)
    q[1] = 1.0  # env 1 reaches keypose 1 at step 6
    for t in range(11):
        pol.act(obs(np.zeros((2, 14)) if t == 0 else (q if t >= 6 else far), t))
    assert gen.stage_times == [[0, 0], [4, 4], [0], [8], [4]]  # t = 0, 4, 6 (env 1 switches), 8 (env 0), 10 (env 1)
    flat = ChunkPolicy(ScriptedGenerator(use_keypose=False), n_action_steps=4)
    flat.reset(1)
    for t in range(5):
        flat.act(obs(np.zeros((1, 14)), t))
    assert flat.generator.stage_times == [[0], [4]]  # a flat policy's one sub-stage is the episode


def test_reset_starts_new_episodes_from_their_start_pose():
    targets = _targets()
    pol, pred, gen = hierarchical([0, 0, 0, 0], n=2)
    pol.act(obs(np.zeros((2, 14)), 0))
    pol.act(obs(np.ones((2, 14)), 1))  # both reach keypose 1
    assert np.allclose(pol.k_cur, targets[0])
    pol.reset(2)
    start = np.zeros((2, 14))
    pol.act(obs(start, 0))
    assert np.allclose(pol.k_cur, 0.0) and np.allclose(pred.k_cur_seen[-1], 0.0)
    assert all(pol.episode_info(i)["keyposes_predicted"] == 1 for i in range(2))
    calls, per_env = pol.inference_log()
    assert len(calls) == 2 and per_env.shape == (2,) and (per_env > 0).all()  # one predict + one generate


def test_flat_chunk_policy_and_its_errors():
    gen = ScriptedGenerator(use_keypose=False)
    pol = ChunkPolicy(gen, n_action_steps=8)
    pol.reset(2)
    acts = [pol.act(obs(np.zeros((2, 14)), t)) for t in range(9)]
    assert gen.calls == [2, 2] and acts[7][0, 0] == pytest.approx(800.0) and acts[8][0, 0] == pytest.approx(100.0)
    with pytest.raises(ValueError, match="n_action_steps"):
        ChunkPolicy(gen, n_action_steps=17)
    with pytest.raises(ValueError, match="keypose-conditioned"):
        HierarchicalPolicy(ScriptedPredictor(_targets(), [0] * 4), gen)


def test_temporal_ensemble_weights_older_predictions_more():
    gen = ScriptedGenerator(use_keypose=False)
    pol = TemporalEnsemblePolicy(gen, m=0.5)
    pol.reset(1)
    out = [pol.act(obs(np.full((1, 14), float(t)), t))[0, 0] for t in range(3)]
    # step t: chunk issued at t0 predicts (t - t0 + 1) * 100 + (state at t0 = t0)
    assert out[0] == pytest.approx(100.0)
    w = np.exp(-0.5 * np.arange(3))
    preds = np.array([300.0 + 0, 200.0 + 1, 100.0 + 2])  # oldest first
    assert out[2] == pytest.approx((w * preds).sum() / w.sum())
    assert gen.calls == [1, 1, 1]


def test_hierarchical_temporal_ensemble_averages_the_chunks_since_the_last_switch():
    pol, pred, gen = hierarchical([0, 0, 0, 0], n=1, execution="temporal_ensemble", ensemble_m=0.5)
    far = np.full((1, 14), -5.0)
    a0 = pol.act(obs(np.zeros((1, 14)), 0))[0, 0]
    a1 = pol.act(obs(far, 1))[0, 0]
    assert a0 == pytest.approx(100 + 1.0)  # one chunk so far, conditioned on keypose 1
    w = np.exp(-0.5 * np.arange(2))
    assert a1 == pytest.approx((w * np.array([200 + 1.0, 100 + 1.0])).sum() / w.sum())  # oldest first
    assert gen.calls == [1, 1]  # a chunk at every step
    q = np.zeros((1, 14))
    q[0, 7:] = 1.0  # the right arm reaches keypose 1: switch
    a2 = pol.act(obs(q, 2))[0, 0]
    assert a2 == pytest.approx(100 + 2.0)  # the chunks towards keypose 1 are not averaged in
    assert pred.calls == [1, 1] and gen.calls == [1, 1, 1]
    with pytest.raises(ValueError, match="execution must be one of"):
        hierarchical([0, 0, 0, 0], n=1, execution="ensemble")


class NoiseGenerator(ScriptedGenerator):
    """Chunks of pure noise from the policy's generator: what a rollout draws is visible."""

    def predict_chunk(self, batch, generator=None):
        return torch.randn((batch["state"].shape[0], self.horizon, 14), generator=generator)


def _first_chunks(pol, seeds) -> np.ndarray:
    pol.reset(len(seeds))
    o = obs(np.zeros((len(seeds), 14)), 0)
    o["seed"] = np.asarray(seeds)
    return pol.act(o)


def test_a_rollouts_noise_depends_on_its_seed_not_on_which_episodes_ran_before():
    """Worker processes take the seeds in whatever order they come: the noise must not depend on it."""
    a, b = ChunkPolicy(NoiseGenerator(use_keypose=False), seed=3), ChunkPolicy(NoiseGenerator(use_keypose=False), seed=3)
    first_a, then_a = _first_chunks(a, [1_000_000_005]), _first_chunks(a, [1_000_000_007])
    first_b, then_b = _first_chunks(b, [1_000_000_007]), _first_chunks(b, [1_000_000_005])
    assert np.array_equal(first_a, then_b) and np.array_equal(then_a, first_b)
    assert not np.allclose(first_a, then_a)
    other = _first_chunks(ChunkPolicy(NoiseGenerator(use_keypose=False), seed=4), [1_000_000_005])
    assert not np.allclose(other, first_a)  # the policy's own seed still counts
    # the hierarchical controller too, and TemporalEnsemblePolicy
    hier = [HierarchicalPolicy(ScriptedPredictor(_targets(), [0] * 4), NoiseGenerator(), n_action_steps=8, eps=0.06) for _ in range(2)]
    _first_chunks(hier[0], [11])
    assert np.array_equal(_first_chunks(hier[0], [12]), _first_chunks(hier[1], [12]))
    te = [TemporalEnsemblePolicy(NoiseGenerator(use_keypose=False)) for _ in range(2)]
    _first_chunks(te[0], [21])
    assert np.array_equal(_first_chunks(te[0], [22]), _first_chunks(te[1], [22]))
    # without episode seeds (a robot, the server: seed -1) the batches draw seed, seed + 1, ...
    c = ChunkPolicy(NoiseGenerator(use_keypose=False), seed=3)
    assert not np.allclose(_first_chunks(c, [-1]), _first_chunks(c, [-1]))


def test_chunk_smoothing_fits_lines_over_the_arm_joints_and_leaves_the_grippers():
    s = smoothing_matrix(16, 5)
    assert np.allclose(s.sum(axis=1), 1.0) and np.allclose(s[8, 6:11], 0.2) and np.allclose(np.delete(s[8], range(6, 11)), 0)
    ramp = 0.3 * np.arange(16) - 1.0
    assert np.allclose(s @ ramp, ramp)  # a line stays the line, ends included
    assert np.array_equal(smoothing_matrix(16, 1), np.eye(16))
    for bad in (0, 4, -3, 2.5):
        with pytest.raises(ValueError, match="odd number of steps"):
            smoothing_matrix(16, bad)
    for make in (lambda w, n: ChunkPolicy(NoiseGenerator(use_keypose=False), n_action_steps=n, seed=3, chunk_smoothing=w),
                 lambda w, n: HierarchicalPolicy(ScriptedPredictor(_targets(), [0] * 4), NoiseGenerator(), n_action_steps=n,
                                                 eps=0.06, seed=3, chunk_smoothing=w)):
        plain, smooth = make(1, 16), make(5, 8)  # the same first draw; all 16 steps of it, and 8 smoothed ones
        for pol in (plain, smooth):
            pol.reset(1)
        raw = np.stack([plain.act(obs(np.zeros((1, 14)), t))[0] for t in range(16)])
        out = np.stack([smooth.act(obs(np.zeros((1, 14)), t))[0] for t in range(8)])
        grip, arm = [6, 13], [i for i in range(14) if i not in (6, 13)]
        assert np.array_equal(out[:, grip], raw[:8, grip])  # the grippers as generated
        assert np.allclose(out[:, arm], (s @ raw[:, arm])[:8], atol=1e-6)  # smoothed over the whole chunk, then executed
        assert np.abs(np.diff(out[:, arm], axis=0)).mean() < 0.7 * np.abs(np.diff(raw[:8, arm], axis=0)).mean()
    with pytest.raises(ValueError, match="odd number of steps"):
        ChunkPolicy(ScriptedGenerator(use_keypose=False), chunk_smoothing=4)


class ShiftedGenerator(ScriptedGenerator):
    """A scripted generator whose chunks are shifted by ``shift``: which member gave what is visible."""

    def __init__(self, shift: float, horizon: int = 16) -> None:
        super().__init__()
        self.shift, self.horizon = shift, horizon

    def predict_chunk(self, batch, generator=None):
        return super().predict_chunk(batch, generator) + self.shift


def test_an_ensemble_of_generators_executes_the_mean_of_their_chunks():
    members = [ShiftedGenerator(0.0), ShiftedGenerator(3.0), ShiftedGenerator(-9.0)]
    ens = GeneratorEnsemble(members)
    assert ens.use_keypose and ens.horizon == 16
    pol = HierarchicalPolicy(ScriptedPredictor(_targets(), [0] * 4), ens, n_action_steps=8, eps=0.06)
    pol.reset(2)
    far = np.full((2, 14), -5.0)
    acts = [pol.act(obs(far, t))[:, 0] for t in range(9)]
    assert acts[0] == pytest.approx([100 + 1.0 - 2.0] * 2)  # (0 + 3 - 9) / 3 = -2 on keypose 1's chunk
    assert acts[7] == pytest.approx([800 + 1.0 - 2.0] * 2) and acts[8] == pytest.approx([100 + 1.0 - 2.0] * 2)
    assert [m.calls for m in members] == [[2, 2]] * 3  # every member drew each chunk, for both envs at once
    # what sampling settings change reaches every member's head; members must read the same inputs
    with pytest.raises(ValueError, match="at least 2"):
        GeneratorEnsemble(members[:1])
    with pytest.raises(ValueError, match="member 1 cannot join .* their horizon differ .8 against 16"):
        GeneratorEnsemble([ShiftedGenerator(0.0), ShiftedGenerator(0.0, horizon=8)])
    flat = ShiftedGenerator(0.0)
    flat.use_keypose = False
    with pytest.raises(ValueError, match="keypose conditioning differ"):
        GeneratorEnsemble([ShiftedGenerator(0.0), flat])


def test_an_ensemble_draws_each_members_noise_and_changes_every_members_sampling():
    import bikc.builtins  # noqa: F401
    from bikc.models.common import build_head

    class Member(torch.nn.Module):
        horizon, use_keypose = 4, True

        def __init__(self, seed: int) -> None:
            super().__init__()
            torch.manual_seed(seed)
            self.hparams, self.section = HP, SECTION
            self.head = build_head({"name": "consistency"}, {"name": "mlp", "hidden_dims": [16]}, (4, 14), 3, 0, total_steps=10)

        def predict_chunk(self, batch, generator=None):
            return self.head.sample(torch.zeros(batch["state"].shape[0], 3), generator=generator)

    a, b = Member(0).eval(), Member(1).eval()
    ens = GeneratorEnsemble([a, b])
    batch = {"state": torch.zeros(5, 2, 14)}
    got = ens.predict_chunk(batch, generator=torch.Generator().manual_seed(7))
    g = torch.Generator().manual_seed(7)  # the members draw in turn from the one generator
    want = (a.predict_chunk(batch, generator=g) + b.predict_chunk(batch, generator=g)) / 2
    torch.testing.assert_close(got, want)
    assert ens.head.nfe == 2
    ens.head.configure_sampling(sample_temperature=0.0)
    assert a.head.cfg.sample_temperature == 0.0 and b.head.cfg.sample_temperature == 0.0
    b.head = build_head({"name": "ddpm"}, {"name": "mlp", "hidden_dims": [16]}, (4, 14), 3, 0, total_steps=10)
    with pytest.raises(KeyError, match="member 1: .*no setting 'sample_average'"):
        ens.head.configure_sampling(sample_average=2)  # a consistency-only setting: no member changes
    assert a.head.cfg.sample_average == 1
