"""Flat, typed decorator registries (one per kind of component).

Every entry pairs a class with a dataclass config. ``Registry.build(node, **runtime)`` validates a YAML
node (a mapping with a ``name`` key and the component's fields) against that dataclass and constructs
``cls(cfg, **runtime)``. Every failure a user can cause is a :class:`~bikc.errors.BikcError` with one
clear message.

Filling the registries (the built-in components, plugin files, modules and entry points) is
:mod:`bikc.plugins`' job; this module imports no component.
"""

from __future__ import annotations

import dataclasses
import difflib
import sys
import types
import typing
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any, TypeVar

from omegaconf import MISSING, DictConfig, ListConfig, OmegaConf
from omegaconf.errors import ConfigKeyError, MissingMandatoryValue, OmegaConfBaseException

from bikc.errors import ConfigError, RegistryError

T = TypeVar("T")


def did_you_mean(word: str, choices: Iterable[str]) -> str:
    """A ``"; did you mean 'x'?"`` fragment for the closest choice, or ``""`` when none is close."""
    close = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.6)
    return f"; did you mean '{close[0]}'?" if close else ""


def _type_name(tp: Any) -> str:
    if isinstance(tp, type):
        return tp.__name__
    return str(tp).replace("typing.", "")


def _resolved_fields(cls: type) -> dict[str, tuple[dataclasses.Field, Any]]:
    hints = typing.get_type_hints(cls)
    return {f.name: (f, hints.get(f.name, f.type)) for f in dataclasses.fields(cls)}


def _nested_dataclass(tp: Any) -> type | None:
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return tp
    # Optional[SomeDataclass]
    args = [a for a in typing.get_args(tp) if a is not type(None)]
    if typing.get_origin(tp) in (typing.Union, types.UnionType) and len(args) == 1:
        return _nested_dataclass(args[0])
    return None


def join_key(where: str, key: str) -> str:
    return f"{where}.{key}" if where else key


def check_keys(cls: type, node: Mapping, where: str, what: str) -> None:
    """Raise a ConfigError for the first key of ``node`` that ``cls`` (a dataclass) does not have."""
    fields = _resolved_fields(cls)
    for key, value in node.items():
        if key not in fields:
            raise ConfigError(
                f"unknown key '{join_key(where, str(key))}' for {what}{did_you_mean(str(key), fields)} "
                f"(valid keys{' of ' + where if where else ''}: {', '.join(fields)})"
            )
        sub = _nested_dataclass(fields[key][1])
        if sub is not None and isinstance(value, Mapping | DictConfig):
            check_keys(sub, value, join_key(where, key), what)


def _leaf_type(cls: type, dotted: str) -> Any:
    """The annotated type of the field at ``dotted`` inside the dataclass ``cls`` (None if unknown)."""
    tp: Any = cls
    for part in dotted.split("."):
        sub = _nested_dataclass(tp)
        if sub is None:
            return None
        fields = _resolved_fields(sub)
        part = part.split("[")[0]
        if part not in fields:
            return None
        tp = fields[part][1]
    return tp


def validate_dataclass(cls: type[T], node: Mapping | DictConfig | None, where: str, what: str) -> T:
    """Merge ``node`` into the dataclass ``cls`` and return an instance; every failure is one ConfigError.

    ``where`` is the dotted path of the node in the whole config (for messages), ``what`` names the
    component (``"head 'consistency'"``).
    """
    if node is None:
        node = {}
    if not isinstance(node, Mapping | DictConfig):
        raise ConfigError(
            f"{where or 'config'}: expected a mapping of settings for {what}, got {type(node).__name__} {node!r}"
        )
    check_keys(cls, node, where, what)
    try:
        schema = OmegaConf.structured(cls)
        merged = OmegaConf.merge(schema, node)
        obj = OmegaConf.to_object(merged)
    except MissingMandatoryValue as err:
        key = join_key(where, getattr(err, "full_key", None) or "?")
        raise ConfigError(f"required setting '{key}' missing for {what}; set it in the YAML or as {key}=...") from None
    except ConfigKeyError as err:  # pragma: no cover - check_keys catches these first
        raise ConfigError(f"{where or 'config'}: {getattr(err, 'msg', err)} ({what})") from None
    except OmegaConfBaseException as err:
        key = getattr(err, "full_key", None) or ""
        tp = _leaf_type(cls, key) if key else None
        expected = f" (expected {_type_name(tp)})" if tp is not None else ""
        value = getattr(err, "value", None)
        detail = str(getattr(err, "msg", err)).splitlines()[0]
        raise ConfigError(f"invalid value {value!r} for '{join_key(where, key)}' of {what}{expected}: {detail}") from None
    except (ValueError, TypeError) as err:  # cross-field checks in __post_init__
        raise ConfigError(f"{what}{' at ' + where if where else ''}: {err}") from None
    return obj  # type: ignore[return-value]


