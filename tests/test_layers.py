"""The package's layers: no import cycles (counting imports inside functions too), core
imports neither server nor web, and the server does not import the panel: ``stribeck.cli``,
the entry point, composes them and hands the panel to the server."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("stribeck",)


def _module(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph() -> dict[str, set[str]]:
    mods = {_module(p): p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")}
    graph = {m: set() for m in mods}
    for m, path in mods.items():
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            for n in names:
                if n in mods and n != m:
                    graph[m].add(n)
    return graph


def test_no_import_cycles():
    graph = import_graph()
    # a package's __init__ re-exporting its modules is not a cycle of those modules
    edges = {m: {n for n in ns if not m.startswith(n + ".")} for m, ns in graph.items()}
    state: dict[str, int] = {}
    path: list[str] = []

    def visit(m):
        state[m] = 1
        path.append(m)
        for n in sorted(edges[m]):
            if state.get(n) == 1:
                raise AssertionError("import cycle: " + " -> ".join([*path[path.index(n) :], n]))
            if n not in state:
                visit(n)
        path.pop()
        state[m] = 2

    for m in sorted(edges):
        if m not in state:
            visit(m)


def test_layers():
    graph = import_graph()
    for m, ns in graph.items():
        if m.startswith("stribeck.core"):
            assert not [n for n in ns if n.startswith(("stribeck.server", "stribeck.web", "stribeck.cli"))], m
        if m.startswith("stribeck.server"):
            assert not [n for n in ns if n.startswith(("stribeck.web", "stribeck.cli"))], f"{m} imports the panel"
        if not m.startswith(("stribeck.bench", "stribeck.cli")):
            assert not [n for n in ns if n.startswith("stribeck.bench")], f"{m} imports the instruments"
        if m.startswith("stribeck.web"):
            assert not [n for n in ns if n.startswith("stribeck.cli")], m
