from __future__ import annotations

from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf

from bikc.config import load_config, save_config, validate_fragment
from bikc.errors import BikcError, ConfigError, RegistryError

REPO = Path(__file__).resolve().parents[1]
MAIN = REPO / "configs" / "bikc_plus.yaml"


RUN_FOLDERS = ("state", "real", "small")  # folders of whole run configs (the others hold fragments)
RUN_CONFIGS = sorted([*(REPO / "configs").glob("*.yaml"), *(p for f in RUN_FOLDERS for p in (REPO / "configs" / f).glob("*.yaml"))])


@pytest.mark.parametrize("path", RUN_CONFIGS, ids=lambda p: str(p.relative_to(REPO / "configs")))
def test_every_shipped_config_validates(path):
    from bikc.plugins import load_plugins

    load_plugins([REPO / "plugins"], entry_points=False)  # bikc_flow uses the flow-matching plugin
    cfg = load_config(path)
    assert cfg.method == path.stem


@pytest.mark.parametrize("path", sorted((REPO / "configs" / "state").glob("*.yaml")), ids=lambda p: p.name)
def test_every_state_config_builds_its_models(path):
    """The CPU configs build both levels (the image configs' 63 M UNets are built in the model tests)."""
    from bikc.models.keypose_predictor import KeyposePredictor
    from bikc.models.trajectory_generator import TrajectoryGenerator
    from bikc.plugins import load_plugins
    from bikc.registry import to_container

    load_plugins([REPO / "plugins"], entry_points=False)
    cfg = load_config(path)
    dim = 14 + 7  # qpos + the cube's pose
    stats = {k: ([-1.0] * d, [1.0] * d) for k, d in (("state", dim), ("action", 14), ("keypose", 14))}
    spec = {"state_dim": dim, "obs_horizon": cfg.trajectory.obs_horizon, "cameras": [], "image_shape": (0, 0)}
    gen = TrajectoryGenerator(to_container(cfg.trajectory), spec, stats, {"max_steps": 10})
    batch = {"state": torch.zeros(2, cfg.trajectory.obs_horizon, dim), "keypose_next": torch.zeros(2, 14)}
    assert gen.predict_chunk(batch).shape == (2, cfg.trajectory.horizon, 14)
    if cfg.keypose_predictor is not None:
        kp = KeyposePredictor(to_container(cfg.keypose_predictor), spec, stats, {"max_steps": 10})
        k, p = kp.predict({"state": torch.zeros(2, 2, dim), "keypose_cur": torch.zeros(2, 14)})
        assert k.shape == (2, 14) and p.shape == (2,)


@pytest.mark.parametrize("path", sorted(p for p in (REPO / "configs").glob("*/*.yaml") if p.parent.name not in RUN_FOLDERS),
                         ids=lambda p: f"{p.parent.name}/{p.name}")
def test_every_fragment_validates(path):
    node = validate_fragment(path)
    if path.parent.name == "keyposes":  # a whole section, not a component node
        assert node["rules"] and node["identifier"]["name"] and node["merge"]["name"]
    else:
        assert node["name"]


def test_scalar_and_list_overrides():
    cfg = load_config(MAIN, ["seed=7", "trajectory.horizon=8", "trajectory.n_action_steps=4", "stages=[record]"])
    assert cfg.seed == 7 and cfg.trajectory.horizon == 8 and list(cfg.stages) == ["record"]


def test_defaults_are_filled_into_component_nodes():
    cfg = load_config(MAIN)
    assert cfg.trajectory.head.rho == 7.0  # not in the YAML, filled from the dataclass
    assert cfg.trajectory.head.s1 == 160


def test_fragment_replaces_the_whole_node():
    cfg = load_config(MAIN, [f"trajectory.head=@{REPO / 'configs/head/ddpm.yaml'}"])
    head = OmegaConf.to_container(cfg.trajectory.head)
    assert head["name"] == "ddpm"
    assert "sigma_max" not in head  # the consistency head's keys did not survive


def test_inline_mapping_replaces_the_whole_node():
    cfg = load_config(MAIN, ["trajectory.head={name: ddpm, num_inference_steps: 5}"])
    assert cfg.trajectory.head.num_inference_steps == 5 and "sigma_max" not in cfg.trajectory.head


