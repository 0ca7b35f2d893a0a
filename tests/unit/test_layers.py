"""The packages import downward only, and ``autopilot run`` loads nothing it does not fly with.

Layers, bottom to top: ``auv_common`` (shared pieces) -> ``autopilot`` (onboard runtime)
-> ``sitl`` (vehicle simulator) -> ``auv_lab`` (offline lab). A module may import its own
package and any package below it, except that the simulator imports nothing of the service
(it talks to it over MAVLink only; what both sides need, the MAVLink wire among it, is in
``auv_common``). The control core (``autopilot.control``) is pure: it
imports neither I/O nor asyncio nor pymavlink. No source file is over 600 lines and no
modules import each other in a circle (lazy imports inside functions count); the files and
circles that exist are listed below, each can only shrink, and the lists too.
"""

from __future__ import annotations

import ast
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from auv_lab.processes import free_udp_port

ROOT = Path(__file__).resolve().parents[2]
LAYERS = ("auv_common", "autopilot", "sitl", "auv_lab")
# What a vehicle computer never needs: the simulator, the lab, plotting and campaigns.
# Layers below a package that it must not import all the same.
SKIPPED_LAYERS = {"sitl": ("autopilot",)}
NOT_ONBOARD = ("sitl", "auv_lab", "matplotlib", "dask", "distributed", "tests", "bench")
CONTROL_CORE_FORBIDDEN = ("asyncio", "socket", "pymavlink", "select", "selectors", "serial")
SOURCE_DIRS = (*LAYERS, "bench", "tests")  # every Python file of the repository
MAX_LINES = 600
# The service builds the parts, runs the TaskGroup and orders the tick; the rest of what a
# tick does lives in the parts that own it (autopilot.pilot, autopilot.live, ...).
SERVICE_MAX_LINES = 400
# Files over MAX_LINES and the line count each may not exceed: split one and its line goes.
OVERSIZE_CEILINGS: dict[str, int] = {}  # none today: no file is over MAX_LINES
# Import circles (strongly connected modules) that exist; each may lose modules, none gain.
ALLOWED_CIRCLES = (
    frozenset({"autopilot.cli", "autopilot.identify.command"}),  # _print_problems, lazily
    frozenset({"auv_lab.ardusub", "auv_lab.experiment"}),  # RunPaths, Progress, lazily
)  # fmt: skip


def imported_packages(path: Path) -> list[tuple[int, str]]:
    """(line, module) for every absolute import in one source file, lazy ones included."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    found: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.append((node.lineno, node.module))
    return found


def upward_imports(package: str) -> list[str]:
    rank = LAYERS.index(package)
    forbidden = (*LAYERS[rank + 1 :], *SKIPPED_LAYERS.get(package, ()), "tests", "bench")
    bad = []
    for path in sorted((ROOT / package).rglob("*.py")):
        for line, module in imported_packages(path):
            top = module.split(".")[0]
            if top in forbidden:
                bad.append(f"{path.relative_to(ROOT)}:{line} imports {module}")
    return bad


@pytest.mark.parametrize("package", LAYERS)
def test_package_imports_only_its_own_layer_or_below(package: str) -> None:
    assert upward_imports(package) == []


def test_the_check_sees_an_upward_import(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The scanner is not vacuous: a planted upward import is reported with its line."""
    fake = tmp_path / "auv_common"
    fake.mkdir()
    (fake / "bad.py").write_text("import math\n\ndef f():\n    from sitl.plant import Plant\n")
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    assert upward_imports("auv_common") == ["auv_common/bad.py:4 imports sitl.plant"]


