"""The seams between modules: imports run one way (no cycle), and no module uses another's private name."""

from __future__ import annotations

import ast
from pathlib import Path

import networkx as nx

SRC = Path(__file__).resolve().parents[1] / "src"


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(SRC).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path):
    """(imported module, imported names) of every import statement in the file, wherever it stands."""
    package = _module_name(path) if path.name == "__init__.py" else _module_name(path).rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, ()
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(parts + ([base] if base else []))
            yield base, tuple(a.name for a in node.names)


def _graph() -> tuple[nx.DiGraph, set[str]]:
    files = {_module_name(p): p for p in SRC.rglob("*.py")}
    graph = nx.DiGraph()
    for name, path in files.items():
        graph.add_node(name)
        for module, names in _imports(path):  # ``from pkg import submodule`` depends on the submodule alone
            targets = [f"{module}.{n}" if f"{module}.{n}" in files else module for n in names] or [module]
            for target in targets:
                if target in files and target != name:
                    graph.add_edge(name, target)
    return graph, set(files)


def test_no_module_imports_another_modules_private_name():
    offences = []
    for path in SRC.rglob("*.py"):
        for module, names in _imports(path):
            if module.startswith("tablesim") and module != _module_name(path):
                offences += [f"{_module_name(path)} imports {module}.{n}" for n in names
                             if n.startswith("_") and not n.startswith("__")]
    assert offences == []


def test_the_import_graph_has_no_cycle():
    """Function-level imports count too: a lazy import that closes a cycle is still a cycle between modules.
    A package's ``__init__`` is not counted as importing its submodules' importers."""
    graph, _ = _graph()
    cycles = [c for c in nx.simple_cycles(graph) if len(c) > 1]
    assert sorted(cycles, key=len)[:5] == []