def test_name_only_override_keeps_stale_keys_and_says_how_to_switch():
    with pytest.raises(ConfigError) as err:
        load_config(MAIN, ["trajectory.head.name=ddpm"])
    msg = str(err.value)
    assert "unknown key 'trajectory.head.sigma_min' for head 'ddpm'" in msg
    assert "trajectory.head=@configs/head/<name>.yaml" in msg


def test_unknown_top_level_key_names_it_and_the_valid_keys():
    with pytest.raises(ConfigError) as err:
        load_config(MAIN, ["foo.bar=1"])
    msg = str(err.value)
    assert "unknown key 'foo'" in msg and "valid keys: method, seed" in msg and str(MAIN) in msg


def test_misspelled_head_name_hints():
    with pytest.raises(RegistryError, match="did you mean 'consistency'"):
        load_config(MAIN, ["trajectory.head.name=consistensy"])


def test_nested_typo_and_wrong_type():
    with pytest.raises(ConfigError, match="did you mean 'horizon'"):
        load_config(MAIN, ["trajectory.horizn=3"])
    with pytest.raises(ConfigError, match=r"'trajectory.horizon'.*expected int"):
        load_config(MAIN, ["trajectory.horizon=abc"])
    with pytest.raises(ConfigError, match=r"expected Literal\['next', 'none'\]"):
        load_config(MAIN, ["trajectory.keypose=previous"])


def test_cross_field_checks():
    with pytest.raises(ConfigError, match="n_action_steps <= horizon"):
        load_config(MAIN, ["trajectory.n_action_steps=32"])
    with pytest.raises(ConfigError, match="pipeline order"):
        load_config(MAIN, ["stages=[label, record]"])
    with pytest.raises(ConfigError, match="has no fit_keypose stage"):
        load_config(MAIN, ["trajectory.keypose=none"])
    with pytest.raises(ConfigError, match=r"trajectory.members must be >= 1 \(1: one generator"):
        load_config(MAIN, ["trajectory.members=0"])
    with pytest.raises(ConfigError, match=r"evaluate.chunk_smoothing must be an odd number of steps >= 1 \(1: none\), got 4"):
        load_config(MAIN, ["evaluate.chunk_smoothing=4"])
    assert load_config(MAIN, ["evaluate.chunk_smoothing=5"]).evaluate.chunk_smoothing == 5


def test_task_expert_revision_resolves_to_the_latest_and_names_the_dataset_folder(tmp_path):
    from bikc.pipeline import dataset_dir, stage_key

    state = REPO / "configs/state/bikc_plus.yaml"
    cfg = load_config(state)
    assert cfg.task.expert_revision == 2 and dataset_dir(cfg).name == "transfer_cube_state_expert2"
    old = load_config(state, ["task.expert_revision=1"])  # the earlier handover: the folder it always had
    assert dataset_dir(old).name == "transfer_cube_state"
    assert stage_key(old, "fit_trajectory") != stage_key(cfg, "fit_trajectory")  # other demonstrations, other stages
    assert stage_key(load_config(state, ["task.expert_revision=2"]), "fit_trajectory") == stage_key(cfg, "fit_trajectory")
    insertion = load_config(state, ["task=insertion"])  # Insertion's default is its servoed expert, 2, too
    assert insertion.task.expert_revision == 2 and dataset_dir(insertion).name == "insertion_state_dart0.01x10_expert2"
    earlier = load_config(state, ["task=insertion", "task.expert_revision=1"])
    assert dataset_dir(earlier).name == "insertion_state_dart0.01x10"  # revision 1's recordings keep their folder
    assert stage_key(earlier, "fit_keypose") != stage_key(insertion, "fit_keypose")
    assert load_config(save_config(cfg, tmp_path / "run")).task.expert_revision == 2  # saved resolved
    with pytest.raises(ConfigError, match=r"task.expert_revision=3: task 'transfer_cube' has .*\[1, 2\]; give one of them or null"):
        load_config(state, ["task.expert_revision=3"])
    with pytest.raises(ConfigError, match="task.expert_revision must be null .* got 0"):
        load_config(state, ["task.expert_revision=0"])


