"""The package's import graph: no cycles, and the layers import only downwards.

Every ``import`` of every module counts, also those inside functions (a lazy import is still a
dependency).  The layers, from the bottom: the shared base (earth, quaternion, streams, messages,
schema, contract, ...), the sensors, the profile, the pipeline; a sensor never imports the
profile, the pipeline or the dataset modules, and the core never names a sensor module.
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "imusim"


def _module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def import_graph() -> dict[str, set[str]]:
    """``{module: modules of the package it imports}`` from the source files' syntax trees."""
    modules = {_module_name(p): p for p in PACKAGE.rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        deps: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join([*anchor, base] if base else anchor)
                # ``from . import earth`` imports the module earth; ``from .x import y`` the
                # module x (y being a name in it)
                subs = [f"{base}.{a.name}" for a in node.names if f"{base}.{a.name}" in modules]
                targets = subs if len(subs) == len(node.names) else [base, *subs]
            else:
                continue
            # A module's parent packages run before it whatever it imports: no edge to them.
            deps.update(
                t for t in targets if t in modules and t != name and not name.startswith(t + ".")
            )
        graph[name] = deps
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_cycle_finder_finds_a_planted_cycle():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert cycles(graph) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_the_package_has_no_import_cycle():
    graph = import_graph()
    assert "imusim.sensors.gnss" in graph and "imusim.profile.model" in graph  # the walk saw them
    assert cycles(graph) == []


def test_sensors_never_import_the_layers_above_them():
    above = {
        "imusim.profile",
        "imusim.profile.model",
        "imusim.profile.read",
        "imusim.pipeline",
        "imusim.dataset",
        "imusim.dataset.arrays",
        "imusim.dataset.check",
        "imusim.dataset.read",
        "imusim.dataset.table_writer",
        "imusim.dataset.writer",
        "imusim.cli",
    }
    for name, deps in import_graph().items():
        if name.startswith("imusim.sensors"):
            assert not deps & above, f"{name} imports {sorted(deps & above)}"


def test_the_core_never_names_a_sensor_module():
    core = {
        "imusim.profile.model",
        "imusim.profile.read",
        "imusim.pipeline",
        "imusim.dataset.writer",
        "imusim.dataset.table_writer",
        "imusim.dataset.read",
        "imusim.dataset.check",
        "imusim.dataset.arrays",
    }
    for name, deps in import_graph().items():
        if name in core:
            named = sorted(d for d in deps if d.startswith("imusim.sensors."))
            # base (the Plugin protocol), noise (the error parameters in SI, read from a
            # manifest) and clock (the clock every sensor block may have) are the sensor
            # layer's shared modules, not a sensor.
            shared = {"imusim.sensors.base", "imusim.sensors.noise", "imusim.sensors.clock"}
            assert named == [] or set(named) <= shared, f"{name}: {named}"
