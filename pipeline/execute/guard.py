"""Scripts without the ``if __name__ == "__main__":`` guard: the local dask workers are spawned
processes that import the main script again, and would run the campaign again."""
from __future__ import annotations

import ast
import multiprocessing
import sys
from pathlib import Path

__all__ = ["GUARD_ADVICE", "unguarded_script_call", "in_worker_bootstrap"]

GUARD_ADVICE = ('put the call under `if __name__ == "__main__":` (the local dask workers are '
                "new Python processes that import the main script again, and would run the "
                "campaign again)")


def _statement_lists(node):
    for field in ("body", "orelse", "finalbody"):
        stmts = getattr(node, field, None)
        if isinstance(stmts, list) and stmts and isinstance(stmts[0], ast.AST):
            yield stmts
    for h in getattr(node, "handlers", ()) or ():
        yield h.body
    for case in getattr(node, "cases", ()) or ():
        yield case.body


def _is_main_test(test) -> bool:
    if not isinstance(test, ast.Compare) or len(test.ops) != 1 or not isinstance(
            test.ops[0], ast.Eq):
        return False
    sides = [test.left, *test.comparators]
    return (any(isinstance(n, ast.Name) and n.id == "__name__" for n in sides)
            and any(isinstance(n, ast.Constant) and n.value == "__main__" for n in sides))


def _guarded(body, line: int) -> bool:
    """Whether ``line`` lies in the if-branch of an ``if __name__ == "__main__":``."""
    for node in body:
        if not node.lineno <= line <= (node.end_lineno or node.lineno):
            continue
        if isinstance(node, ast.If) and _is_main_test(node.test):
            return any(n.lineno <= line <= (n.end_lineno or n.lineno) for n in node.body)
        return any(_guarded(stmts, line) for stmts in _statement_lists(node))
    return False


def unguarded_script_call() -> str | None:
    """``"script.py:LINE"`` when the current call comes from the top level of a main script
    that spawned worker processes would import and run again (outside
    ``if __name__ == "__main__":``); None otherwise (guarded, interactive, ``python -m pkg``).

    Mirrors what multiprocessing's spawn start method re-runs in a child: the main module,
    except a package's ``__main__`` and interactive sessions."""
    import dask
    if dask.config.get("distributed.worker.multiprocessing-method", "spawn") == "fork":
        return None
    main = sys.modules.get("__main__")
    spec_name = getattr(getattr(main, "__spec__", None), "name", None)
    if spec_name is not None and (spec_name == "__main__" or spec_name.endswith(".__main__")):
        return None
    if not getattr(main, "__file__", None):
        return None
    frame = sys._getframe(1)
    while frame is not None and not (frame.f_code.co_name == "<module>"
                                     and frame.f_globals.get("__name__") == "__main__"):
        frame = frame.f_back
    if frame is None:
        return None
    try:
        tree = ast.parse(Path(frame.f_code.co_filename).read_text(encoding="utf-8"))
    except (OSError, SyntaxError, ValueError, UnicodeDecodeError):
        return None
    line = frame.f_lineno
    return None if _guarded(tree.body, line) else f"{frame.f_code.co_filename}:{line}"


def in_worker_bootstrap() -> bool:
    """True while a spawned child process imports the parent's main script."""
    return bool(getattr(multiprocessing.current_process(), "_inheriting", False))
