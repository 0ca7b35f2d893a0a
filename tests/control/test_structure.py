"""The control core's module structure: no import circle, no module over 600 lines.

Imports are read from the source (lazy ones included; those under ``if TYPE_CHECKING:``
are for type checkers only and left out), so a circle hidden in a function body is found.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
CONTROL = ROOT / "autopilot" / "control"
MAX_LINES = 600
# Over the limit: the declarations of every config section (their names are
# pinned), and the authority monitor (its response test, stop rule and speed check).
LONGER_ALLOWED = {"config.py", "authority.py"}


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


def find_circle(graph: dict[str, set[str]]) -> list[str]:
    """One import circle of ``graph`` (module -> imported modules), or [] when none."""
    state: dict[str, int] = {}  # 1 on the path, 2 done
    path: list[str] = []

    def visit(m: str) -> list[str]:
        state[m] = 1
        path.append(m)
        for n in sorted(graph.get(m, ())):
            if state.get(n) == 1:
                return [*path[path.index(n) :], n]
            if n not in state and (circle := visit(n)):
                return circle
        path.pop()
        state[m] = 2
        return []

    for m in sorted(graph):
        if m not in state and (circle := visit(m)):
            return circle
    return []


def test_control_modules_import_each_other_without_a_circle() -> None:
    graph = import_graph()
    assert "controllers" in graph["factory"] and "config" in graph["controllers"]
    assert find_circle(graph) == []


def test_configuration_imports_nothing_from_the_controllers() -> None:
    assert import_graph()["config"] <= {"authority", "types"}


def test_the_circle_check_finds_a_circle_through_several_modules() -> None:
    graph = {"config": {"types"}, "types": {"pid"}, "pid": {"config"}, "law": set()}
    assert find_circle(graph) == ["config", "types", "pid", "config"]


def test_no_control_module_is_over_600_lines() -> None:
    long = {
        p.name: n
        for p in CONTROL.glob("*.py")
        if (n := len(p.read_text(encoding="utf-8").splitlines())) > MAX_LINES
    }
    assert set(long) <= LONGER_ALLOWED, long
