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


#: Packages whose import is slow or optional: only these (and tablesim modules that load them at import) may be
#: imported inside a function, so that ``import tablesim.X`` stays cheap where X does not need them.
HEAVY = ("mujoco", "torch", "albumentations", "ray", "gymnasium", "OpenGL", "matplotlib", "rerun", "mcap", "mcap_ros2",
         "rclpy", "rosidl_runtime_py", "message_filters", "h5py", "imageio_ffmpeg", "stable_baselines3", "coacd",
         "fast_simplification")
#: Files whose function-level imports are their point: the console scripts load only the chosen command's
#: modules; the env registration waits for Gymnasium; package files resolve attributes on first use (PEP 562).
LAZY_BY_DESIGN = ("tablesim/cli.py", "tablesim/learn/cli.py", "tablesim/_gym.py", "tablesim/perception/__init__.py",
                  "tablesim/envs/__init__.py")


def _top_level_imports(path: Path):
    package = _module_name(path) if path.name == "__init__.py" else _module_name(path).rpartition(".")[0]
    tree = ast.parse(path.read_text())
    for node in tree.body:
        if isinstance(node, ast.Import | ast.ImportFrom):
            yield from _import_targets(node, package)


def _import_targets(node, package: str):
    if isinstance(node, ast.Import):
        for alias in node.names:
            yield alias.name, ()
    else:
        base = node.module or ""
        if node.level:
            parts = package.split(".")[: len(package.split(".")) - node.level + 1]
            base = ".".join(parts + ([base] if base else []))
        yield base, tuple(a.name for a in node.names)


def _function_level_imports(path: Path):
    """(line, module, names) of the import statements inside functions or classes."""
    package = _module_name(path) if path.name == "__init__.py" else _module_name(path).rpartition(".")[0]
    tree = ast.parse(path.read_text())
    top = {id(n) for n in tree.body}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import | ast.ImportFrom) and id(node) not in top:
            for module, names in _import_targets(node, package):
                yield node.lineno, module, names


def _heavy_modules() -> set[str]:
    """tablesim modules that load a HEAVY package when imported (directly or through other tablesim modules)."""
    files = {_module_name(p): p for p in SRC.rglob("*.py")}
    deps = {}
    for name, path in files.items():
        deps[name] = set()
        for module, names in _top_level_imports(path):
            deps[name] |= {f"{module}.{n}" if f"{module}.{n}" in files else module for n in names} or {module}
    heavy = {n for n, d in deps.items() if any(m.split(".")[0] in HEAVY for m in d)}
    changed = True
    while changed:
        new = {n for n, d in deps.items() if n not in heavy and d & heavy}
        heavy |= new
        changed = bool(new)
    return heavy


def test_every_module_imports_alone():
    """Each module imports in a fresh process: no import-time cycle hides behind the order of a test run."""
    import subprocess
    import sys

    names = sorted(_module_name(p) for p in SRC.rglob("*.py") if p.name != "__main__.py")
    code = "import importlib, sys\nfor n in sys.argv[1:]:\n    importlib.import_module(n)\n"
    for name in names:  # one process per module: its imports run first, in the order it asks for them
        subprocess.run([sys.executable, "-c", code, name], check=True, capture_output=True)


def test_imports_stand_at_module_level_unless_they_are_heavy():
    files = {_module_name(p) for p in SRC.rglob("*.py")}
    heavy = _heavy_modules()
    offences = []
    for path in sorted(SRC.rglob("*.py")):
        if path.relative_to(SRC).as_posix() in LAZY_BY_DESIGN:
            continue
        for line, module, names in _function_level_imports(path):
            targets = [f"{module}.{n}" if f"{module}.{n}" in files else module for n in names] or [module]
            for target in targets:
                if target.split(".")[0] in HEAVY or target in heavy or target == "tablesim":
                    continue
                offences.append(f"{path.relative_to(SRC)}:{line} imports {target} inside a function")
    assert offences == []