def to_container(node: Any) -> Any:
    """Plain Python containers (dicts, lists, scalars) from an OmegaConf node or a dataclass."""
    if isinstance(node, DictConfig | ListConfig):
        return OmegaConf.to_container(node, resolve=True)
    if dataclasses.is_dataclass(node) and not isinstance(node, type):
        return dataclasses.asdict(node)
    return node


@dataclass(frozen=True)
class Entry:
    """One registered component: its name, class, dataclass config and the module that registered it."""

    name: str
    cls: type
    config: type
    module: str

    def defaults(self) -> dict[str, Any]:
        """Field name -> (type name, default or ``MISSING``), for listings."""
        out: dict[str, Any] = {}
        for name, (f, tp) in _resolved_fields(self.config).items():
            if f.default is not dataclasses.MISSING:
                default = f.default
            elif f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
                default = f.default_factory()  # type: ignore[misc]
            else:
                default = MISSING
            if dataclasses.is_dataclass(default):
                default = dataclasses.asdict(default)
            out[name] = (_type_name(tp), default)
        return out


class Registry:
    """A flat registry of one kind of component (``HEADS``, ``ENCODERS``, ...).

    >>> @HEADS.register("my_head", config=MyHeadConfig)
    ... class MyHead(nn.Module): ...
    """

    def __init__(self, kind: str) -> None:
        self.kind = kind  # singular noun used in messages: "head", "encoder", ...
        self._entries: dict[str, Entry] = {}

    # -- registration -------------------------------------------------------------------------
    def register(self, name: str, config: type | None = None) -> Callable[[type[T]], type[T]]:
        """Class decorator: register ``cls`` under ``name`` with its dataclass ``config``.

        ``config`` defaults to a nested dataclass named ``Config`` on the class. The decorator returns
        the class unchanged.
        """
        if not isinstance(name, str) or not name:
            raise RegistryError(f"{self.kind} names must be non-empty strings, got {name!r}")

        def deco(cls: type[T]) -> type[T]:
            cfg = config if config is not None else getattr(cls, "Config", None)
            module = getattr(cls, "__module__", "?")
            origin = _module_origin(module)
            if cfg is None or not (isinstance(cfg, type) and dataclasses.is_dataclass(cfg)):
                raise RegistryError(
                    f"{self.kind} '{name}' ({cls.__qualname__} in {origin}) has no dataclass config: "
                    f"pass config=<a @dataclass> to register() or define a nested @dataclass named Config"
                )
            if "name" in {f.name for f in dataclasses.fields(cfg)}:
                raise RegistryError(
                    f"{self.kind} '{name}' ({origin}): its config may not have a field called 'name' "
                    f"(the registry uses it to pick the class)"
                )
            old = self._entries.get(name)
            if old is not None and not (old.module == module and old.cls.__qualname__ == cls.__qualname__):
                raise RegistryError(
                    f"{self.kind} '{name}' is registered twice: by {_module_origin(old.module)} and by {origin}; "
                    f"rename one of them"
                )
            self._entries[name] = Entry(name=name, cls=cls, config=cfg, module=module)
            return cls

        return deco

    # -- lookup -------------------------------------------------------------------------------
    def names(self) -> list[str]:
        return sorted(self._entries)

    def __contains__(self, name: object) -> bool:
        return name in self._entries

    def __len__(self) -> int:
        return len(self._entries)

    def entries(self) -> list[Entry]:
        return [self._entries[n] for n in self.names()]

    def get(self, name: str, where: str = "") -> Entry:
        try:
            return self._entries[name]
        except (KeyError, TypeError):
            known = ", ".join(self.names()) or "(none registered: in a new process, call bikc.plugins.load_builtins() or load_plugins() first)"
            prefix = f"{where}: " if where else ""
            raise RegistryError(
                f"{prefix}unknown {self.kind} '{name}'{did_you_mean(str(name), self._entries)} "
                f"(known {self.kind}s: {known})"
            ) from None

    # -- validation and construction ----------------------------------------------------------
    def split(self, node: Mapping | DictConfig, where: str) -> tuple[str, dict[str, Any]]:
        """``{name: x, **fields}`` -> ``("x", fields)``, with clear errors for a malformed node."""
        if isinstance(node, str):
            return node, {}
        if not isinstance(node, Mapping | DictConfig):
            raise ConfigError(
                f"{where}: expected a {self.kind} node like {{name: <{self.kind}>, ...}}, got {node!r}"
            )
        data = dict(to_container(node)) if isinstance(node, DictConfig) else dict(node)
        if "name" not in data:
            raise ConfigError(
                f"{where}: a {self.kind} node needs a 'name' key (known {self.kind}s: {', '.join(self.names())})"
            )
        name = data.pop("name")
        return name, data

    def validate(self, node: Mapping | DictConfig | str, where: str = "") -> tuple[Entry, Any]:
        """Check ``node`` against the named entry's dataclass; return (entry, config instance)."""
        where = where or self.kind
        name, fields = self.split(node, where)
        entry = self.get(name, where=f"{where}.name")
        cfg = validate_dataclass(entry.config, fields, where, f"{self.kind} '{name}'")
        return entry, cfg

    def build(self, node: Mapping | DictConfig | str, where: str = "", **runtime: Any) -> Any:
        """Validate ``node`` and construct ``cls(cfg, **runtime)``."""
        entry, cfg = self.validate(node, where)
        return entry.cls(cfg, **runtime)

    def __repr__(self) -> str:
        return f"Registry({self.kind!r}, {self.names()})"