def test_the_check_sees_the_simulator_import_the_service(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The simulator may import auv_common but not autopilot, though autopilot is below it:
    a planted import of the service's code is reported, the shared one is not."""
    fake = tmp_path / "sitl" / "handlers"
    fake.mkdir(parents=True)
    (fake / "h.py").write_text(
        "from auv_common.wire import param_id_text\nfrom autopilot.vehicle_params import x\n"
    )
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    assert upward_imports("sitl") == ["sitl/handlers/h.py:2 imports autopilot.vehicle_params"]


def test_control_core_does_no_io() -> None:
    bad = [
        f"{path.relative_to(ROOT)}:{line} imports {module}"
        for path in sorted((ROOT / "autopilot" / "control").rglob("*.py"))
        for line, module in imported_packages(path)
        if module.split(".")[0] in CONTROL_CORE_FORBIDDEN
    ]
    assert bad == []


@pytest.mark.e2e
@pytest.mark.timeout(60)
def test_autopilot_run_loads_no_simulator_lab_plot_or_campaign_module(tmp_path: Path) -> None:
    """Start the real service (no vehicle needed), stop it, and list what it had imported."""
    out = tmp_path / "modules.json"
    port = free_udp_port()
    code = (
        "import atexit, json, sys\n"
        f"atexit.register(lambda: open({str(out)!r}, 'w').write(json.dumps(sorted(sys.modules))))\n"
        "from autopilot.cli import main\n"
        f"sys.exit(main(['run', '--connect', 'udpout:127.0.0.1:{port}',"
        f" '--record', {str(tmp_path / 'rec.jsonl')!r}]))\n"
    )
    env = {**os.environ, "PYTHONPATH": ""}
    proc = subprocess.Popen(
        [sys.executable, "-c", code], cwd=tmp_path, env=env,
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not (tmp_path / "rec.jsonl").exists():
            assert proc.poll() is None, proc.stdout.read() if proc.stdout else ""
            time.sleep(0.05)
        time.sleep(0.5)  # a few ticks: whatever the running service imports lazily is loaded
        proc.send_signal(signal.SIGTERM)
        output, _ = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    assert proc.returncode == 0, output
    modules = json.loads(out.read_text())
    assert "autopilot.service" in modules and "autopilot.control.controllers" in modules
    loaded = sorted(m for m in modules if m.split(".")[0] in NOT_ONBOARD)
    assert loaded == []


def source_files(root: Path) -> list[Path]:
    return sorted(p for d in SOURCE_DIRS for p in (root / d).rglob("*.py"))


def oversize_files(root: Path) -> dict[str, int]:
    """Every source file over MAX_LINES, with its line count."""
    sizes = {
        str(p.relative_to(root)): len(p.read_text(encoding="utf-8").splitlines())
        for p in source_files(root)
    }
    return {path: n for path, n in sizes.items() if n > MAX_LINES}


def test_no_source_file_grows_past_600_lines_and_the_list_of_larger_ones_only_shrinks() -> None:
    found = oversize_files(ROOT)
    grown = {p: n for p, n in found.items() if n > OVERSIZE_CEILINGS.get(p, MAX_LINES)}
    assert grown == {}, f"over {MAX_LINES} lines or past its ceiling: {grown}"
    gone = sorted(set(OVERSIZE_CEILINGS) - set(found))
    assert gone == [], f"now within {MAX_LINES} lines: remove from OVERSIZE_CEILINGS: {gone}"


def test_the_service_stays_a_thin_adapter_of_at_most_400_lines() -> None:
    n = len((ROOT / "autopilot" / "service.py").read_text(encoding="utf-8").splitlines())
    assert n <= SERVICE_MAX_LINES, f"autopilot/service.py: {n} lines > {SERVICE_MAX_LINES}"


# The classes handed the whole ServiceConfig: the service (it builds the parts), the owner
# of the live configuration, and the fin-check command's session. Every part the service
# builds is handed its own section.
WHOLE_CONFIG_OWNERS = {
    "autopilot/service.py:Service", "autopilot/live.py:LiveSettings",
    "autopilot/fincheck.py:_Session",
}  # fmt: skip


def whole_config_classes(root: Path) -> set[str]:
    """``path:Class`` for every class under ``autopilot/`` whose ``__init__`` takes a
    parameter annotated ``ServiceConfig``."""
    found = set()
    for path in sorted((root / "autopilot").rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for cls in (n for n in ast.walk(tree) if isinstance(n, ast.ClassDef)):
            for fn in cls.body:
                if isinstance(fn, ast.FunctionDef) and fn.name == "__init__":
                    args = [*fn.args.args, *fn.args.kwonlyargs]
                    notes = [ast.unparse(a.annotation) for a in args if a.annotation]
                    if any("ServiceConfig" in note for note in notes):
                        found.add(f"{path.relative_to(root)}:{cls.name}")
    return found


def test_each_part_is_handed_its_own_config_section_not_the_whole(tmp_path: Path) -> None:
    assert whole_config_classes(ROOT) == WHOLE_CONFIG_OWNERS
    planted = tmp_path / "autopilot" / "part.py"  # the scan is not vacuous
    planted.parent.mkdir()
    planted.write_text("class Part:\n    def __init__(self, link, cfg: ServiceConfig): ...\n")
    assert whole_config_classes(tmp_path) == {"autopilot/part.py:Part"}


def _module_name(root: Path, path: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _runtime_imports(tree: ast.AST) -> list[ast.Import | ast.ImportFrom]:
    """The imports a module runs, at the top or inside functions (not under TYPE_CHECKING)."""
    found: list[ast.Import | ast.ImportFrom] = []

    def visit(node: ast.AST) -> None:
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            for child in node.orelse:
                visit(child)
            return
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            found.append(node)
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(tree)
    return found


def import_graph(root: Path) -> dict[str, set[str]]:
    """Module -> the repository's modules it imports (a name imported from a package that
    is one of its submodules counts as that submodule)."""
    paths = {_module_name(root, p): p for p in source_files(root)}
    graph: dict[str, set[str]] = {}
    for name, path in paths.items():
        package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
        targets: list[str] = []
        for node in _runtime_imports(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                targets += [alias.name for alias in node.names]
                continue
            base = node.module or ""
            if node.level:
                up = package[: len(package) - (node.level - 1)]
                base = ".".join([*up, *([node.module] if node.module else [])])
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                targets.append(sub if sub in paths else base)
        edges = set()
        for target in targets:
            while target and target not in paths:
                target = target.rpartition(".")[0]
            if target and target != name:
                edges.add(target)
        graph[name] = edges
    return graph


def import_circles(graph: dict[str, set[str]]) -> list[frozenset[str]]:
    """The strongly connected groups of two or more modules (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    circles: list[frozenset[str]] = []
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            node, edges = work[-1]
            nxt = next(edges, None)
            if nxt is not None:
                if nxt not in index:
                    index[nxt] = low[nxt] = len(index)
                    stack.append(nxt)
                    on_stack.add(nxt)
                    work.append((nxt, iter(sorted(graph.get(nxt, ())))))
                elif nxt in on_stack:
                    low[node] = min(low[node], index[nxt])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                group = set()
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    group.add(member)
                    if member == node:
                        break
                if len(group) > 1:
                    circles.append(frozenset(group))
    return circles


def test_no_new_import_circle_and_the_allowed_ones_only_shrink() -> None:
    circles = import_circles(import_graph(ROOT))
    new = [sorted(c) for c in circles if not any(c <= allowed for allowed in ALLOWED_CIRCLES)]
    assert new == [], f"modules importing each other in a circle: {new}"
    gone = [sorted(a) for a in ALLOWED_CIRCLES if not any(c <= a for c in circles)]
    assert gone == [], f"no longer a circle: remove from ALLOWED_CIRCLES: {gone}"
    shrunk = [sorted(a - c) for a in ALLOWED_CIRCLES for c in circles if c <= a and c != a]
    assert shrunk == [], f"no longer in a circle: remove from ALLOWED_CIRCLES: {shrunk}"


def test_the_circle_check_sees_a_lazy_import_circle_and_the_size_check_a_long_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The scanners are not vacuous: a circle closed by an import inside a function, through
    a package's relative import, is found; a planted 601-line file is reported."""
    pkg = tmp_path / "auv_common"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("from .b import g\n")
    (pkg / "a.py").write_text("def f():\n    from auv_common.sub import b\n")
    (pkg / "sub" / "b.py").write_text("from .. import a\n\ndef g():\n    pass\n")
    (pkg / "typed.py").write_text(
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from auv_common import a\n"
    )
    (pkg / "long.py").write_text("x = 1\n" * (MAX_LINES + 1))
    monkeypatch.setattr(sys.modules[__name__], "SOURCE_DIRS", ("auv_common",))
    circles = import_circles(import_graph(tmp_path))
    assert circles == [frozenset({"auv_common.a", "auv_common.sub.b"})]
    assert oversize_files(tmp_path) == {"auv_common/long.py": MAX_LINES + 1}
