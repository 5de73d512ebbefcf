"""The suite's own assertions can fail: none asserts a conditional expression (``assert x == a if
c else b`` asserts ``b`` whenever ``c`` is false), a tuple, a literal or a true constant."""

from __future__ import annotations

import ast
from pathlib import Path

TESTS = Path(__file__).resolve().parent


def vacuous_asserts(source: str) -> list[int]:
    """Line numbers of the ``assert`` statements of ``source`` that cannot fail or may test
    another thing than they read: ``assert a if c else b`` (whatever its branches: write the
    conditional inside the comparison), ``assert (x, "message")``, ``assert [...]``,
    ``assert True``."""
    lines = []
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, ast.Assert):
            continue
        test = node.test
        if isinstance(test, ast.IfExp | ast.Tuple | ast.List | ast.Dict | ast.Set) or (
            isinstance(test, ast.Constant) and test.value
        ):
            lines.append(node.lineno)
    return sorted(lines)


def test_vacuous_asserts_are_found():
    source = (
        "assert x == [1, 0] if e == 0 else [0, 1]\n"  # parsed as (x == [1, 0]) if ... else [0, 1]
        "assert (x == 1, 'message')\n"
        "assert (x == [1, 0]) if e == 0 else (x == [0, 1])\n"  # can fail, but reads as line 1
        "assert x == ([1, 0] if e == 0 else [0, 1])\n"  # fine: the comparison is asserted
        "assert True\n"
        "assert x == 1, 'message'\n"  # fine
        "assert False, 'unreachable'\n"  # fine: always fails
    )
    assert vacuous_asserts(source) == [1, 2, 3, 5]


def test_no_test_asserts_something_that_cannot_fail():
    found = {
        str(path.relative_to(TESTS)): lines
        for path in sorted(TESTS.rglob("*.py"))
        if (lines := vacuous_asserts(path.read_text()))
    }
    assert found == {}
