from __future__ import annotations

import numpy as np
import pytest

import bikc.builtins  # noqa: F401
from bikc.keyposes.coordination import ContactSequence, close_gaps, identify_coordination, principle_handover
from bikc.keyposes.merging import CoordinationMerge, UnionMerge, enforce_bimanual_gap
from bikc.keyposes.rules import EpisodeSignals, GripperEvent, GripperEventConfig, min_gap_filter, onsets
from bikc.registry import KEYPOSE_RULES, MERGE_STRATEGIES, MODE_IDENTIFIERS

ENT = ["left_gripper", "right_gripper", "table", "cube"]


def sequence(T: int, events: list[tuple[int, tuple[str, str], str]], initial, entities=ENT) -> ContactSequence:
    """A contact-graph sequence from single-edge Add/Remove events (as a VLM reports them)."""
    pairs = [(a, b) for i, a in enumerate(entities) for b in entities[i + 1 :]]
    idx = {frozenset(p): k for k, p in enumerate(pairs)}
    g = np.zeros((T, len(pairs)), dtype=np.uint8)
    state = np.zeros(len(pairs), dtype=np.uint8)
    for e in initial:
        state[idx[frozenset(e)]] = 1
    t = 0
    for step, edge, op in sorted(events):
        g[t:step] = state
        t = step
        state[idx[frozenset(edge)]] = int(op == "add")
    g[t:] = state
    return ContactSequence(graph=g, pairs=pairs)


def test_registries_hold_the_parts():
    assert {"gripper_event", "ee_stall", "gripper_distance", "gripper_height"} <= set(KEYPOSE_RULES.names())
    assert {"sim_contact", "vlm", "gripper"} <= set(MODE_IDENTIFIERS.names())
    assert {"coordination", "union"} <= set(MERGE_STRATEGIES.names())


def test_handover_overlapping_single_edge_changes():
    # right grasps, lifts; left adds contact at 60, right removes at 70: principles 1 and 2 fire
    seq = sequence(100, [(10, ("right_gripper", "cube"), "add"), (20, ("table", "cube"), "remove"),
                         (60, ("left_gripper", "cube"), "add"), (70, ("right_gripper", "cube"), "remove")],
                   initial=[("table", "cube")])
    res = identify_coordination(seq, fill_gap=0)
    kinds = {(iv.principle, iv.start, iv.end) for iv in res.intervals}
    assert (1, 60, 69) in kinds and (2, 59, 70) in kinds
    assert res.mask[59:71].all() and not res.mask[:59].any() and not res.mask[71:].any()


def test_handover_with_release_before_regrasp_is_still_found():
    # Remove right at 50, Add left at 53: no step has both arms on the cube, and no two consecutive
    # graphs show "loses R, gains L" at once -- the reference code's rule never fires on this.
    seq = sequence(100, [(10, ("right_gripper", "cube"), "add"), (20, ("table", "cube"), "remove"),
                         (50, ("right_gripper", "cube"), "remove"), (53, ("left_gripper", "cube"), "add")],
                   initial=[("table", "cube")])
    res = identify_coordination(seq, principles=(1,), fill_gap=0)
    assert not res.mask.any()  # principle 1 alone sees nothing
    (iv,) = principle_handover(seq)
    assert (iv.start, iv.end) == (49, 53) and "right_gripper to left_gripper" in iv.detail


def test_put_down_and_picked_up_by_the_other_arm_is_no_handover():
    seq = sequence(100, [(10, ("right_gripper", "cube"), "add"), (20, ("table", "cube"), "remove"),
                         (40, ("table", "cube"), "add"), (45, ("right_gripper", "cube"), "remove"),
                         (60, ("left_gripper", "cube"), "add"), (65, ("table", "cube"), "remove")],
                   initial=[("table", "cube")])
    assert principle_handover(seq) == []


def test_assembly_principle_three():
    ent = ["left_gripper", "right_gripper", "table", "peg", "socket"]
    seq = sequence(120, [(10, ("left_gripper", "socket"), "add"), (12, ("right_gripper", "peg"), "add"),
                         (20, ("table", "socket"), "remove"), (22, ("table", "peg"), "remove"),
                         (60, ("peg", "socket"), "add"), (70, ("peg", "socket"), "remove"),  # slides inside
                         (100, ("right_gripper", "peg"), "remove")],
                   initial=[("table", "peg"), ("table", "socket")], entities=ent)
    res = identify_coordination(seq, fill_gap=0)
    assert [(iv.principle, iv.start, iv.end) for iv in res.intervals] == [(3, 60, 99)]
    assert res.mask[60:100].all() and not res.mask[:60].any() and not res.mask[100:].any()
    # Objects touching while only one is held: not coordination.
    lone = sequence(120, [(10, ("left_gripper", "socket"), "add"), (60, ("peg", "socket"), "add")],
                    initial=[("table", "peg")], entities=ent)
    assert not identify_coordination(lone).mask.any()