def _module_origin(module: str) -> str:
    mod = sys.modules.get(module)
    path = getattr(mod, "__file__", None)
    return f"module {module} ({path})" if path else f"module {module}"


# One flat registry per kind. Keys of REGISTRIES are the plural nouns used in listings.
ENCODERS = Registry("encoder")
NETWORKS = Registry("network")
HEADS = Registry("head")
MODE_IDENTIFIERS = Registry("mode identifier")
KEYPOSE_RULES = Registry("keypose rule")
MERGE_STRATEGIES = Registry("merge strategy")
TASKS = Registry("task")



def task_default(task: str | None, attribute: str, default: Any) -> Any:
    """A registered task class's own choice for a ``<setting>: task`` config value (its class attribute
    ``attribute``), or ``default`` for no task or a task that names none. The built-ins must be loaded."""
    if not task:
        return default
    return getattr(TASKS.get(task, where="task.name").cls, attribute, default)


REGISTRIES: dict[str, Registry] = {
    "encoders": ENCODERS,
    "networks": NETWORKS,
    "heads": HEADS,
    "mode_identifiers": MODE_IDENTIFIERS,
    "keypose_rules": KEYPOSE_RULES,
    "merge_strategies": MERGE_STRATEGIES,
    "tasks": TASKS,
}


def describe(registries: Mapping[str, Registry] | None = None) -> str:
    """A human-readable listing of every registered component with its config fields and defaults."""
    registries = REGISTRIES if registries is None else registries
    lines: list[str] = []
    for plural, reg in registries.items():
        lines.append(f"{plural} ({len(reg)}):")
        if not len(reg):
            lines.append("  (none registered yet)")
        for entry in reg.entries():
            doc = (entry.cls.__doc__ or "").strip().splitlines()
            lines.append(f"  {entry.name}  [{entry.cls.__module__}.{entry.cls.__qualname__}]")
            if doc:
                lines.append(f"      {doc[0]}")
            for field, (tp, default) in entry.defaults().items():
                shown = "<required>" if default is MISSING else repr(default)
                lines.append(f"      {field}: {tp} = {shown}")
        lines.append("")
    return "\n".join(lines).rstrip() + "\n"