def test_data_dart_task_resolves_to_each_tasks_choice(tmp_path):
    from bikc.pipeline import dataset_dir

    state = REPO / "configs/state/bikc_plus.yaml"
    assert load_config(state).data.dart == 0.0  # Transfer Cube records the clean demonstrations
    insertion = load_config(state, ["task=insertion"])
    assert insertion.data.dart == 0.01 and dataset_dir(insertion).name == "insertion_state_dart0.01x10_expert2"
    assert load_config(state, ["task=insertion", "data.dart=0"]).data.dart == 0.0  # an int is a std too
    assert load_config(REPO / "configs/small/bikc_plus.yaml", ["task=insertion"]).data.dart == 0.0
    again = load_config(save_config(insertion, tmp_path / "run"))  # saved resolved: the number, not "task"
    assert again.data.dart == 0.01
    with pytest.raises(ConfigError, match="data.dart is a std in rad .* got 'tsak'"):
        load_config(state, ["data.dart=tsak"])
    for bad in ("-0.1", ".inf", ".nan"):
        with pytest.raises(ConfigError, match="data.dart must be finite and >= 0"):
            load_config(state, [f"data.dart={bad}"])
    with pytest.raises(ConfigError, match="data.noise .* must be finite"):
        load_config(state, ["data.noise=.inf"])


def test_the_sub_stage_clock_is_each_tasks_choice_for_bikc_plus_only(tmp_path):
    """trajectory.clock_steps: task in the state BiKC+ config: Insertion's 200, none on Transfer (whose runs keep
    their keys); the baselines built on that config set none; the value is saved resolved."""
    from bikc.models.trajectory_generator import TrajectoryGenerator
    from bikc.pipeline import stage_key
    from bikc.plugins import load_plugins

    load_plugins([REPO / "plugins"], entry_points=False)  # bikc_flow uses the flow-matching plugin
    state = REPO / "configs/state/bikc_plus.yaml"
    transfer, insertion = load_config(state), load_config(state, ["task=insertion"])
    assert transfer.trajectory.clock_steps == 0 and insertion.trajectory.clock_steps == 200
    assert stage_key(transfer, "fit_trajectory") == stage_key(load_config(state, ["trajectory.clock_steps=0"]), "fit_trajectory")
    assert stage_key(insertion, "fit_trajectory") != stage_key(load_config(state, ["task=insertion", "trajectory.clock_steps=0"]), "fit_trajectory")
    assert load_config(save_config(insertion, tmp_path / "run")).trajectory.clock_steps == 200  # the number, not "task"
    for method in ("cp", "act", "dp", "bikc", "bikc_flow"):
        assert load_config(REPO / f"configs/state/{method}.yaml", ["task=insertion"]).trajectory.clock_steps == 0, method
    with pytest.raises(ConfigError, match="trajectory.clock_steps is a number of steps .* got 'soon'"):
        load_config(state, ["trajectory.clock_steps=soon"])
    with pytest.raises(ConfigError, match="'task' is resolved to a number when a run config loads"):
        TrajectoryGenerator({"keypose": "next", "clock_steps": "task", "encoder": {"name": "state"}, "network": {"name": "mlp"},
                             "head": {"name": "consistency"}}, {}, {})