def test_close_gaps():
    m = np.array([1, 1, 0, 0, 1, 0, 0, 0, 0, 1], dtype=bool)
    np.testing.assert_array_equal(close_gaps(m, 2), [1, 1, 1, 1, 1, 0, 0, 0, 0, 1])


def fig2b():
    """The paper's Fig. 2(b): left keyposes at t1 and t3, right at t1 and t2; t3 lies in a
    coordination interval, t2 does not."""
    T, t1, t2, t3 = 100, 30, 50, 70
    qpos = np.arange(T * 14, dtype=np.float64).reshape(T, 14)  # joint values that name their step
    coord = np.zeros(T, dtype=bool)
    coord[60:81] = True
    return T, (t1, t2, t3), qpos, coord, {"left": [0, t1, t3, T - 1], "right": [0, t1, t2, T - 1]}


def test_coordination_merge_on_fig2b():
    T, (t1, t2, t3), q, coord, arms = fig2b()
    out = CoordinationMerge()(arms, coord, q)
    assert out.steps == [0, t1, t2, t3, T - 1]
    assert out.arm_steps["right"] == [0, t1, t2, t3, T - 1]  # q_R(t3) became a keypose (coordination)
    assert out.arm_steps["left"] == [0, t1, t3, T - 1]  # no left keypose forced at t2
    j2 = out.steps.index(t2)
    np.testing.assert_array_equal(out.keyposes[j2, 7:], q[t2, 7:])  # right at its own keypose
    np.testing.assert_array_equal(out.keyposes[j2, :7], q[t3, :7])  # left heads for its next one
    np.testing.assert_array_equal(out.keyposes[out.steps.index(t3)], q[t3])
    assert out.modes == [0, 0, 0, 1, 0]


def test_union_merge_on_fig2b():
    T, (t1, t2, t3), q, coord, arms = fig2b()
    out = UnionMerge()(arms, coord, q)
    assert out.steps == [0, t1, t2, t3, T - 1]
    np.testing.assert_array_equal(out.keyposes, q[out.steps])  # both arms' state at every step
    assert out.modes == [1] * 5


def test_bimanual_gap_merges_close_keyposes_into_the_later_one():
    T = 400
    q = np.arange(T, dtype=np.float64)[:, None] * np.ones((1, 14))  # q_t = t in every joint
    steps = [0, 155, 157, 167, 248, 296, 298, 370, 399]
    arms = {"left": [0, 155, 296, 298, 399], "right": [0, 157, 167, 248, 296, 298, 370, 399]}
    coord = np.zeros(T, bool)
    coord[290:320] = True
    merged = CoordinationMerge()(arms, coord, q)
    assert merged.steps == steps
    out = enforce_bimanual_gap(merged, q, 70)
    assert out.steps == [0, 167, 298, 399] and out.modes == [0, 0, 1, 0]
    # the left arm's stall at 155 merged into the right arm's grasp at 167: in that sub-stage the left
    # heads for the handover (its next keypose), so only the right arm's grasp completes it
    assert out.arm_steps == {"left": [0, 298, 399], "right": [0, 167, 298, 399]}
    np.testing.assert_array_equal(out.keyposes[1, :7], q[298, :7])
    np.testing.assert_array_equal(out.keyposes[1, 7:], q[167, 7:])
    np.testing.assert_array_equal(out.keyposes[2:], q[[298, 399]])
    # clusters are anchored at their first step: no chain of events each < gap apart swallows the grasp
    assert enforce_bimanual_gap(merged, q, 50).steps == [0, 167, 296, 298, 399]
    assert enforce_bimanual_gap(merged, q, 1) is merged
    # an arm whose only keypose in a cluster moved keeps heading for its next one elsewhere
    arms = {"left": [0, 100, 399], "right": [0, 150, 399]}
    out = enforce_bimanual_gap(CoordinationMerge()(arms, np.zeros(T, bool), q), q, 30)
    assert out.steps == [0, 100, 150, 399]
    out = enforce_bimanual_gap(CoordinationMerge()(arms, np.zeros(T, bool), q), q, 60)
    assert out.steps == [0, 150, 399] and out.arm_steps["left"] == [0, 399]
    np.testing.assert_array_equal(out.keyposes[1], np.r_[q[399, :7], q[150, 7:]])


