"""The ``keyposes`` config section (kept free of heavy imports: bikc.config reads it)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

# keyposes.bimanual_merge: the values a section may hold once resolved, and the default (sidecars, stage
# keys and tasks that name none leave it out or fall back to it).
BIMANUAL_MERGES = ("next", "share")
DEFAULT_BIMANUAL_MERGE = "next"
KEYPOSE_VALUES = ("qpos", "action")  # keyposes.values
DEFAULT_KEYPOSE_VALUES = "qpos"
DEFAULT_MIN_GAP = 10  # keyposes.min_gap of a task that names none (min_gap: task)
DEFAULT_GRIPPER_CLOSING = "stop"  # gripper_event's closing of a task that names none (closing: task)
# rule settings added after runs and sidecars existed: at these values a rule leaves them out, so it reads
# (in saved configs, stage keys and sidecars) as it did before
LATER_RULE_DEFAULTS = {"gripper_event": {"closing": DEFAULT_GRIPPER_CLOSING}}


def without_later_defaults(rule: Any) -> Any:
    """A rule's node without the settings of LATER_RULE_DEFAULTS that sit at their default."""
    later = LATER_RULE_DEFAULTS.get(rule.get("name")) if isinstance(rule, dict) else None
    if not later:
        return rule
    return {k: v for k, v in rule.items() if not (k in later and v == later[k])}


def _node(name: str, **kw: Any) -> Any:
    return field(default_factory=lambda: {"name": name, **kw})


@dataclass
class KeyposeSection:
    """Keypose identification settings (config section ``keyposes``; per-task presets in
    configs/keyposes/<task>.yaml)."""

    rules: list[dict[str, Any]] = field(
        default_factory=lambda: [{"name": "gripper_event"}, {"name": "ee_stall"}]
    )
    # Steps between two keyposes of one arm (within a cluster the earliest survives). "task": the task's
    # own choice (its class attribute ``keypose_min_gap``: 40 on Insertion, 10 elsewhere), resolved like
    # bimanual_merge below. A gripper_event rule's ``closing: task`` is resolved the same way (the class
    # attribute ``gripper_closing``: start on Insertion, stop elsewhere; bikc/keyposes/rules.py).
    min_gap: int | str = DEFAULT_MIN_GAP
    # Steps between two bimanual keyposes (after merging both arms'): closer ones merge into the later
    # one. 1 keeps every merged keypose (two arms' events 2 steps apart make a 2-step sub-stage).
    bimanual_min_gap: int = 1
    # What an arm's keypose that merged into the other arm's later one becomes: "next" (the arm heads for
    # its next keypose of its own in that sub-stage) or "share" (the arm shares the survivor: its part of
    # the keypose is its own state at the survivor's step). "share" keeps each arm's part the same kind of
    # pose in every demonstration whichever arm's event came a few steps later; "next" does not. "task":
    # the task's own choice (its class attribute ``bimanual_merge``: share on Insertion, next elsewhere),
    # resolved where the task is known (loading a run config, or a keypose preset for a task).
    bimanual_merge: str = DEFAULT_BIMANUAL_MERGE
    identifier: dict[str, Any] = _node("sim_contact")
    merge: dict[str, Any] = _node("coordination")
    principles: list[int] = field(default_factory=lambda: [1, 2, 3])
    handover_max_gap: int = 25  # steps with no holder allowed inside a handover (principle 2)
    fill_gap: int = 5  # coordination gaps this short are closed (contact flicker)
    objects: list[str] = field(default_factory=list)  # for the VLM prompt; default: the episode's entities
    surfaces: list[str] = field(default_factory=lambda: ["table"])
    # What a keypose's joint values are read from at its step: "qpos", the observed joint state (the authors'
    # code; DART's offset removed), or "action", the commanded joint targets (the paper's Sec. IV-B reads
    # keyposes off the action trajectory, and its Algorithm 1 tests the reach on the action: pair it with
    # evaluate.reach_on=action). A grasping gripper's command is "closed" where its fingers stop on the object.
    values: str = DEFAULT_KEYPOSE_VALUES
    name: str | None = None  # sidecar name; default "<identifier>-<merge>" (+ "-share", + "-action")

    def __post_init__(self) -> None:
        if isinstance(self.min_gap, str) and self.min_gap != "task":
            raise ValueError(f"keyposes.min_gap is a number of steps (>= 1) or 'task' (the task's choice), got {self.min_gap!r}")
        if (not isinstance(self.min_gap, str) and self.min_gap < 1) or self.bimanual_min_gap < 1 or self.fill_gap < 0 or self.handover_max_gap < 0:
            raise ValueError("min_gap and bimanual_min_gap must be >= 1, fill_gap and handover_max_gap >= 0")
        if self.values not in KEYPOSE_VALUES:
            raise ValueError(f"keyposes.values is 'qpos' (the observed joint state) or 'action' (the commanded targets), got {self.values!r}")
        if self.bimanual_merge not in (*BIMANUAL_MERGES, "task"):
            raise ValueError(f"keyposes.bimanual_merge is 'next', 'share' or 'task' (the task's choice), got {self.bimanual_merge!r}")
        bad = [p for p in self.principles if p not in (1, 2, 3)]
        if bad:
            raise ValueError(f"principles are 1, 2 and 3; got {bad}")

    def check_resolved(self) -> None:
        """Refuse a ``task`` choice (bimanual_merge, min_gap, a rule's closing) that was never resolved
        against a task (resolve_task_choice)."""
        unresolved = [name for name, value in (("bimanual_merge", self.bimanual_merge), ("min_gap", self.min_gap)) if value == "task"]
        unresolved += [f"rules[{i}].closing" for i, rule in enumerate(self.rules) if isinstance(rule, dict) and rule.get("closing") == "task"]
        if unresolved:
            from bikc.errors import ConfigError

            raise ConfigError(f"keyposes: {', '.join(unresolved)} is 'task' but no task was given to resolve it against: "
                              "give a value (bimanual_merge: next or share; min_gap: a number; closing: stop or start), "
                              "or load the section with its task")

    def sidecar_name(self) -> str:
        self.check_resolved()
        default = f"{self.identifier['name']}-{self.merge['name']}" + ("-share" if self.bimanual_merge == "share" else "") + (
            "-action" if self.values == "action" else "")
        return self.name or default


