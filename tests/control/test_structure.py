"""The control core's module structure: each block declares its own config section, the
configuration only nests them and imports no sliding-mode controller (import circles and file
sizes are checked for every package in tests/unit/test_layers.py).

Imports are read from the source (lazy ones included; those under ``if TYPE_CHECKING:``
are for type checkers only and left out), so a circle hidden in a function body is found.
"""

from __future__ import annotations

import ast
import dataclasses
import typing
from pathlib import Path

from autopilot.control.config import ControlConfig

ROOT = Path(__file__).resolve().parents[2]
CONTROL = ROOT / "autopilot" / "control"


def _type_checking_only(node: ast.If) -> bool:
    t = node.test
    return (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or (
        isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING"
    )


def control_imports(path: Path) -> set[str]:
    """The ``autopilot.control`` modules one file imports at run time."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    skip = {
        id(n)
        for node in ast.walk(tree)
        if isinstance(node, ast.If) and _type_checking_only(node)
        for n in ast.walk(node)
    }
    found: set[str] = set()
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.add(node.module)
            found |= {f"{node.module}.{a.name}" for a in node.names}
    return {m.split(".")[2] for m in found if m.startswith("autopilot.control.")}


def import_graph() -> dict[str, set[str]]:
    modules = {p.stem: p for p in CONTROL.glob("*.py") if p.stem != "__init__"}
    return {m: control_imports(p) & modules.keys() - {m} for m, p in modules.items()}


def reachable(graph: dict[str, set[str]], start: str) -> set[str]:
    """Every module ``start`` imports at run time, directly or through others."""
    seen: set[str] = set()
    todo = [start]
    while todo:
        for m in graph[todo.pop()] - seen:
            seen.add(m)
            todo.append(m)
    return seen


# The section of ``ControlConfig`` -> the module of the block that reads it and declares it.
SECTION_OWNERS = {
    "vehicle": "model",
    "identifier": "identifier",
    "surface": "surface",
    "law": "law",
    "governor": "governor",
    "observer": "observer",
    "smc_observer": "observer",
    "pid": "pid",
    "authority": "authority",
}


def test_configuration_imports_nothing_from_the_controllers() -> None:
    graph = import_graph()
    assert "controllers" in graph["factory"] and "config" in graph["controllers"]
    assert not reachable(graph, "config") & {"controllers", "factory", "config"}


def test_each_config_section_is_declared_by_the_block_that_reads_it() -> None:
    """A block's module declares its section and does not import the whole configuration, so
    what it depends on is what it imports."""
    hints = typing.get_type_hints(ControlConfig)
    owners = {
        f.name: hints[f.name].__module__.removeprefix("autopilot.control.")
        for f in dataclasses.fields(ControlConfig)
        if dataclasses.is_dataclass(hints[f.name])
    }
    assert owners == SECTION_OWNERS
    graph = import_graph()
    assert {m for m in set(SECTION_OWNERS.values()) if "config" in graph[m]} == set()
