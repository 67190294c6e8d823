"""Size rules of docs/DEVELOPING.md, read from the source with ast: a function takes at most
8 parameters (settings go in frozen dataclasses), a module stays under ~600 lines.

``ALLOWED_*`` name the offenders still to fix, each with why it is not fixed yet. An entry
that no longer offends does not fail (other engineers fix theirs in parallel branches):
drop it when you see it in ``test_allow_lists_name_real_offenders``' warning.
"""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "gatepose"
MAX_PARAMS = 8
MAX_LINES = 600

# (file under src/gatepose, function) -> why it still takes more than MAX_PARAMS.
ALLOWED_PARAMS: dict[tuple[str, str], str] = {}
# file -> why it is still over MAX_LINES.
ALLOWED_LINES: dict[str, str] = {}


def n_params(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    """Named parameters of a function (positional and keyword-only; not self/cls, *args, **kw)."""
    a = fn.args
    return sum(x.arg not in ("self", "cls") for x in a.posonlyargs + a.args + a.kwonlyargs)


def param_offenders(source: str) -> list[tuple[str, int]]:
    """``(function name, parameters)`` of every function in ``source`` over :data:`MAX_PARAMS`."""
    return [(n.name, n_params(n)) for n in ast.walk(ast.parse(source))
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)) and n_params(n) > MAX_PARAMS]


def _tree() -> dict[str, str]:
    return {p.relative_to(SRC).as_posix(): p.read_text(encoding="utf-8") for p in sorted(SRC.rglob("*.py"))}


def test_no_function_takes_more_than_8_parameters():
    found = {(f, name) for f, src in _tree().items() for name, _ in param_offenders(src)}
    assert sorted(found - set(ALLOWED_PARAMS)) == []


def test_no_module_over_600_lines():
    long = {f for f, src in _tree().items() if len(src.splitlines()) > MAX_LINES}
    assert sorted(long - set(ALLOWED_LINES)) == []


def test_allow_lists_name_real_offenders():
    import warnings

    tree = _tree()
    found = {(f, name) for f, src in tree.items() for name, _ in param_offenders(src)}
    stale = sorted(set(ALLOWED_PARAMS) - found) + sorted(
        f for f in ALLOWED_LINES if f not in tree or len(tree[f].splitlines()) <= MAX_LINES)
    if stale:
        warnings.warn(f"fixed, drop from the allow lists of tests/test_code_size.py: {stale}")


def test_the_counter_sees_methods_lambdas_aside_and_keyword_only():
    src = ("def ok(a, b, c, d, e, f, g, h, *args, **kw): pass\n"
           "class C:\n    def m(self, a, b, c, d, e, f, g, h): pass\n"
           "def bad(a, b, c, d, *, e, f, g, h, i): pass\n"
           "def outer():\n    def inner(a, b, c, d, e, f, g, h, i, j): pass\n")
    assert param_offenders(src) == [("bad", 9), ("inner", 10)]
