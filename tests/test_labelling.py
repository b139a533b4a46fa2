from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import bikc.builtins  # noqa: F401
from bikc.config import load_config, read_yaml
from bikc.data.record import RecordSpec, record_dataset
from bikc.data.shards import DataError
from bikc.data.sidecar import read_sidecar
from bikc.keyposes.label import label_dataset, resolve_task_choice, validate_section
from bikc.keyposes.score import score_identifier
from bikc.registry import to_container

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory, copy_recorded):
    """The session's transfer_cube recording (3 episodes, a private copy: labelling writes into it) and
    one insertion episode."""
    tc, ins = copy_recorded("demos"), tmp_path_factory.mktemp("demos") / "ins"
    record_dataset(RecordSpec(task={"name": "insertion", "cameras": []}, episodes=1), ins)
    return tc, ins


def preset(task: str, **over):
    node = to_container(read_yaml(REPO / "configs" / "keyposes" / f"{task}.yaml"))
    node.update(over)
    return validate_section(resolve_task_choice(node, task))


def test_sim_contact_transfer_keyposes(recorded):
    tc, _ = recorded
    path, summary = label_dataset(tc, preset("transfer_cube"))
    assert path.name == "sim_contact-coordination.json" and summary["episodes"] == 3
    for key, lab in read_sidecar(tc, "sim_contact-coordination")["episodes"].items():
        steps, modes, spans = lab["steps"], lab["modes"], lab["coordination"]["spans"]
        assert steps[0] == 0 and steps[-1] == lab["length"] - 1
        inside = [t for t, m in zip(steps, modes, strict=True) if any(s <= t <= e for s, e in spans)]
        assert inside and all(m == 1 for t, m in zip(steps, modes, strict=True) if t in inside), key
        (span,) = spans  # one coordination interval: the handover
        principles = {iv["principle"] for iv in lab["coordination"]["intervals"]}
        assert 2 in principles  # found as a handover, across the single-edge changes
        # the preset's bimanual minimum gap leaves the paper's structure: start, the right arm's grasp
        # (non-coordination), the handover (coordination), the retreat at the end
        assert len(steps) == 4 and modes == [0, 0, 1, 0], (steps, modes)
        grasp = [t for t in lab["arm_steps_raw"]["right"] if 100 < t < span[0]]
        assert grasp and steps[1] == max(t for t in grasp if t - grasp[0] < 70)
        assert span[0] <= steps[2] <= span[1]
        keyposes = np.asarray(lab["keyposes"])
        assert keyposes.shape == (len(steps), 14) and len(lab["modes"]) == len(steps)
        gripper = np.asarray(lab["keyposes"])[1, 13]
        assert gripper < 0.7  # the grasp keypose holds the right gripper closed on the cube


def test_without_a_bimanual_gap_the_two_arms_events_make_micro_substages(recorded):
    tc, _ = recorded
    _, summary = label_dataset(tc, preset("transfer_cube", bimanual_min_gap=1, name="nogap"))
    labs = read_sidecar(tc, "nogap")["episodes"].values()
    assert min(len(lab["steps"]) for lab in labs) > 4
    assert any(min(np.diff(lab["steps"])) < 10 for lab in labs)  # e.g. the left's stall and the right's grasp


def test_sim_contact_insertion_contact_phase_is_coordination(recorded):
    _, ins = recorded
    path, _ = label_dataset(ins, preset("insertion"))
    assert path.name == "sim_contact-coordination-share.json"  # the task's choice of bimanual_merge
    (lab,) = read_sidecar(ins, "sim_contact-coordination-share")["episodes"].values()
    peg_socket = [c for c in lab["contacts"] if sorted(c["edge"]) == ["peg", "socket"]]
    assert peg_socket
    first_contact = peg_socket[0]["runs"][0][0]
    assert any(s <= first_contact <= e for s, e in lab["coordination"]["spans"])
    assert 3 in {iv["principle"] for iv in lab["coordination"]["intervals"]}
    assert 1 in lab["modes"] and 0 in lab["modes"]


