"""Load, override, validate and save run configs.

``load_config(path, overrides)`` reads a YAML file, applies command-line overrides and returns the whole
config validated and resolved, with every component node filled in with its defaults, before any heavy
work starts. Overrides:

* ``key.sub=value``: set one value (the value is parsed as YAML: ``3``, ``true``, ``[1, 2]``, ``null``);
* ``key=@path/to/fragment.yaml``: replace the whole node with the fragment, so stale keys of the old
  node (a previous head's settings, say) do not survive;
* ``key={name: ddpm}``: replace the whole node with an inline mapping;
* ``task=insertion``: switch the task, keeping the task settings (cameras, resolution, ...).

A config's ``task_overrides`` maps a task name to overrides in the same syntax, applied when the run is
on that task (before the command line's, which win): ``task_overrides: {insertion: [trajectory.max_steps=12000]}``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import yaml
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from bikc.errors import BikcError, ConfigError
from bikc.files import atomic_write_text
from bikc.keyposes.settings import KeyposeSection, resolve_task_choice, without_later_defaults
from bikc.registry import (
    ENCODERS,
    HEADS,
    KEYPOSE_RULES,
    MERGE_STRATEGIES,
    MODE_IDENTIFIERS,
    NETWORKS,
    TASKS,
    Registry,
    did_you_mean,
    task_default,
    validate_dataclass,
)

# The pipeline's stage names in order (what each does: bikc.pipeline.STAGES, which checks it agrees).
STAGE_ORDER: tuple[str, ...] = ("record", "label", "fit_keypose", "fit_trajectory", "evaluate", "report")
StageName = Literal[STAGE_ORDER]  # type: ignore[valid-type]


def _node(name: str, **fields: Any) -> Any:
    return field(default_factory=lambda: {"name": name, **fields})


@dataclass
class RunSection:
    root: str = "runs"  # run folders go to <root>/<task>/<method>/<name>
    name: str | None = None  # default: the start time, YYYYmmdd-HHMMSS


@dataclass
class DataSection:
    """Where the demonstrations come from (the ``record`` stage)."""

    # An existing dataset folder (recorded earlier, or imported with tools/import_aloha.py). When null,
    # the record stage records scripted demonstrations into <root>/<task>_<cameras>_<HxW>.
    path: str | None = None
    root: str = "data"
    episodes: int = 50
    episodes_per_shard: int = 10
    noise: float = 0.0  # std (m) of expert waypoint jitter
    # DART-style demonstrations: std (rad) of a smooth offset (correlation time dart_steps control steps)
    # on the arm joint targets the expert's replay executes; the recorded actions stay the expert's own.
    # "task": the task's own choice (its class attribute ``dart``: 0.01 on Insertion, 0 elsewhere),
    # resolved when the run config is validated (the saved config.yaml holds the number).
    dart: float | int | str = 0.0
    dart_steps: int = 10
    jpeg_quality: int = 90
    workers: int = 2

    def __post_init__(self) -> None:
        if self.episodes < 1 or self.episodes_per_shard < 1 or self.workers < 1:
            raise ValueError("data.episodes, data.episodes_per_shard and data.workers must be >= 1")
        if not 1 <= self.jpeg_quality <= 100:
            raise ValueError(f"data.jpeg_quality must lie in [1, 100], got {self.jpeg_quality}")
        if not (self.noise >= 0 and math.isfinite(self.noise)):
            raise ValueError(f"data.noise (waypoint jitter, m) must be finite and >= 0, got {self.noise}")
        if isinstance(self.dart, str) and self.dart != "task":
            raise ValueError(f"data.dart is a std in rad (>= 0) or 'task' (the task's choice), got {self.dart!r}")
        if not isinstance(self.dart, str):
            self.dart = float(self.dart)
        bad_std = not isinstance(self.dart, str) and not (self.dart >= 0 and math.isfinite(self.dart))
        if bad_std or self.dart_steps < 1:
            raise ValueError(f"data.dart must be finite and >= 0 (rad) and data.dart_steps >= 1, got {self.dart} / {self.dart_steps}")


@dataclass
class KeyposePredictorSection:
    """High-level keypose predictor g_w(k_{j+1}, m_{j+1} | o_t, k_j) (paper Sec. IV-C)."""

    encoder: dict[str, Any] = _node("resnet18")
    network: dict[str, Any] = _node("unet1d")
    head: dict[str, Any] = _node("consistency")
    mode_loss_weight: float = 1.0  # beta of L_k + beta L_m
    mode_hidden: int = 256  # width of the MLP mode head
    obs_horizon: int = 2  # H_o
    use_object_state: bool = False  # add the object poses to the state (low-dim configs)
    max_steps: int | None = None  # training steps of this level (null: train.max_steps)

    def __post_init__(self) -> None:
        if self.max_steps is not None and self.max_steps < 1:
            raise ValueError(f"keypose_predictor.max_steps must be >= 1 (or null), got {self.max_steps}")


def _check_steps(name: str, value: int | str | None, nullable: bool) -> None:
    """A training budget: a number of steps >= 1, 'task' (the task's choice) or, where ``nullable``, null."""
    if value is None and nullable:
        return
    if isinstance(value, str):
        if value != "task":
            raise ValueError(f"{name} is a number of steps (>= 1) or 'task' (the task's choice), got {value!r}")
        return
    if value is None or value < 1:
        raise ValueError(f"{name} must be >= 1{' (or null)' if nullable else ''}, got {value}")


@dataclass
class TrajectorySection:
    """Low-level trajectory generator pi_theta(a_t | o_t, k_{j+1}) (paper Sec. IV-D)."""

    # "next": conditioned on the target keypose k_{j+1} it is given at deployment; "none": flat policy.
    keypose: Literal["next", "none"] = "next"
    horizon: int = 16  # H_a
    n_action_steps: int = 8  # actions executed per chunk
    obs_horizon: int = 2  # H_o
    use_object_state: bool = False  # add the object poses to the state (low-dim configs)
    encoder: dict[str, Any] = _node("resnet18")
    network: dict[str, Any] = _node("unet1d")
    head: dict[str, Any] = _node("consistency")
    # training steps of this level (null: train.max_steps). "task": the task's own budget for the state
    # configs (its class attribute ``generator_max_steps``: 60000 on Insertion, 20000 elsewhere), resolved
    # when the run config is validated (the saved config.yaml holds the number).
    max_steps: int | str | None = None
    # Where a training sample's target keypose changes. null: at the labelled keypose steps (the paper).
    # A number eps: at the step where Algorithm 1's reach test (observed joints, per arm) with that eps
    # would switch on the demonstration itself, so the generator is trained on the (state, next keypose)
    # pairs the controller gives it after an early switch (beyond the paper).
    switch_eps: float | None = None
    # With switch_eps: "reach" pads the chunks at the switch itself; "label" pads them at the labelled
    # keypose step (the generator keeps closing in on the keypose up to the switch).
    switch_pad: Literal["label", "reach"] = "reach"
    # With switch_eps: the joints that reach test compares (as evaluate.reach_joints): "all" 7 values per
    # arm, "arm" the 6 arm joints without the gripper.
    switch_joints: Literal["all", "arm"] = "all"
    # Beyond the paper: > 0 adds the steps since the current sub-stage began (the last keypose switch; the
    # episode start for a flat policy), min(tau, clock_steps) / clock_steps, to the generator's condition.
    # The scripted experts follow a timetable that the observation does not show while an arm holds still;
    # 0: not given (the paper). "task": the task's own choice (its class attribute ``generator_clock_steps``),
    # resolved when the run config is validated (the saved config.yaml holds the number).
    clock_steps: int | str = 0
    # Beyond the paper: train this many generators, member i with seed + 1000 i (member 0 in trajectory/, the
    # others in trajectory/member-<i>/), and deploy them as one ensemble executing the mean of their chunks
    # (as tools/eval.py --trajectory A --trajectory B). 1: one generator (the paper).
    members: int = 1

    def __post_init__(self) -> None:
        if self.members < 1:
            raise ValueError(f"trajectory.members must be >= 1 (1: one generator, the paper), got {self.members}")
        if isinstance(self.clock_steps, str) and self.clock_steps != "task":
            raise ValueError(f"trajectory.clock_steps is a number of steps (>= 0; 0: no sub-stage clock) or 'task' "
                             f"(the task's choice), got {self.clock_steps!r}")
        if not isinstance(self.clock_steps, str) and self.clock_steps < 0:
            raise ValueError(f"trajectory.clock_steps must be >= 0 (0: no sub-stage clock), got {self.clock_steps}")
        _check_steps("trajectory.max_steps", self.max_steps, nullable=True)
        if self.switch_eps is not None and not self.switch_eps > 0:
            raise ValueError(f"trajectory.switch_eps must be > 0 (or null: the labelled keypose steps), got {self.switch_eps}")
        if not 1 <= self.n_action_steps <= self.horizon:
            raise ValueError(f"need 1 <= n_action_steps <= horizon, got {self.n_action_steps} and {self.horizon}")
        if self.obs_horizon < 1:
            raise ValueError(f"obs_horizon must be >= 1, got {self.obs_horizon}")


PRECISIONS = ("32", "bf16-mixed", "16-mixed")


@dataclass
class TrainSection:
    """Paper Sec. IV-E and appendix C: AdamW, lr 1e-4 cosine to 0 (with warm-up), weight decay 1e-6,
    batch 64; EMA of the weights for evaluation."""

    batch_size: int = 64
    lr: float = 1e-4
    weight_decay: float = 1e-6
    warmup_steps: int = 500
    max_steps: int | str = 100_000  # "task": the task's generator budget, as trajectory.max_steps: task
    grad_clip: float | None = 1.0
    val_every_steps: int | None = None  # default: once an epoch
    val_episodes: int = 5  # held-out episodes (by episode, never by step)
    num_workers: int = 2
    shuffle_buffer: int = 2000
    ema: bool = True
    devices: int = 1
    accelerator: str = "auto"
    # torch intra-op threads for training (null: one per core). Two trainings side by side should split
    # the cores (e.g. 1 each on 2 cores); fit.py warns when another torch process is busy.
    threads: int | None = None
    # Std of a Gaussian offset added to the normalized state while training (0: none). The demonstrated
    # absolute joint targets then also teach the way back from slightly displaced states.
    state_noise: float = 0.0
    # Lightning's precision: "32", "bf16-mixed" (CPU or a recent GPU), "16-mixed" (CUDA only)
    precision: str = "32"
    channels_last: bool = False  # the image encoder's convolutions in channels-last memory layout (GPU tensor cores)
    compile: bool = False  # torch.compile the encoder and the head's network (in place: checkpoints unchanged)
    # Keep a checkpoint every N training steps (checkpoints/snapshot-step=N.ckpt, with its EMA weights) beside
    # last and best, e.g. to choose one by closed-loop success on the tuning seeds (tools/eval.py --trajectory
    # CKPT evaluate.seed_set=tuning); 0: none. Changes no weights (not part of the stage keys).
    snapshot_every_steps: int = 0

    def __post_init__(self) -> None:
        if self.precision not in PRECISIONS:
            raise ValueError(f"train.precision must be one of {list(PRECISIONS)}, got {self.precision!r}")
        _check_steps("train.max_steps", self.max_steps, nullable=False)
        if self.batch_size < 1 or not self.lr > 0:
            raise ValueError("train.batch_size must be >= 1 and train.lr > 0")
        checks = [
            (self.warmup_steps >= 0, f"train.warmup_steps must be >= 0, got {self.warmup_steps}"),
            (self.val_every_steps is None or self.val_every_steps >= 1,
             f"train.val_every_steps must be >= 1 (or null: once an epoch), got {self.val_every_steps}"),
            (self.val_episodes >= 1, f"train.val_episodes must be >= 1 (validation needs held-out episodes), got {self.val_episodes}"),
            (self.grad_clip is None or self.grad_clip >= 0, f"train.grad_clip must be >= 0 (or null: no clipping), got {self.grad_clip}"),
            (self.weight_decay >= 0, f"train.weight_decay must be >= 0, got {self.weight_decay}"),
            (self.num_workers >= 0, f"train.num_workers must be >= 0, got {self.num_workers}"),
            (self.shuffle_buffer >= 1, f"train.shuffle_buffer must be >= 1, got {self.shuffle_buffer}"),
            (self.devices >= 1, f"train.devices must be >= 1, got {self.devices}"),
        ]
        for ok, msg in checks:
            if not ok:
                raise ValueError(msg)
        if self.state_noise < 0:
            raise ValueError(f"train.state_noise must be >= 0, got {self.state_noise}")
        if self.snapshot_every_steps < 0:
            raise ValueError(f"train.snapshot_every_steps must be >= 0 (0: no snapshots), got {self.snapshot_every_steps}")
        if self.threads is not None and self.threads < 1:
            raise ValueError(f"train.threads must be >= 1 (or null: one per core), got {self.threads}")


@dataclass
class EvaluateSection:
    """Closed-loop evaluation (the ``evaluate`` stage and tools/eval.py)."""

    episodes: int = 50  # rollouts per evaluation seed block
    seeds: int = 3  # evaluation seed blocks S (paper: 3)
    seed_offset: int = 0  # block s rolls out seeds EVAL_SEED_BASE + seed_offset + s * episodes + i
    # "evaluation": seeds from 1e9 (what results report); "tuning": seeds from 9e8, for choosing settings
    # by closed-loop success without touching the evaluation seeds
    seed_set: Literal["evaluation", "tuning"] = "evaluation"
    workers: int = 2  # rollout processes
    batch_size: int = 1  # envs stepped together per process (1: latency as one robot sees it)
    checkpoint: Literal["last", "best"] = "last"
    ema: bool = True  # evaluate the EMA weights (what validation used)
    device: str = "auto"  # auto: cuda when there is one
    eps: float = 0.06  # keypose reached: per-arm L2 over 7 joint values (paper: 0.06 in sim)
    mode_threshold: float = 0.5  # P(m = 1) above which a predicted keypose is in coordination mode (0: every one, 1: none)
    # Algorithm 1's reach test. Paper's text: on the action a_t, one L2 over both arms in coordination
    # mode ("action", "joint"); the authors' code: on the observed joint state, per arm ("qpos", "per_arm").
    reach_on: Literal["qpos", "action"] = "qpos"
    coordination_norm: Literal["per_arm", "joint"] = "per_arm"
    # The joints the L2 runs over: "all" the 7 values of an arm, gripper included (the keypose's layout);
    # "arm" the 6 arm joints only. Beyond the paper's reading: a grasping gripper stops where the object
    # stops it, a value the keypose predictor can only guess, so with "all" the test can stall on it.
    reach_joints: Literal["all", "arm"] = "all"
    # "never": the next keypose is predicted only when the current one is reached (the paper); "chunk":
    # it is drawn again before every new chunk while not reached (beyond the paper).
    repredict: Literal["never", "chunk"] = "never"
    execution: Literal["chunk", "temporal_ensemble"] = "chunk"  # chunks of n_action_steps, or ACT's ensemble (a chunk every step; BiKC+: since the last switch)
    ensemble_m: float = 0.01  # temporal ensembling weight exp(-m i) (ACT)
    # Beyond the paper: each generated chunk's arm joints (not the grippers) smoothed along time by a local
    # linear fit over this many steps (odd; interior steps: a centred moving average, no lag), before its
    # n_action_steps are executed. One-step samples jitter from step to step where the demonstrations do
    # not; 1 = none (the paper).
    chunk_smoothing: int = 1
    videos: int = 2  # MP4s (and TensorBoard GIFs) of the first rollouts
    video_resolution: list[int] = field(default_factory=lambda: [240, 320])

    def __post_init__(self) -> None:
        if self.seed_offset < 0:
            raise ValueError(f"evaluate.seed_offset must be >= 0, got {self.seed_offset}")
        if self.episodes < 1 or self.seeds < 1 or self.workers < 1 or self.batch_size < 1:
            raise ValueError("evaluate.episodes, evaluate.seeds, evaluate.workers and evaluate.batch_size must be >= 1")
        if self.videos < 0:
            raise ValueError(f"evaluate.videos must be >= 0, got {self.videos}")
        if len(self.video_resolution) != 2 or min(self.video_resolution) < 8:
            raise ValueError(f"evaluate.video_resolution must be [height, width], both >= 8, got {list(self.video_resolution)}")
        if self.eps <= 0:
            raise ValueError(f"evaluate.eps must be > 0, got {self.eps}")
        if not 0.0 <= self.mode_threshold <= 1.0:
            raise ValueError(f"evaluate.mode_threshold must lie in [0, 1] (0: every keypose in coordination mode, "
                             f"1: none), got {self.mode_threshold}")
        if self.chunk_smoothing < 1 or self.chunk_smoothing % 2 == 0:
            raise ValueError(f"evaluate.chunk_smoothing must be an odd number of steps >= 1 (1: none), got {self.chunk_smoothing}")


@dataclass
class BikcConfig:
    """The whole run config: one YAML per method (configs/<method>.yaml)."""

    method: str
    seed: int = 0
    plugins: list[str] = field(default_factory=list)  # extra plugin modules to import
    plugin_dirs: list[str] = field(default_factory=list)  # folders of plugin files; one that does not exist is an error
    stages: list[StageName] = field(default_factory=lambda: list(STAGE_ORDER))
    run: RunSection = field(default_factory=RunSection)
    task: dict[str, Any] = _node("transfer_cube")
    data: DataSection = field(default_factory=DataSection)
    keyposes: KeyposeSection | None = field(default_factory=KeyposeSection)
    keypose_predictor: KeyposePredictorSection | None = field(default_factory=KeyposePredictorSection)
    trajectory: TrajectorySection = field(default_factory=TrajectorySection)
    train: TrainSection = field(default_factory=TrainSection)
    evaluate: EvaluateSection = field(default_factory=EvaluateSection)

    def __post_init__(self) -> None:
        if len(set(self.stages)) != len(self.stages):
            raise ValueError(f"stages lists a stage twice: {list(self.stages)}")
        order = [s for s in STAGE_ORDER if s in self.stages]
        if list(self.stages) != order:
            raise ValueError(f"stages must keep the pipeline order {list(STAGE_ORDER)}, got {list(self.stages)}")
        uses_keyposes = self.trajectory.keypose != "none"
        if uses_keyposes and self.keypose_predictor is None:
            raise ValueError("trajectory.keypose is 'next' but keypose_predictor is null: give it a predictor")
        if not uses_keyposes and "fit_keypose" in self.stages:
            raise ValueError("a flat policy (trajectory.keypose: none) has no fit_keypose stage; remove it")
        if self.keyposes is None and ("label" in self.stages or uses_keyposes):
            raise ValueError("keyposes is null but the config labels or uses keyposes; give it a keyposes section")


# The sections of the whole config that are validated dataclasses: ``section(cfg, name)`` gives them.
SECTIONS: dict[str, type] = {
    "run": RunSection,
    "data": DataSection,
    "keyposes": KeyposeSection,
    "keypose_predictor": KeyposePredictorSection,
    "trajectory": TrajectorySection,
    "train": TrainSection,
    "evaluate": EvaluateSection,
}


def section(cfg: DictConfig | dict, name: str) -> Any:
    """One section of a validated config as its dataclass (every field present, checked again), the
    value code reads settings from instead of ``.get(key, default)`` on a dict."""
    node = cfg[name]
    if node is None:
        raise ConfigError(f"the config has no {name} section (it is null)")
    container = OmegaConf.to_container(node, resolve=True) if isinstance(node, DictConfig) else node
    return validate_dataclass(SECTIONS[name], container, name, f"the {name} section")


# Component nodes inside the whole config, and the registry each one is validated against.
COMPONENTS: tuple[tuple[str, Registry], ...] = (
    ("task", TASKS),
    ("keyposes.rules[]", KEYPOSE_RULES),
    ("keyposes.identifier", MODE_IDENTIFIERS),
    ("keyposes.merge", MERGE_STRATEGIES),
    ("keypose_predictor.encoder", ENCODERS),
    ("keypose_predictor.network", NETWORKS),
    ("keypose_predictor.head", HEADS),
    ("trajectory.encoder", ENCODERS),
    ("trajectory.network", NETWORKS),
    ("trajectory.head", HEADS),
)

# Fragment folders under configs/ and the registry their files are nodes of.
FRAGMENT_KINDS: dict[str, Registry] = {"head": HEADS, "network": NETWORKS, "task": TASKS, "encoder": ENCODERS}
# Fragment folders that hold a whole config section (validated against its dataclass and components).
SECTION_FRAGMENTS: dict[str, str] = {"keyposes": "keyposes"}


# -- reading ------------------------------------------------------------------------------------
def read_yaml(path: str | Path, what: str = "config file") -> DictConfig:
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{what} not found: {path}")
    try:
        node = OmegaConf.load(path)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark else ""
        problem = getattr(err, "problem", None) or str(err).splitlines()[0]
        raise ConfigError(f"{what} {path} is not valid YAML{where}: {problem}") from None
    except OmegaConfBaseException as err:
        raise ConfigError(f"{what} {path}: {err}") from None
    if not isinstance(node, DictConfig):
        raise ConfigError(f"{what} {path} must hold a mapping at the top, got a list")
    return node


def read_config(path: str | Path, _seen: tuple[Path, ...] = ()) -> DictConfig:
    """A run config file with its ``base:`` files merged under it (paths relative to the file; a list
    merges in order). The file's own values win; a component node (``trajectory.head``, ...) that names
    another component than its base's replaces the base's node whole, so no stale keys carry over."""
    path = Path(path)
    if path.resolve() in _seen:
        chain = " -> ".join(str(p) for p in (*_seen, path.resolve()))
        raise ConfigError(f"config {path}: its base files form a loop ({chain})")
    node = read_yaml(path)
    base = node.pop("base", None)
    if base is None:
        return node
    bases = [base] if isinstance(base, str) else list(base) if OmegaConf.is_list(base) or isinstance(base, list) else None
    if not bases or not all(isinstance(b, str) for b in bases):
        raise ConfigError(f"config {path}: 'base' must be a file name or a list of them (relative to {path.parent}), got {base!r}")
    merged = OmegaConf.create({})
    for b in bases:
        merged = _merge_onto(merged, read_config(path.parent / b, (*_seen, path.resolve())))
    return _merge_onto(merged, node)


def _merge_onto(base: DictConfig, top: DictConfig) -> DictConfig:
    for dotted, _ in COMPONENTS:
        if dotted.endswith("[]") or dotted == "task":
            continue  # lists are replaced whole by the merge; every task shares one settings class
        new, old = OmegaConf.select(top, dotted, default=None), OmegaConf.select(base, dotted, default=None)
        if isinstance(new, DictConfig) and isinstance(old, DictConfig) and new.get("name", old.get("name")) != old.get("name"):
            OmegaConf.update(base, dotted, None, merge=False)  # another component: the base's node does not apply
    try:
        return OmegaConf.merge(base, top)  # type: ignore[return-value]
    except (OmegaConfBaseException, TypeError) as err:  # TypeError: a list where the base has a mapping, or back
        raise ConfigError(f"cannot merge a config onto its base: {err}") from None


def parse_override(text: str) -> tuple[str, Any, bool]:
    """``"a.b=3"`` -> ("a.b", 3, False); ``"a=@f.yaml"`` -> ("a", <fragment>, True)."""
    if "=" not in text:
        raise ConfigError(f"override '{text}' must look like key=value (or key=@fragment.yaml)")
    key, raw = text.split("=", 1)
    key = key.strip()
    if not key or any(not part for part in key.split(".")):
        raise ConfigError(f"override '{text}': '{key}' is not a dotted key like trajectory.head.name")
    if raw.startswith("@"):
        frag = read_yaml(raw[1:], what=f"fragment file of override '{text}'")
        return key, OmegaConf.to_container(frag), True
    try:
        value = yaml.safe_load(raw) if raw.strip() else ""
    except yaml.YAMLError:
        value = raw  # a plain string that merely looks odd to YAML
    return key, value, isinstance(value, dict)


def apply_overrides(cfg: DictConfig, overrides: Iterable[str]) -> DictConfig:
    for text in overrides:
        key, value, replace = parse_override(text)
        if key == "task" and isinstance(value, str):
            # task=insertion switches the task and keeps its settings (cameras, resolution): every task
            # shares one settings class, so no stale keys can survive
            key, replace = "task.name", False
        try:
            OmegaConf.update(cfg, key, value, merge=not replace, force_add=True)
        except OmegaConfBaseException as err:
            raise ConfigError(f"override '{text}' cannot be applied: {err}") from None
    return cfg


# -- validation ---------------------------------------------------------------------------------
def _get(container: dict, dotted: str) -> Any:
    node: Any = container
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return node


def _set(container: dict, dotted: str, value: Any) -> None:
    *parents, last = dotted.split(".")
    node = container
    for part in parents:
        node = node[part]
    node[last] = value


def _is_null_section(container: dict, dotted: str) -> bool:
    head = dotted.split(".")[0]
    return "." in dotted and container.get(head) is None


def validate_component(registry: Registry, node: Any, where: str) -> dict[str, Any]:
    """Validate one component node; return it with every default filled in (name first)."""
    try:
        entry, cfg = registry.validate(node, where=where)
    except ConfigError as err:
        if "unknown key" in str(err) and "did you mean" not in str(err):
            raise ConfigError(
                f"{err}. To switch {registry.kind}s, replace the whole node "
                f"({where}=@configs/{registry.kind}/<name>.yaml) so the old one's keys do not carry over"
            ) from None
        raise
    return {"name": entry.name, **dataclasses.asdict(cfg)}


# Settings a config may set to "task" (the task's own choice): section, key, the task class's attribute and
# the value for a task that names none (its type is the resolved value's).
TASK_CHOICES: tuple[tuple[str, str, str, Any], ...] = (
    ("data", "dart", "dart", 0.0),  # the std of the DART-style offset
    ("trajectory", "clock_steps", "generator_clock_steps", 0),  # the generator's sub-stage clock
    ("trajectory", "max_steps", "generator_max_steps", 20000),  # the generator's training budget ...
    ("train", "max_steps", "generator_max_steps", 20000),  # ... for a flat policy, whose one level it is
)


def validate(raw: DictConfig | dict, source: str = "config") -> DictConfig:
    """Validate a whole config (after overrides); return it resolved, with defaults filled in."""
    from bikc.plugins import load_builtins

    load_builtins()  # the built-in components register themselves on import
    try:
        container = OmegaConf.to_container(raw, resolve=True) if isinstance(raw, DictConfig) else dict(raw)
    except OmegaConfBaseException as err:
        raise ConfigError(f"{source}: cannot resolve an interpolation: {err}") from None
    assert isinstance(container, dict)
    try:
        top = validate_dataclass(BikcConfig, container, where="", what="the run config")
        resolved = dataclasses.asdict(top)
        if resolved.get("keyposes") is not None:  # bimanual_merge: task -> the task's choice, saved resolved
            resolved["keyposes"] = resolve_task_choice(resolved["keyposes"], resolved["task"].get("name"))
        for name, key, attribute, default in TASK_CHOICES:  # <key>: task -> the task's number, saved resolved
            node = resolved.get(name) or {}
            if node.get(key) == "task":
                node[key] = type(default)(task_default(resolved["task"].get("name"), attribute, default))
        for path, registry in COMPONENTS:
            if _is_null_section(resolved, path):
                continue  # the whole section is null (flat policies have no keypose predictor)
            if path.endswith("[]"):
                base = path[:-2]
                nodes = _get(resolved, base) or []
                _set(resolved, base, [validate_component(registry, n, where=f"{base}[{i}]") for i, n in enumerate(nodes)])
                continue
            _set(resolved, path, validate_component(registry, _get(resolved, path), where=path))
        if resolved.get("keyposes") is not None:  # rule settings added later, at their default: left out (older runs' keys)
            resolved["keyposes"]["rules"] = [without_later_defaults(r) for r in resolved["keyposes"]["rules"]]
        task_node = resolved.get("task") or {}
        task_cls = TASKS.get(task_node["name"], where="task.name").cls if task_node.get("name") else None
        if "expert_revision" in task_node and hasattr(task_cls, "resolve_expert_revision"):  # null -> the task's default, saved resolved
            task_node["expert_revision"] = task_cls.resolve_expert_revision(task_node["expert_revision"])
    except BikcError as err:
        raise type(err)(f"{source}: {err}") from None
    return OmegaConf.create(resolved)


def apply_task_overrides(raw: DictConfig, overrides: Sequence[str] = (), source: str = "config") -> DictConfig:
    """Consume the config's ``task_overrides`` (a task name -> a list of ``key=value`` overrides, the command
    line's syntax): the run's task's list is applied, then ``overrides`` again, so the command line wins.
    The resolved config keeps the values, not the table."""
    from bikc.plugins import load_builtins

    table = raw.pop("task_overrides", None) if isinstance(raw, DictConfig) else None
    if table is None:
        return raw
    if not isinstance(table, DictConfig):
        raise ConfigError(f"{source}: task_overrides must map a task name to a list of key=value overrides, got {table!r}")
    load_builtins()
    for name, items in table.items():
        TASKS.get(str(name), where=f"task_overrides.{name}")  # a misspelt task name would silently never apply
        if not OmegaConf.is_list(items) or not all(isinstance(t, str) for t in items):
            raise ConfigError(f"{source}: task_overrides.{name} must be a list of key=value strings "
                              f"(e.g. [trajectory.max_steps=12000]), got {items!r}")
        # parsed as the command line's overrides are (so a malformed entry of any task is refused here)
        if any(parse_override(t)[0].split(".")[0] in ("task", "task_overrides") for t in items):
            raise ConfigError(f"{source}: task_overrides.{name} cannot set the task or task_overrides: {list(items)}")
    task = OmegaConf.select(raw, "task.name", default=None)
    if task in table:
        apply_overrides(raw, list(table[task]))
        apply_overrides(raw, overrides)
    return raw


def load_config(path: str | Path, overrides: Sequence[str] = ()) -> DictConfig:
    """Read ``path``, apply ``overrides`` (and the task's ``task_overrides``) and validate the whole config.
    Raises ConfigError."""
    raw = read_config(path)
    apply_overrides(raw, overrides)
    apply_task_overrides(raw, overrides, source=str(path))
    return validate(raw, source=str(path))


def raw_plugins(path: str | Path, overrides: Sequence[str] = ()) -> tuple[list[str], list[str]]:
    """The ``plugins`` and ``plugin_dirs`` lists of a config before validation: plugins must be loaded
    first, since they may register components the config names."""
    raw = apply_overrides(read_config(path), overrides)
    mods = raw.get("plugins", []) or []
    dirs = raw.get("plugin_dirs", []) or []
    for name, val in (("plugins", mods), ("plugin_dirs", dirs)):
        if not OmegaConf.is_list(val) and not isinstance(val, list):
            raise ConfigError(f"{path}: '{name}' must be a list of strings, got {val!r}")
    return [str(m) for m in mods], [str(d) for d in dirs]


def validate_fragment(path: str | Path) -> dict[str, Any]:
    """Validate a fragment file under configs/<kind>/ against the registry of that kind."""
    from bikc.plugins import load_builtins

    load_builtins()
    path = Path(path)
    kind = path.parent.name
    if kind in SECTION_FRAGMENTS:
        from bikc.keyposes.settings import validate_section

        node = OmegaConf.to_container(read_yaml(path, "fragment file"))
        try:
            return dataclasses.asdict(validate_section(node))
        except BikcError as err:
            raise type(err)(f"{path}: {err}") from None
    if kind not in FRAGMENT_KINDS:
        raise ConfigError(
            f"fragment {path}: folder '{kind}' names no component kind{did_you_mean(kind, FRAGMENT_KINDS)} "
            f"(known: {', '.join([*FRAGMENT_KINDS, *SECTION_FRAGMENTS])})"
        )
    return validate_component(FRAGMENT_KINDS[kind], OmegaConf.to_container(read_yaml(path, "fragment file")), str(path))


# -- saving -------------------------------------------------------------------------------------
def save_config(cfg: DictConfig, run_dir: str | Path) -> Path:
    """Save the resolved config as ``<run_dir>/config.yaml``."""
    return atomic_write_text(Path(run_dir) / "config.yaml", OmegaConf.to_yaml(cfg, resolve=True))


__all__ = [
    "BikcConfig",
    "BikcError",
    "COMPONENTS",
    "ConfigError",
    "STAGE_ORDER",
    "load_config",
    "raw_plugins",
    "save_config",
    "validate",
    "validate_fragment",
]