def test_the_generator_budget_is_each_tasks_choice_for_bikc_plus_and_cp(tmp_path):
    """trajectory.max_steps: task (BiKC+) and train.max_steps: task (CP, one level) resolve to the task's
    generator budget: 60000 steps on Insertion, where the generator is 512 x 3 (task_overrides), 20000 on
    Transfer at 1024 x 3 (whose runs keep their keys); the baselines have their own, chosen on the tuning seeds;
    the number is saved."""
    from bikc.pipeline import level_max_steps, stage_key

    state, cp = REPO / "configs/state/bikc_plus.yaml", REPO / "configs/state/cp.yaml"
    for path, overrides in ((state, ["trajectory.max_steps=20000"]), (cp, ["train.max_steps=20000"])):
        transfer, insertion = load_config(path), load_config(path, ["task=insertion"])
        assert level_max_steps(transfer, "trajectory") == 20000 and level_max_steps(insertion, "trajectory") == 60000
        assert list(transfer.trajectory.network.hidden_dims) == [1024] * 3
        assert list(insertion.trajectory.network.hidden_dims) == [512] * 3
        assert stage_key(transfer, "fit_trajectory") == stage_key(load_config(path, overrides), "fit_trajectory")
        explicit = load_config(path, ["task=insertion", overrides[0].replace("20000", "60000"),
                                      "trajectory.network.hidden_dims=[512, 512, 512]"])
        assert stage_key(insertion, "fit_trajectory") == stage_key(explicit, "fit_trajectory")
        assert load_config(save_config(insertion, tmp_path / path.stem)).items() == insertion.items()
    assert level_max_steps(load_config(state, ["task=insertion"]), "keypose_predictor") == 20000  # the predictor keeps its own
    # the baselines' budgets, each chosen on the tuning seeds (benchmarks/baseline_budgets.sh): BiKC 20000 and 60000 on Insertion,
    # DP 80000 and 120000 on Insertion, ACT 6000 and 12000 on Insertion (task_overrides)
    for method, transfer_steps, insertion_steps in (("bikc", 20000, 60000), ("dp", 80000, 120000), ("act", 6000, 12000)):
        path = REPO / f"configs/state/{method}.yaml"
        assert level_max_steps(load_config(path), "trajectory") == transfer_steps, method
        assert level_max_steps(load_config(path, ["task=insertion"]), "trajectory") == insertion_steps, method
    with pytest.raises(ConfigError, match="train.max_steps is a number of steps .* got 'long'"):
        load_config(cp, ["train.max_steps=long"])
    with pytest.raises(ConfigError, match="trajectory.max_steps must be >= 1 \\(or null\\), got 0"):
        load_config(state, ["trajectory.max_steps=0"])
    with pytest.raises(ConfigError, match="'task' is resolved to a number when a run config loads"):
        level_max_steps(OmegaConf.create({"trajectory": {"max_steps": "task"}, "train": {"max_steps": 6000}}), "trajectory")


def test_task_overrides_apply_on_their_task_only_and_the_command_line_wins(tmp_path):
    """A config's task_overrides (task name -> key=value overrides) apply when the run is on that task, before
    the command line's; the resolved config keeps the values, not the table, so a saved run reloads as it ran."""
    from bikc.pipeline import level_max_steps

    cfg = tmp_path / "act_like.yaml"
    cfg.write_text(f"base: {REPO / 'configs/state/act.yaml'}\n"
                   "task_overrides:\n  insertion: [trajectory.max_steps=12000, evaluate.episodes=7]\n")
    transfer, insertion = load_config(cfg), load_config(cfg, ["task=insertion"])
    assert level_max_steps(transfer, "trajectory") == 6000 and transfer.evaluate.episodes == 50
    assert level_max_steps(insertion, "trajectory") == 12000 and insertion.evaluate.episodes == 7
    assert "task_overrides" not in insertion
    assert load_config(cfg, ["task=insertion", "trajectory.max_steps=500"]).trajectory.max_steps == 500  # command line wins
    saved = save_config(load_config(cfg, ["task=insertion", "trajectory.max_steps=500"]), tmp_path / "run")
    assert load_config(saved).trajectory.max_steps == 500  # no table left in the saved run to apply again
    for text, message in (("  insertoin: [seed=1]\n", "insertoin"),
                          ("  insertion: seed=1\n", "task_overrides.insertion must be a list of key=value strings"),
                          ("  insertion: [task=transfer_cube]\n", "cannot set the task"),
                          ("  insertion: [seed]\n", "must look like key=value"),
                          ("  transfer_cube: [seed]\n", "must look like key=value")):  # another task's entry too
        cfg.write_text(f"base: {REPO / 'configs/state/act.yaml'}\ntask_overrides:\n{text}")
        with pytest.raises(BikcError, match=message):
            load_config(cfg, ["task=insertion"])
    cfg.write_text(f"base: {REPO / 'configs/bikc_plus.yaml'}\ntask_overrides: [seed=1]\n")
    with pytest.raises(ConfigError, match="task_overrides must map a task name"):
        load_config(cfg)
    cfg.write_text(f"base: {REPO / 'configs/state/act.yaml'}\ntask_overrides: [seed=1]\n")  # a list onto the base's mapping
    with pytest.raises(ConfigError, match="cannot merge a config onto its base"):
        load_config(cfg)