def test_insertion_grasp_keypose_is_where_the_grippers_begin_to_close(recorded):
    """Insertion's preset puts the grasp keypose at the last step before the grippers close (both open, the
    arms at their grasp poses); the paper's rule (where they stop closing) puts it where the fingers have
    stopped on peg and socket, at an opening the keypose predictor cannot know."""
    _, ins = recorded
    label_dataset(ins, preset("insertion", name="ins_start"))
    (lab,) = read_sidecar(ins, "ins_start")["episodes"].values()
    kp = np.asarray(lab["keyposes"])
    assert len(lab["steps"]) == 4, lab["steps"]
    assert kp[1, 6] > 0.9 and kp[1, 13] > 0.9, kp[1]  # both grippers still open
    assert kp[2, 6] < 0.8 and kp[2, 13] < 0.5, kp[2]  # closed on socket and peg at the next keypose
    rules = [{"name": "gripper_event", "source": "action", "smooth_window": 5, "rate_threshold": 0.01},
             {"name": "ee_stall", "source": "action", "smooth_window": 5, "speed_threshold": 0.02, "min_moving_steps": 20}]
    label_dataset(ins, preset("insertion", name="ins_stop", rules=rules, min_gap=10))
    (stop,) = read_sidecar(ins, "ins_stop")["episodes"].values()
    assert len(stop["steps"]) == 4 and stop["steps"][1] >= lab["steps"][1] + 15, (stop["steps"], lab["steps"])
    assert np.asarray(stop["keyposes"])[1, 13] < 0.9  # the right fingers part-way closed on the peg
    # "task" in a section resolves against the task: Insertion's choices, the defaults for Transfer Cube
    node = {"rules": [{**rules[0], "closing": "task"}, rules[1]], "min_gap": "task"}
    ins_node, tc_node = resolve_task_choice(node, "insertion"), resolve_task_choice(node, "transfer_cube")
    assert ins_node["rules"][0]["closing"] == "start" and ins_node["min_gap"] == 40
    assert tc_node["rules"] == rules and tc_node["min_gap"] == 10  # as the rules read before the setting existed
    with pytest.raises(Exception, match=r"rules\[0\].closing is 'task' but no task was given"):
        validate_section(node).sidecar_name()


def test_union_merge_and_gripper_identifier(recorded):
    tc, _ = recorded
    path, _ = label_dataset(tc, preset("transfer_cube", identifier={"name": "gripper"}, merge={"name": "union"}))
    assert path.name == "gripper-union.json"
    lab = next(iter(read_sidecar(tc, "gripper-union")["episodes"].values()))
    assert set(lab["modes"]) == {1}
    result = score_identifier(tc, preset("transfer_cube", identifier={"name": "gripper"}))
    assert result["episodes"] == 3 and result["overall"]["agreement"] > 0.9


def test_sim_contact_refuses_data_without_contacts(recorded, tmp_path):
    from bikc.data.aloha_hdf5 import export_aloha, import_aloha

    tc, _ = recorded
    export_aloha(tc, tmp_path / "h5")
    import_aloha(tmp_path / "h5", tmp_path / "imported")
    with pytest.raises(DataError, match="no recorded contact graphs.*use the 'vlm' or 'gripper'"):
        label_dataset(tmp_path / "imported", preset("transfer_cube"))
    _, summary = label_dataset(tmp_path / "imported", preset("transfer_cube", identifier={"name": "gripper"}))
    assert summary["episodes"] == 3


