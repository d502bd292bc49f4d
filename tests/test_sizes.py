"""The sizes that keep the code readable at once: no module over 400 lines (the panel's over 300),
no function over 80, except a compiled kernel whose length is its loop (its ``def`` line says so
in a ``noqa`` with a reason)."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "stribeck"
MODULE_LINES = 400
WEB_MODULE_LINES = 300
FUNCTION_LINES = 80


def _modules():
    return sorted(ROOT.rglob("*.py"))


def test_no_module_is_over_its_limit():
    over = []
    for path in _modules():
        limit = WEB_MODULE_LINES if "web" in path.relative_to(ROOT).parts else MODULE_LINES
        n = len(path.read_text().splitlines())
        if n > limit:
            over.append(f"{path.relative_to(ROOT.parent)}: {n} > {limit}")
    assert not over, over


def test_no_function_is_over_80_lines_but_a_compiled_kernel():
    over = []
    for path in _modules():
        lines = path.read_text().splitlines()
        for node in ast.walk(ast.parse("\n".join(lines))):
            if not isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                continue
            n = node.end_lineno - node.lineno + 1
            kernel = "noqa" in lines[node.lineno - 1] and "compiled" in lines[node.lineno - 1]
            if n > FUNCTION_LINES and not kernel:
                over.append(f"{path.relative_to(ROOT.parent)}:{node.lineno} {node.name}: {n} lines")
    assert not over, over
