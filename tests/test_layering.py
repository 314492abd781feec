"""The import graph of the packages: no cycles, and every arrow points down.

Every import in the source counts, at module level or inside a function, since a lazy
import is a dependency all the same. The layers, top to bottom: the command line
(`rig.cli`, `rig.commands`), the public API (`rig` itself), the applications
(record, identify, control, diagnose, check, history, live, connect), the rigs
(driver, simulator), the shared ground (plant, interface, logio, records, ...), and
`firmware_protocol`, which knows nothing of rig.
"""

from __future__ import annotations

import ast
import collections
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

LIBRARY_ONLY = ("rig.commands", "rig.cli")


def _modules() -> dict[str, Path]:
    modules = {}
    for package in ("rig", "firmware_protocol"):
        for path in (ROOT / package).rglob("*.py"):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            modules[name] = path
    return modules


def import_graph() -> dict[str, set[str]]:
    """module -> the modules of this project it imports (``from pkg import submodule``
    counts as the submodule, not the package)."""
    modules = _modules()
    graph: dict[str, set[str]] = collections.defaultdict(set)

    def known(name: str) -> str | None:
        while name and name not in modules:
            name = name.rpartition(".")[0]
        return name or None

    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            targets = []
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                    base = ".".join(up + ([node.module] if node.module else []))
                for alias in node.names:
                    full = f"{base}.{alias.name}"
                    targets.append(full if full in modules else base)
            for target in targets:
                found = known(target)
                if found and found != name:
                    graph[name].add(found)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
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


def _under(module: str, *prefixes: str) -> bool:
    return any(module == p or module.startswith(p + ".") for p in prefixes)


def test_the_graph_sees_lazy_and_relative_imports():
    graph = import_graph()
    assert "rig.logio" in graph["rig.records"]  # imported inside load_record
    assert "rig.plant" in graph["rig.control.design"]
    assert "rig.diagnose.catalogue" in graph["rig.diagnose.workflow"]  # from rig.diagnose import catalogue


def test_there_are_no_import_cycles():
    assert _cycles(import_graph()) == []


def test_library_packages_never_import_the_command_line():
    wrong = [
        f"{a} -> {b}"
        for a, targets in import_graph().items()
        if not _under(a, *LIBRARY_ONLY)
        for b in targets
        if _under(b, *LIBRARY_ONLY)
    ]
    assert wrong == []


def test_the_simulator_does_not_import_the_driver_nor_the_driver_the_application():
    graph = import_graph()
    wrong = [f"{a} -> {b}" for a, targets in graph.items() if _under(a, "rig.sim") for b in targets if _under(b, "rig.driver")]
    applications = ("rig.configuration", "rig.control", "rig.record", "rig.identify", "rig.diagnose", "rig.sim", "rig.connect")
    wrong += [f"{a} -> {b}" for a, targets in graph.items() if _under(a, "rig.driver") for b in targets if _under(b, *applications)]
    assert wrong == []


def test_the_protocol_package_knows_nothing_of_rig():
    graph = import_graph()
    wrong = [f"{a} -> {b}" for a, targets in graph.items() if _under(a, "firmware_protocol") for b in targets if _under(b, "rig")]
    assert wrong == []


def test_only_the_command_line_imports_the_public_api_module():
    """`rig/__init__.py` (the notebook API) sits above the library: nothing below imports
    names from it (``from rig import plant`` imports the submodule and is fine)."""
    graph = import_graph()
    wrong = [f"{a} -> rig" for a, targets in graph.items() if "rig" in targets and not _under(a, *LIBRARY_ONLY) and a != "rig"]
    assert wrong == []
