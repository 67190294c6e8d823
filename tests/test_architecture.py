"""The import rules of docs/DEVELOPING.md, checked on every import of every module.

The rules are read from the source with :mod:`ast`, so imports inside functions (the
lazy ones that an import-time check of ``sys.modules`` never sees) count as well as the
module-level ones, and so do the module names of the lazy ``_EXPORTS`` tables and of
``importlib.import_module("...")`` calls with a literal name.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
HEAVY = ("torch", "ultralytics")

# Imports that break a rule today in files another engineer is changing. Each entry is
# (importing module, imported module); remove it once the import is gone.
ALLOWED: set[tuple[str, str]] = set()

# Import cycles in files another engineer is changing, as sorted module lists (none now).
ALLOWED_CYCLES: list[list[str]] = []


def _in(name: str, *prefixes: str) -> bool:
    return any(name == p or name.startswith(p + ".") for p in prefixes)


def _module_name(path: Path, root: Path) -> tuple[str, str]:
    """(dotted module name, package used to resolve its relative imports)."""
    parts = path.relative_to(root).with_suffix("").parts
    if parts[-1] == "__init__":
        parts = parts[:-1]
        return ".".join(parts), ".".join(parts)
    return ".".join(parts), ".".join(parts[:-1])


def _literal_module_names(node: ast.AST) -> list[str]:
    """Module names given as strings: ``importlib.import_module("m")`` and ``_EXPORTS`` values."""
    if isinstance(node, ast.Call):
        f = node.func
        name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")
        if name == "import_module" and node.args and isinstance(node.args[0], ast.Constant):
            return [str(node.args[0].value)]
    if isinstance(node, (ast.Assign, ast.AnnAssign)):
        targets = node.targets if isinstance(node, ast.Assign) else [node.target]
        if any(getattr(t, "id", None) == "_EXPORTS" for t in targets) and isinstance(node.value, ast.Dict):
            return [v.value for v in node.value.values
                    if isinstance(v, ast.Constant) and isinstance(v.value, str)]
    return []


def imports_of(source: str, module: str, package: str) -> set[str]:
    """Every module named by an import in ``source`` (any depth), as absolute dotted names.

    ``from a.b import c`` yields ``a.b``, and ``a.b.c`` too inside gatepose (``c`` may be
    a submodule there; :func:`import_graph` keeps the longest prefix that is a module).
    """
    out: set[str] = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.add(mod)
            if _in(mod, "gatepose"):
                out.update(f"{mod}.{a.name}" for a in node.names if a.name != "*")
        else:
            out.update(_literal_module_names(node))
    out.discard(module)
    return out


def import_graph(root: Path = SRC) -> dict[str, set[str]]:
    """``{module: names it imports}`` for every module of the ``gatepose`` package under ``root``."""
    raw = {}
    for path in sorted((root / "gatepose").rglob("*.py")):
        module, package = _module_name(path, root)
        raw[module] = imports_of(path.read_text(encoding="utf-8"), module, package)

    def as_module(name: str) -> str:  # gatepose.a.b.func -> gatepose.a.b
        while _in(name, "gatepose") and name not in raw and "." in name:
            name = name.rsplit(".", 1)[0]
        return name

    graph = {}
    for m, names in raw.items():
        mods = {as_module(n) for n in names} - {m}
        # `from gatepose import geometry` names the submodule, not the package's __init__
        graph[m] = {n for n in mods if not any(o.startswith(n + ".") for o in mods if _in(n, "gatepose"))}
    return graph


def rule_violations(graph: dict[str, set[str]]) -> list[tuple[str, str, str]]:
    """(importer, imported, rule) for every import that breaks a rule of docs/DEVELOPING.md."""
    bad = []
    for mod, names in graph.items():
        for name in sorted(names):
            if _in(name, *HEAVY) and not _in(mod, "gatepose.train"):
                bad.append((mod, name, "torch/Ultralytics only in gatepose.train"))
            if _in(mod, "gatepose.runtime", "gatepose.pose", "gatepose.mapping", "gatepose.evaluation") \
                    and _in(name, "gatepose.train"):
                bad.append((mod, name, "runtime/pose/mapping/evaluation never import gatepose.train"))
            if _in(mod, "gatepose.train") and _in(name, "gatepose.evaluation"):
                bad.append((mod, name, "train never imports gatepose.evaluation"))
            if _in(mod, "gatepose.geometry", "gatepose.camera", "gatepose.gate") \
                    and _in(name, "gatepose") and name != "gatepose":
                bad.append((mod, name, "geometry/camera/gate import no other gatepose module"))
            if _in(name, "gatepose.cli") and not _in(mod, "gatepose.cli"):
                bad.append((mod, name, "only gatepose.cli imports gatepose.cli"))
            if _in(name, "gatepose.app") and not _in(mod, "gatepose.app", "gatepose.cli"):
                bad.append((mod, name, "only gatepose.cli imports the application layer gatepose.app"))
            if _in(name, "gatepose.synth") and not _in(mod, "gatepose.synth", "gatepose.app", "gatepose.cli"):
                bad.append((mod, name, "only synth, app and cli import gatepose.synth"))
            if _in(name, "rclpy") and mod != "gatepose.ros.nodes":
                bad.append((mod, name, "only gatepose.ros.nodes imports rclpy"))
    return bad


def import_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Groups of gatepose modules that import each other (strongly connected, size > 1)."""
    edges = {m: sorted(n for n in names if n in graph and n != m) for m, names in graph.items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []

    def visit(v: str) -> None:  # Tarjan; the package is small enough for recursion
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in edges[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                cycles.append(sorted(group))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return cycles


@pytest.fixture(scope="module")
def graph():
    return import_graph()


def test_the_tree_follows_the_import_rules(graph):
    bad = [v for v in rule_violations(graph) if (v[0], v[1]) not in ALLOWED]
    assert not bad, "forbidden imports:\n" + "\n".join(f"  {a} -> {b}: {r}" for a, b, r in bad)


def test_allow_list_entries_are_still_needed(graph):
    used = {(a, b) for a, b, _ in rule_violations(graph)}
    stale = sorted(ALLOWED - used)
    assert not stale, f"remove these ALLOWED entries, the imports are gone: {stale}"


def test_no_import_cycles(graph):
    cycles = import_cycles(graph)
    assert [c for c in cycles if c not in ALLOWED_CYCLES] == []
    stale = [c for c in ALLOWED_CYCLES if c not in cycles]
    assert not stale, f"remove these ALLOWED_CYCLES entries, the cycles are gone: {stale}"


def test_the_walk_sees_the_whole_package(graph):
    assert {"gatepose.runtime.detector", "gatepose.ros.nodes", "gatepose.cli.main"} <= set(graph)
    assert "rclpy" in graph["gatepose.ros.nodes"]  # a lazy import inside a function


LAZY_TORCH = '''
import numpy as np

def export(path):
    if path:
        from ultralytics import YOLO
        import torch.nn as nn
    return np.zeros(3)
'''


@pytest.mark.parametrize("module, source, expected", [
    # a forbidden import inside a function is caught (the import-time check misses it)
    ("gatepose.runtime.fake", LAZY_TORCH, {"ultralytics", "torch.nn"}),
    ("gatepose.pose", "def f(m):\n    import torch\n    return torch.load(m)\n", {"torch"}),
    ("gatepose.mapping.fake", "def f():\n    from gatepose.train.curriculum import train\n",
     {"gatepose.train.curriculum", "gatepose.train.curriculum.train"}),
    ("gatepose.geometry", "def f():\n    from gatepose import errors\n", {"gatepose.errors"}),
    ("gatepose.dataset.fake", "def f():\n    import rclpy\n", {"rclpy"}),
    ("gatepose.evaluation.fake", "from . import oks\nfrom ..synth import flight\n",
     {"gatepose.synth", "gatepose.synth.flight"}),
    ("gatepose.pose2", "_EXPORTS = {'x': 'gatepose.cli.main'}\n", {"gatepose.cli.main"}),
    # allowed: train may import torch lazily; cli may import any gatepose module
    ("gatepose.train.fake", LAZY_TORCH, set()),
    ("gatepose.cli.fake", "def f():\n    from gatepose.train import export\n    from gatepose.synth import flight\n",
     set()),
    ("gatepose.cli.fake", "def f():\n    import torch\n", {"torch"}),
])
def test_rules_catch_lazy_imports(module, source, expected):
    package = module.rsplit(".", 1)[0]
    graph = {module: imports_of(source, module, package)}
    found = {name for _, name, _ in rule_violations(graph)}
    assert found == expected


def test_cycles_are_found():
    graph = {"gatepose.mapping.base": {"gatepose.mapping.paper"},
             "gatepose.mapping.paper": {"gatepose.mapping.base", "numpy"},
             "gatepose.mapping.track": {"gatepose.mapping.base"}}
    assert import_cycles(graph) == [["gatepose.mapping.base", "gatepose.mapping.paper"]]