def test_bimanual_gap_share_gives_a_merged_arm_its_own_state_at_the_survivor():
    """keyposes.bimanual_merge: share: the arm whose event came first shares the later survivor, so its
    part is its own state there, not its next keypose far ahead (what "next" gives)."""
    T = 400
    q = np.arange(T, dtype=np.float64)[:, None] * np.ones((1, 14))
    arms = {"left": [0, 163, 244, 336, 399], "right": [0, 154, 167, 245, 344, 399]}  # an Insertion demo's events
    merged = CoordinationMerge()(arms, np.zeros(T, bool), q)
    nxt = enforce_bimanual_gap(merged, q, 70)
    shared = enforce_bimanual_gap(merged, q, 70, share=True)
    assert nxt.steps == shared.steps == [0, 167, 245, 399]
    assert nxt.arm_steps["left"] == [0, 399]  # the left arm's grasp and lift merged away: it heads for the end
    np.testing.assert_array_equal(nxt.keyposes[1, :7], q[399, :7])
    assert shared.arm_steps == {"left": [0, 167, 245, 399], "right": [0, 167, 245, 399]}
    np.testing.assert_array_equal(shared.keyposes, q[[0, 167, 245, 399]])  # both arms' state at each survivor


def test_bimanual_merge_setting_is_checked_and_names_its_own_sidecar():
    from bikc.keyposes.label import stored_settings
    from bikc.keyposes.settings import KeyposeSection

    assert KeyposeSection().sidecar_name() == "sim_contact-coordination"
    assert "bimanual_merge" not in stored_settings(KeyposeSection())  # older sidecars stay valid
    share = KeyposeSection(bimanual_merge="share")
    assert share.sidecar_name() == "sim_contact-coordination-share" and stored_settings(share)["bimanual_merge"] == "share"
    with pytest.raises(ValueError, match="bimanual_merge"):
        KeyposeSection(bimanual_merge="later")


def test_bimanual_merge_task_resolves_to_each_tasks_choice_and_is_refused_unresolved():
    from pathlib import Path

    from bikc.config import load_config
    from bikc.errors import ConfigError
    from bikc.keyposes.label import Labeller, load_preset
    from bikc.keyposes.settings import KeyposeSection

    repo = Path(__file__).resolve().parents[1]
    state = repo / "configs/state/bikc_plus.yaml"
    assert load_config(state).keyposes.bimanual_merge == "next"  # Transfer Cube
    assert load_config(state, ["task=insertion"]).keyposes.bimanual_merge == "share"
    assert load_config(state, ["task=insertion", "keyposes.bimanual_merge=next"]).keyposes.bimanual_merge == "next"
    assert load_preset(None, "insertion", [], repo).bimanual_merge == "share"  # the label CLI's presets too
    assert load_preset(None, "transfer_cube", [], repo).sidecar_name() == "sim_contact-coordination"
    with pytest.raises(ConfigError, match="bimanual_merge is 'task' but no task"):
        Labeller(KeyposeSection(bimanual_merge="task"))


def test_stage1_helpers():
    assert onsets(np.array([1, 0, 1, 1, 0, 1])) == [2, 5]
    assert min_gap_filter([3, 5, 20, 22, 95], 100, 10) == [0, 20, 99]
    actions = np.ones((60, 14))
    actions[20:30, 6] = np.linspace(1, 0, 10)  # left closes over 20..29, then stays closed
    actions[30:, 6] = 0.0
    actions[45:50, 13] = np.linspace(1, 0.2, 5)  # right closes ...
    actions[50:60, 13] = np.linspace(0.2, 1, 10)  # ... and opens right away
    sig = EpisodeSignals(actions, actions)
    got = GripperEvent(GripperEventConfig(smooth_window=1, rate_threshold=0.01))(sig)
    assert got["left"] == [30]  # stops closing
    assert 50 in got["right"]  # begins to open
    got = GripperEvent(GripperEventConfig(smooth_window=1, rate_threshold=0.01, closing="start"))(sig)
    assert got["left"] == [20]  # the last step before it closes: fingers still open
    assert got["right"] == [45, 51]  # begins to close; begins to open (stopping closing at 50 is not an event now)


def test_assembly_tolerates_a_grip_flicker_at_first_contact():
    ent = ["left_gripper", "right_gripper", "table", "peg", "socket"]
    seq = sequence(120, [(10, ("left_gripper", "socket"), "add"), (12, ("right_gripper", "peg"), "add"),
                         (60, ("peg", "socket"), "add"), (60, ("right_gripper", "peg"), "remove"),
                         (61, ("right_gripper", "peg"), "add")],
                   initial=[], entities=ent)
    assert identify_coordination(seq, fill_gap=0).mask[60] == 0  # the flicker step itself is missed ...
    res = identify_coordination(seq, fill_gap=2)
    assert res.mask[60:].all() and not res.mask[:60].any()  # ... unless short grip gaps are closed
