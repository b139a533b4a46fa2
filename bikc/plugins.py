"""Filling the registries: the built-in components, plugin files, plugin modules and entry points.

Nothing here runs on ``import bikc``; the tools (and the processes they spawn) call it:

* :func:`load_builtins` imports bikc's own components, which register themselves;
* :func:`load_plugins` does that, then imports every ``*.py`` of the plugin folders (files starting with
  ``_`` skipped) by path as ``bikc_plugins.<stem>``, the modules a config lists under ``plugins``, and the
  installed packages exposing the entry-point group ``bikc.plugins``;
* :class:`PluginSet` is that step as a picklable value, handed to spawned workers (rollouts,
  recording), which start with empty registries.
"""

from __future__ import annotations

import importlib
import importlib.machinery
import importlib.metadata
import importlib.util
import sys
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

from bikc.errors import PluginError

ENTRY_POINT_GROUP = "bikc.plugins"
PLUGIN_PACKAGE = "bikc_plugins"
# The source checkout's own plugin folder (examples shipped with bikc), loaded by the tools when it exists.
REPO_PLUGINS = Path(__file__).resolve().parents[1] / "plugins"


def load_builtins() -> None:
    """Register bikc's own components (tasks, keypose rules, identifiers, encoders, networks, heads)."""
    import bikc.builtins  # noqa: F401


def plugin_dirs(configured: Iterable[str | Path] = ()) -> list[Path]:
    """The configured plugin folders (relative to the working directory), then the source checkout's
    own ``plugins/`` when there is one, each once."""
    dirs: list[Path] = []
    for d in [*map(Path, configured), *([REPO_PLUGINS] if REPO_PLUGINS.is_dir() else [])]:
        if d.resolve() not in {x.resolve() for x in dirs}:
            dirs.append(d)
    return dirs


def load_plugin_file(path: str | Path) -> str:
    """Import one plugin file by path as ``bikc_plugins.<stem>``; return the module name."""
    path = Path(path).resolve()
    modname = f"{PLUGIN_PACKAGE}.{path.stem}"
    loaded = sys.modules.get(modname)
    if loaded is not None and Path(getattr(loaded, "__file__", "") or "").resolve() == path:
        return modname  # already loaded from this very file
    if PLUGIN_PACKAGE not in sys.modules:
        pkg = importlib.util.module_from_spec(importlib.machinery.ModuleSpec(PLUGIN_PACKAGE, None, is_package=True))
        pkg.__path__ = []  # namespace for plugin modules; nothing is imported from it by path lookup
        sys.modules[PLUGIN_PACKAGE] = pkg
    spec = importlib.util.spec_from_file_location(modname, path)
    if spec is None or spec.loader is None:
        raise PluginError(f"plugin file {path} cannot be imported (not a Python source file?)")
    module = importlib.util.module_from_spec(spec)
    sys.modules[modname] = module
    try:
        spec.loader.exec_module(module)
    except Exception as err:  # noqa: BLE001 - any failure inside user code is reported with its file
        sys.modules.pop(modname, None)
        raise PluginError(f"plugin file {path} failed to import: {type(err).__name__}: {err}") from err
    return modname


def load_plugins(
    plugin_dirs: Iterable[str | Path] = (),
    modules: Iterable[str] = (),
    entry_points: bool = True,
) -> list[str]:
    """Load every plugin source; return the names of the modules loaded, in order.

    Order: ``plugin_dirs`` files (sorted, ``_*.py`` skipped), then ``modules``, then entry points of the
    group ``bikc.plugins``. Each failure is a PluginError naming the file, module or entry point.
    """
    load_builtins()
    loaded: list[str] = []
    for d in plugin_dirs:
        d = Path(d)
        if not d.is_dir():
            raise PluginError(f"plugin folder {d} (plugin_dirs in the config) does not exist: create it, or remove it "
                              f"from plugin_dirs")
        for path in sorted(d.glob("*.py")):
            if path.name.startswith("_"):
                continue
            loaded.append(load_plugin_file(path))
    for name in modules:
        try:
            importlib.import_module(name)
        except Exception as err:  # noqa: BLE001
            raise PluginError(
                f"plugin module '{name}' (listed under 'plugins' in the config) failed to import: "
                f"{type(err).__name__}: {err}"
            ) from err
        loaded.append(name)
    if entry_points:
        for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
            try:
                ep.load()
            except Exception as err:  # noqa: BLE001
                dist = getattr(getattr(ep, "dist", None), "name", "?")
                raise PluginError(
                    f"entry point '{ep.name} = {ep.value}' (group {ENTRY_POINT_GROUP}, package {dist}) "
                    f"failed to load: {type(err).__name__}: {err}"
                ) from err
            loaded.append(ep.value.split(":")[0])
    return loaded


@dataclass(frozen=True)
class PluginSet:
    """The plugin loading step as a picklable value: ``PluginSet(dirs, modules)()`` loads the built-ins
    and these plugins (what a spawned worker runs before it builds anything)."""

    dirs: tuple[str, ...] = ()
    modules: tuple[str, ...] = ()
    entry_points: bool = field(default=True)

    def __call__(self) -> list[str]:
        return load_plugins(self.dirs, self.modules, entry_points=self.entry_points)