def test_bad_files(tmp_path):
    with pytest.raises(ConfigError, match="config file not found"):
        load_config(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("method: x\n  seed: [1\n")
    with pytest.raises(ConfigError, match=r"not valid YAML \(line"):
        load_config(bad)
    with pytest.raises(ConfigError, match="fragment file of override"):
        load_config(MAIN, ["trajectory.head=@/nonexistent/head.yaml"])
    with pytest.raises(ConfigError, match="must look like key=value"):
        load_config(MAIN, ["seed"])


def test_saved_config_reloads_identically(tmp_path):
    cfg = load_config(MAIN, ["seed=3"])
    path = save_config(cfg, tmp_path / "run")
    assert path.name == "config.yaml"
    assert not [p for p in path.parent.iterdir() if p.name.endswith(".tmp")]
    again = load_config(path)
    assert OmegaConf.to_container(again) == OmegaConf.to_container(cfg)


def test_errors_are_bikc_errors():
    assert issubclass(ConfigError, BikcError) and issubclass(RegistryError, BikcError)


def test_a_method_file_holds_only_what_differs_from_its_base(tmp_path):
    """``base:`` merges the base file under this one; a component node naming another component replaces
    the base's node whole (no stale keys), one naming the same component is merged into it."""
    base = tmp_path / "b.yaml"
    base.write_text(MAIN.read_text())
    (tmp_path / "m.yaml").write_text(
        "base: b.yaml\nmethod: cp\nstages: [record, fit_trajectory, evaluate, report]\nkeyposes: null\n"
        "keypose_predictor: null\ntrajectory:\n  keypose: none\n  head: {name: ddpm, num_inference_steps: 5}\n"
        "  network: {name: unet1d, kernel_size: 3}\ntrain: {lr: 3.0e-4}\n"
    )
    cfg = load_config(tmp_path / "m.yaml")
    full = load_config(MAIN)
    assert cfg.method == "cp" and cfg.keypose_predictor is None and cfg.trajectory.keypose == "none"
    assert cfg.trajectory.head.name == "ddpm" and cfg.trajectory.head.num_inference_steps == 5 and "sigma_max" not in cfg.trajectory.head
    assert cfg.trajectory.network.kernel_size == 3 and cfg.trajectory.network.down_dims == full.trajectory.network.down_dims
    assert cfg.train.lr == 3e-4 and cfg.train.batch_size == full.train.batch_size and cfg.task == full.task
    (tmp_path / "loop_a.yaml").write_text("base: loop_b.yaml\nmethod: x\n")
    (tmp_path / "loop_b.yaml").write_text("base: loop_a.yaml\nmethod: y\n")
    with pytest.raises(ConfigError, match="loop"):
        load_config(tmp_path / "loop_a.yaml")
    (tmp_path / "nobase.yaml").write_text("base: missing.yaml\nmethod: x\n")
    with pytest.raises(ConfigError, match="missing.yaml"):
        load_config(tmp_path / "nobase.yaml")
    (tmp_path / "badbase.yaml").write_text("base: {a: 1}\nmethod: x\n")
    with pytest.raises(ConfigError, match="'base' must be a file name"):
        load_config(tmp_path / "badbase.yaml")


def test_shipped_method_files_are_short():
    """Every method file but BiKC+'s names bikc_plus.yaml as its base and holds only its differences."""
    for folder in (REPO / "configs", *(REPO / "configs" / f for f in RUN_FOLDERS)):
        for path in folder.glob("*.yaml"):
            if path.stem == "bikc_plus":
                continue
            lines = [ln for ln in path.read_text().splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
            assert lines[0] == "base: bikc_plus.yaml" and len(lines) <= 20, (path, len(lines))


def test_a_network_setting_added_later_keeps_older_runs_keys_at_its_default():
    """Older runs' config.yaml lack ``smooth_basis``: at its default (0) the training stages' keys stay,
    so their checkpoints are not retrained; set to anything else, the stage is redone."""
    from bikc.pipeline import stage_key

    base = load_config("configs/state/bikc_plus.yaml")
    old = OmegaConf.to_container(base, resolve=True)
    for section in ("keypose_predictor", "trajectory"):
        old[section]["network"].pop("smooth_basis")
    old = OmegaConf.create(old)
    for stage in ("fit_keypose", "fit_trajectory"):
        assert stage_key(base, stage) == stage_key(old, stage)
    smooth = load_config("configs/state/bikc_plus.yaml", ["trajectory.network.smooth_basis=4"])
    assert stage_key(smooth, "fit_trajectory") != stage_key(base, "fit_trajectory")
    assert stage_key(smooth, "fit_keypose") == stage_key(base, "fit_keypose")


def test_the_mean_of_several_draws_is_a_deployment_setting_that_retrains_nothing():
    """``head.sample_average`` changes how a trained head samples, not what it learns: any value keeps both
    training stages' keys (the evaluation's changes), and runs made before the setting existed keep every key."""
    from bikc.pipeline import stage_key

    base = load_config("configs/state/bikc_plus.yaml")
    avg = load_config("configs/state/bikc_plus.yaml", ["trajectory.head.sample_average=8", "keypose_predictor.head.sample_average=4"])
    for stage in ("fit_keypose", "fit_trajectory"):
        assert stage_key(avg, stage) == stage_key(base, stage)
    assert stage_key(avg, "evaluate") != stage_key(base, "evaluate")
    old = OmegaConf.to_container(base, resolve=True)
    for section in ("keypose_predictor", "trajectory"):
        old[section]["head"].pop("sample_average")
    old = OmegaConf.create(old)
    for stage in ("fit_keypose", "fit_trajectory", "evaluate", "report"):
        assert stage_key(base, stage) == stage_key(old, stage)
    # DDIM's timestep spacing is a sampling setting too: trailing retrains nothing, and the runs made before
    # the setting existed keep every key
    dp = load_config("configs/state/dp.yaml")
    trailing = load_config("configs/state/dp.yaml", ["trajectory.head.timestep_spacing=trailing"])
    assert stage_key(trailing, "fit_trajectory") == stage_key(dp, "fit_trajectory")
    assert stage_key(trailing, "evaluate") != stage_key(dp, "evaluate")
    old_dp = OmegaConf.to_container(dp, resolve=True)
    old_dp["trajectory"]["head"].pop("timestep_spacing")
    for stage in ("fit_trajectory", "evaluate", "report"):
        assert stage_key(dp, stage) == stage_key(OmegaConf.create(old_dp), stage)
    # a nested ignore leaves its neighbours in the key
    colder = load_config("configs/state/bikc_plus.yaml", ["trajectory.head.sample_temperature=0.5"])
    assert stage_key(colder, "fit_trajectory") != stage_key(base, "fit_trajectory")


def test_the_grasp_keypose_settings_are_each_tasks_own_and_leave_transfer_runs_keys_as_they_were():
    """The state configs' ``closing: task`` and ``min_gap: task`` resolve, when the config is loaded, to
    Insertion's choice (the grasp keypose before the grippers close, min_gap 40) and to the old settings on
    Transfer Cube, whose keys stay those of the runs made before the settings existed."""
    from bikc.pipeline import stage_key

    rules = ("keyposes.rules=[{name: gripper_event, source: action, smooth_window: 5, rate_threshold: 0.01}, "
             "{name: ee_stall, source: action, smooth_window: 5, speed_threshold: 0.02, min_moving_steps: 20}]")
    for task in ("transfer_cube", "insertion"):
        new = load_config("configs/state/bikc_plus.yaml", [f"task={task}"])
        old = load_config("configs/state/bikc_plus.yaml", [f"task={task}", rules, "keyposes.min_gap=10"])
        gripper = new.keyposes.rules[0]
        if task == "transfer_cube":
            assert "closing" not in gripper and new.keyposes.min_gap == 10
            for stage in ("fit_keypose", "fit_trajectory", "evaluate"):
                assert stage_key(new, stage) == stage_key(old, stage), stage
        else:
            assert gripper.closing == "start" and new.keyposes.min_gap == 40
            assert stage_key(new, "fit_keypose") != stage_key(old, "fit_keypose")
    saved = OmegaConf.to_container(load_config("configs/state/bikc_plus.yaml", ["task=insertion"]), resolve=True)
    assert saved["keyposes"]["min_gap"] == 40  # saved resolved: a run's config.yaml holds the numbers
    # the paper's rule on Insertion, named: the rule reads as it did before the setting existed
    paper = load_config("configs/state/bikc_plus.yaml", ["task=insertion", "keyposes.rules.0.closing=stop", "keyposes.min_gap=10"])
    old = load_config("configs/state/bikc_plus.yaml", ["task=insertion", rules, "keyposes.min_gap=10"])
    assert stage_key(paper, "fit_keypose") == stage_key(old, "fit_keypose")
