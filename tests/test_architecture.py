"""The package's layering: no import cycle inside ``bikc/`` (module-level and function-level imports
both count; only ``if TYPE_CHECKING:`` blocks are exempt)."""

from __future__ import annotations

import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "bikc"


def _modules(pkg: Path) -> dict[str, Path]:
    out = {}
    for path in pkg.rglob("*.py"):
        parts = list(path.relative_to(pkg.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _type_checking_nodes(tree: ast.AST) -> set[int]:
    skip: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            skip.update(id(n) for stmt in node.body for n in ast.walk(stmt))
    return skip


def import_graph(pkg: Path = PKG) -> dict[str, set[str]]:
    """module -> the bikc modules it imports (a ``from pkg import name`` counts ``pkg.name`` when that is
    a module, else ``pkg``)."""
    mods = _modules(pkg)

    def resolve(name: str) -> str | None:
        while name and name not in mods:
            name = name.rpartition(".")[0]
        return name or None

    graph: dict[str, set[str]] = {}
    for mod, path in mods.items():
        tree = ast.parse(path.read_text(), filename=str(path))
        skip = _type_checking_nodes(tree)
        deps: set[str] = set()
        for node in ast.walk(tree):
            if id(node) in skip:
                continue
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = mod.split(".") if path.name == "__init__.py" else mod.split(".")[:-1]
                    base = base[: len(base) - node.level + 1]
                    origin = ".".join([*base, *([node.module] if node.module else [])])
                else:
                    origin = node.module or ""
                names = [f"{origin}.{a.name}" if f"{origin}.{a.name}" in mods else origin for a in node.names]
            else:
                continue
            deps.update(r for n in names if n.split(".")[0] == "bikc" and (r := resolve(n)) is not None)
        deps.discard(mod)
        graph[mod] = deps
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_cycle_finder_finds_a_cycle(tmp_path):
    pkg = tmp_path / "bikc"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "a.py").write_text("def f():\n    from bikc.sub import b\n")  # a function-level import counts
    (pkg / "sub" / "b.py").write_text("from .. import c\n")
    (pkg / "c.py").write_text("import bikc.a\nfrom typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import bikc.d\n")
    (pkg / "d.py").write_text("import bikc.c\n")  # c -> d only under TYPE_CHECKING: not a cycle
    graph = import_graph(pkg)
    assert graph["bikc.sub.b"] == {"bikc.c"} and "bikc.d" not in graph["bikc.c"]
    assert cycles(graph) == [["bikc.a", "bikc.c", "bikc.sub.b"]]


def test_bikc_has_no_import_cycle():
    graph = import_graph()
    assert len(graph) > 50 and "bikc.registry" in graph
    found = cycles(graph)
    detail = "; ".join(" <-> ".join(c) for c in found)
    assert not found, f"import cycles inside bikc/: {detail}"


def test_the_registry_imports_no_component():
    graph = import_graph()
    assert graph["bikc.registry"] <= {"bikc.errors"}, graph["bikc.registry"]
    for low in ("bikc.envs.runner", "bikc.data.record", "bikc.data.shards", "bikc.config"):
        assert "bikc.builtins" not in graph[low], low


def test_components_declare_what_they_need():
    """Encoders say which cameras they read, tasks carry their expert (a plugin task without one gets a
    clear error), checkpoints name their level."""
    import numpy as np
    import pytest

    from bikc.envs.aloha import AlohaTask
    from bikc.errors import BikcError
    from bikc.models.levels import LEVELS, checkpoint_level
    from bikc.plugins import load_builtins
    from bikc.registry import ENCODERS, TASKS

    load_builtins()
    state, resnet = ENCODERS.validate({"name": "state"}), ENCODERS.validate({"name": "resnet18"})
    assert state[0].cls.cameras(state[1], ["top", "angle"]) == []  # a low-dim encoder decodes no frame
    assert resnet[0].cls.cameras(resnet[1], ["top", "angle"]) == ["top", "angle"]
    for name in ("transfer_cube", "insertion"):
        assert TASKS.get(name).cls.expert_plan is not AlohaTask.expert_plan

    class NoExpert(AlohaTask):
        name = "no_expert"

    with pytest.raises(BikcError, match="no scripted expert.*data.path"):
        NoExpert.expert_plan(np.zeros(7), [], None, 0.0)
    assert set(LEVELS) == {"keypose_predictor", "trajectory"}
    assert checkpoint_level({"hyper_parameters": {"level": "trajectory"}, "state_dict": {"mode_head.0.weight": 0}}) == "trajectory"
    # checkpoints written before the level was recorded: told apart by the mode head
    assert checkpoint_level({"hyper_parameters": {}, "state_dict": {"mode_head.0.weight": 0}}) == "keypose_predictor"
    assert checkpoint_level({"hyper_parameters": {}, "state_dict": {"head.net.w": 0}}) == "trajectory"