def test_label_and_plot_tools(recorded, tmp_path):
    tc, _ = recorded
    out = subprocess.run([sys.executable, str(REPO / "tools/label_keyposes.py"), "--data", str(tc), "--merge", "union"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "keyposes per episode: min" in out.stdout and "steps in coordination" in out.stdout
    out = subprocess.run([sys.executable, str(REPO / "tools/plot_keyposes.py"), "--data", str(tc), "--labels",
                          "sim_contact-union", "--episodes", "1", "--out", str(tmp_path / "plots")],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    (png,) = (tmp_path / "plots").glob("*.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    out = subprocess.run([sys.executable, str(REPO / "tools/score_identifier.py"), "--data", str(tc), "--identifier", "gripper"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout.strip().splitlines()[-1])["overall"]["agreement"] > 0.9


def test_keyposes_section_validates_its_components():
    with pytest.raises(Exception, match=r"keyposes.rules\[1\].name: unknown keypose rule 'ee_stal'; did you mean 'ee_stall'"):
        load_config(REPO / "configs/bikc_plus.yaml", ["keyposes.rules=[{name: gripper_event}, {name: ee_stal}]"])
    with pytest.raises(Exception, match="unknown mode identifier 'vlmm'"):
        load_config(REPO / "configs/bikc_plus.yaml", ["keyposes.identifier={name: vlmm}"])
    cfg = load_config(REPO / "configs/bikc_plus.yaml", ["keyposes=@configs/keyposes/insertion.yaml"])
    assert list(cfg.keyposes.objects) == ["peg", "socket"] and cfg.keyposes.rules[1].min_moving_steps == 20


def test_training_refuses_labels_another_config_wrote(recorded):
    """Runs share a dataset folder: labels rewritten by a config with other rules must not be trained on
    silently by a run whose own label stage wrote the earlier ones."""
    from bikc.pipeline import check_labels_current, stage_label

    tc, _ = recorded
    cfg = load_config(REPO / "configs" / "state" / "bikc_plus.yaml")
    other = load_config(REPO / "configs" / "state" / "bikc_plus.yaml", ["keyposes.rules.0.source=qpos"])

    class Ctx:  # what stage_label reads of a run
        def __init__(self, cfg, run_dir):
            self.cfg, self.dataset, self.force, self.run_dir = cfg, tc, set(), run_dir

    run = tc.parent / "run_a"
    run.mkdir(exist_ok=True)
    stage_label(Ctx(cfg, run))
    check_labels_current(cfg, tc)  # its own labels: fine
    stage_label(Ctx(other, run))  # another config labels the same folder
    check_labels_current(other, tc)
    with pytest.raises(DataError, match=r"other settings.*keyposes\.rules differ.*label stage again"):
        check_labels_current(cfg, tc)
    stage_label(Ctx(cfg, run))  # relabelling restores it
    check_labels_current(cfg, tc)


def test_keyposes_can_be_read_off_the_commanded_actions(recorded):
    """keyposes.values: action takes each keypose's joint values from the action trajectory (a grasping
    gripper's closed command, not where its fingers stopped); the default stays the observed state."""
    from bikc.data.shards import read_episodes

    tc, _ = recorded
    label_dataset(tc, preset("transfer_cube"))
    path, _ = label_dataset(tc, preset("transfer_cube", values="action"))
    assert path.name == "sim_contact-coordination-action.json"
    actions = {ep.key: ep.arrays["action"] for ep in read_episodes(tc)}
    plain = read_sidecar(tc, "sim_contact-coordination")["episodes"]
    for key, lab in read_sidecar(tc, "sim_contact-coordination-action")["episodes"].items():
        kp, action = np.asarray(lab["keyposes"]), actions[key]
        assert lab["steps"] == plain[key]["steps"]  # the same steps, other values
        for arm in (slice(0, 7), slice(7, 14)):  # each arm's part is a row of its actions (its own or a later keypose's)
            assert all(np.isclose(kp[j, arm], action[:, arm], atol=2e-5).all(axis=1).any() for j in range(len(kp)))
        assert not np.allclose(kp, np.asarray(plain[key]["keyposes"]), atol=1e-3)
    with pytest.raises(Exception, match="keyposes.values"):
        preset("transfer_cube", values="joints")
