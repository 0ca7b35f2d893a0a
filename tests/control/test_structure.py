"""The control core's module structure: its configuration imports no controller (import
circles and file sizes are checked for every package in tests/unit/test_layers.py).

Imports are read from the source (lazy ones included; those under ``if TYPE_CHECKING:``
are for type checkers only and left out), so a circle hidden in a function body is found.
"""

from __future__ import annotations

import ast
from pathlib import Path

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


def test_configuration_imports_nothing_from_the_controllers() -> None:
    graph = import_graph()
    assert "controllers" in graph["factory"] and "config" in graph["controllers"]
    assert graph["config"] <= {"authority", "types"}
