"""The code's shape (docs/architecture.md): no import circle among the project's modules, the
layering rules (kernel never imports pipeline; the scene registry imports nothing of campaign),
and pipeline/ in small pieces (modules of at most 450 lines, functions of at most 80)."""
import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MAX_MODULE_LINES = 450
MAX_FUNCTION_LINES = 80


def _modules():
    out = {}
    for pkg in ("kernel", "pipeline"):
        for path in (ROOT / pkg).rglob("*.py"):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            out[name] = path
    return out


MODULES = _modules()


def _imports(name, path):
    """The project modules ``name`` imports anywhere in its body (function-level too)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    deps = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(up + ([base] if base else []))
            targets = [f"{base}.{a.name}" for a in node.names] + [base]
        else:
            continue
        for t in targets:
            while t and t not in MODULES:
                t = t.rpartition(".")[0]
            if t and t != name:
                deps.add(t)
    return deps


GRAPH = {name: _imports(name, path) for name, path in MODULES.items()}


def test_no_import_circle():
    state, circles = {}, []

    def visit(u, stack):
        state[u] = "open"
        stack.append(u)
        for v in sorted(GRAPH[u]):
            if v.startswith(u + "."):   # a package importing its own modules
                continue
            if state.get(v) == "open":
                circles.append(stack[stack.index(v):] + [v])
            elif v not in state:
                visit(v, stack)
        stack.pop()
        state[u] = "done"

    for m in sorted(GRAPH):
        if m not in state:
            visit(m, [])
    assert not circles, "import circles: " + "; ".join(" -> ".join(c) for c in circles)


@pytest.mark.parametrize("rule", ["kernel never imports pipeline",
                                  "scenes import nothing of campaign"])
def test_layering(rule):
    src, forbidden = (("kernel", "pipeline") if rule.startswith("kernel")
                      else ("pipeline.scenes", "pipeline.campaign"))
    bad = sorted(f"{m} -> {d}" for m, deps in GRAPH.items() if m.split(".")[:len(src.split("."))]
                 == src.split(".") for d in deps if d.startswith(forbidden))
    assert not bad, bad


def test_pipeline_is_small_pieces():
    long_modules, long_functions = [], []
    for name, path in MODULES.items():
        if not name.startswith("pipeline"):
            continue
        text = path.read_text()
        if text.count("\n") > MAX_MODULE_LINES:
            long_modules.append(f"{name} ({text.count(chr(10))} lines)")
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                if n > MAX_FUNCTION_LINES:
                    long_functions.append(f"{name}.{node.name} ({n} lines)")
    assert not long_modules and not long_functions, (long_modules, long_functions)