def task_choice(task: str | None, attribute: str, default: Any) -> Any:
    """What a task asks for where a keyposes setting says ``task``: its class attribute ``attribute``
    (``bimanual_merge``, ``keypose_min_gap``, ``gripper_closing``), ``default`` for a task without one."""
    from bikc.plugins import load_builtins
    from bikc.registry import task_default

    load_builtins()
    return task_default(task, attribute, default)


def resolve_task_choice(node: dict[str, Any], task: str | None) -> dict[str, Any]:
    """``node`` (a keyposes section as a mapping) with its ``task`` choices replaced by the task's:
    ``bimanual_merge``, ``min_gap`` and a gripper_event rule's ``closing`` (at the default, stop, given or
    resolved, the key is dropped, so a rule reads as it did before the setting existed)."""
    if node.get("bimanual_merge") == "task":
        node = {**node, "bimanual_merge": str(task_choice(task, "bimanual_merge", DEFAULT_BIMANUAL_MERGE))}
    if node.get("min_gap") == "task":
        node = {**node, "min_gap": int(task_choice(task, "keypose_min_gap", DEFAULT_MIN_GAP))}
    rules = node.get("rules")
    if isinstance(rules, list):
        if any(isinstance(r, dict) and r.get("closing") == "task" for r in rules):
            closing = str(task_choice(task, "gripper_closing", DEFAULT_GRIPPER_CLOSING))
            rules = [{**r, "closing": closing} if isinstance(r, dict) and r.get("closing") == "task" else r for r in rules]
        node = {**node, "rules": [without_later_defaults(r) for r in rules]}
    return node


def validate_section(node: dict[str, Any] | KeyposeSection) -> KeyposeSection:
    """Validate the section and its component nodes (rules, identifier, merge)."""
    from bikc.registry import KEYPOSE_RULES, MERGE_STRATEGIES, MODE_IDENTIFIERS, validate_dataclass

    section = node if isinstance(node, KeyposeSection) else validate_dataclass(KeyposeSection, node, "keyposes", "the keyposes section")
    for i, rule in enumerate(section.rules):
        KEYPOSE_RULES.validate(rule, where=f"keyposes.rules[{i}]")
    MODE_IDENTIFIERS.validate(section.identifier, where="keyposes.identifier")
    MERGE_STRATEGIES.validate(section.merge, where="keyposes.merge")
    return section
