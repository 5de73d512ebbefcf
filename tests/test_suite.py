"""The suite itself: its assertions can fail (none asserts a conditional expression, ``assert x ==
a if c else b`` asserts ``b`` whenever ``c`` is false, a tuple, a literal or a true constant), and
the fast loop, ``pytest -m "not slow"``, reaches every module of ffrepro.

A slow test is marked one by one (``@pytest.mark.slow``), never a whole file: a file's fast tests
stay in the loop.
"""

from __future__ import annotations

import ast
from pathlib import Path

import ffrepro

TESTS = Path(__file__).resolve().parent
SRC = Path(ffrepro.__file__).resolve().parent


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


def modules(src: Path) -> set[str]:
    """The dotted names of the modules under the package folder ``src`` (a subpackage by its
    ``__init__``) that run something: a module of a docstring alone (a folder of data files, a
    subpackage's title) has nothing to exercise."""
    names = set()
    for path in src.rglob("*.py"):
        body = ast.parse(path.read_text()).body
        if body and not (len(body) == 1 and isinstance(body[0], ast.Expr)):
            parts = path.relative_to(src.parent).with_suffix("").parts
            names.add(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return names


def _is_slow(decorator: ast.expr) -> bool:
    return ast.unparse(decorator) == "pytest.mark.slow"


def _imported(node: ast.AST, known: set[str]) -> set[str]:
    """The modules of ``known`` that ``node`` imports, runs as ``[..., "-m", "ffrepro.x", ...]``
    or imports in a string of code (``python -c``), with the packages they sit in (Python imports
    those first)."""
    found = set()
    for sub in ast.walk(node):
        if isinstance(sub, ast.Constant) and isinstance(sub.value, str) and "import" in sub.value:
            try:
                found |= _imported(ast.parse(sub.value), known)
            except SyntaxError:  # (not code)
                pass
        elif isinstance(sub, ast.Import):
            found |= {alias.name for alias in sub.names}
        elif isinstance(sub, ast.ImportFrom) and sub.module and not sub.level:
            found |= {sub.module} | {f"{sub.module}.{alias.name}" for alias in sub.names}
        elif isinstance(sub, ast.List | ast.Tuple):
            items = [e.value if isinstance(e, ast.Constant) else None for e in sub.elts]
            runs = {run for flag, run in zip(items, items[1:], strict=False) if flag == "-m"}
            found |= {f"{run}.__main__" if f"{run}.__main__" in known else run
                      for run in runs if isinstance(run, str)}  # fmt: skip
    return {".".join(n.split(".")[:i]) for n in found for i in range(1, n.count(".") + 2)} & known


def fast_imports(source: str, known: set[str]) -> set[str]:
    """The modules of ``known`` that a test file's fast tests import (or run): those imported by
    a test that is not marked ``slow``, and those imported outside any test (at the top, in a
    helper or a fixture) when the file has a fast test or is a ``conftest.py`` (``source`` without
    a test function)."""
    tree = ast.parse(source)
    tests = [n for n in tree.body
             if isinstance(n, ast.FunctionDef) and n.name.startswith("test_")]  # fmt: skip
    fast = [t for t in tests if not any(_is_slow(d) for d in t.decorator_list)]
    found = set().union(*(_imported(t, known) for t in fast))
    if fast or not tests:
        rest = ast.Module([n for n in tree.body if n not in tests], type_ignores=[])
        found |= _imported(rest, known)
    return found


def with_faces(reached: set[str], src: Path) -> set[str]:
    """``reached`` and the modules that the ``__init__`` of a reached subpackage imports (its
    face: ``from ffrepro import tracking`` runs ``tracking/__init__.py``'s imports too)."""
    reached, root = set(reached), src.name
    todo = sorted(reached)
    while todo:
        init = src.parent.joinpath(*todo.pop().split("."), "__init__.py")
        if init.parent == src or not init.exists():
            continue
        package = ".".join(init.parent.relative_to(src.parent).parts)
        for node in ast.walk(ast.parse(init.read_text())):
            names = []
            if isinstance(node, ast.ImportFrom):
                base = str(node.module)
                if node.level:  # relative: the package's, or level - 1 packages up
                    parts = package.split(".")[: package.count(".") + 2 - node.level]
                    base = ".".join([*parts, node.module] if node.module else parts)
                names = [base] + [f"{base}.{alias.name}" for alias in node.names]
            elif isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            for name in names:
                path = src.parent.joinpath(*name.split("."))
                module = path.with_suffix(".py").exists() or path.is_dir()
                if module and name.startswith(f"{root}.") and name not in reached:
                    reached.add(name)
                    todo.append(name)
    return reached


def test_a_subpackages_face_counts_what_its_init_imports(tmp_path):
    package = tmp_path / "ffrepro" / "sub"
    package.mkdir(parents=True)
    (tmp_path / "ffrepro" / "__init__.py").write_text("from ffrepro import top\n")
    (package / "__init__.py").write_text("from .a import f\nfrom ffrepro.sub import b\n"
                                         "from . import d\n")  # fmt: skip
    for name in ("a", "b", "c", "d"):
        (package / f"{name}.py").write_text("f = 1\n")
    (tmp_path / "ffrepro" / "top.py").write_text("x = 1\n")
    found = with_faces({"ffrepro", "ffrepro.sub"}, tmp_path / "ffrepro")
    faces = {"ffrepro.sub.a", "ffrepro.sub.b", "ffrepro.sub.d"}  # not the root's ffrepro.top
    assert found == {"ffrepro", "ffrepro.sub"} | faces


def module_marks(source: str) -> list[str]:
    """The marks a test file sets on all its tests (``pytestmark = ...``)."""
    return [ast.unparse(n.value) for n in ast.parse(source).body
            if isinstance(n, ast.Assign) and any(getattr(t, "id", "") == "pytestmark"
                                                 for t in n.targets)]  # fmt: skip


def test_the_fast_imports_of_a_test_file_are_found():
    known = {"ffrepro", "ffrepro.a", "ffrepro.b", "ffrepro.b.c", "ffrepro.d", "ffrepro.e",
             "ffrepro.f", "ffrepro.__main__"}  # fmt: skip
    source = (
        "import pytest\n"
        "from ffrepro.b import c\n"  # the file has a fast test: counts
        "def helper():\n"
        "    import ffrepro.e\n"  # outside a test: counts too
        "@pytest.mark.slow\n"
        "def test_slow():\n"
        "    from ffrepro import a\n"  # only a slow test imports it
        "    run([python, '-m', 'ffrepro'])\n"
        "@pytest.mark.parametrize('x', [1])\n"
        "def test_fast(x):\n"
        "    run([python, '-m', 'ffrepro.f', 'gc'])\n"
        "    run([python, '-c', 'import sys; from ffrepro.a import x'])\n"
        "    from ffrepro.d import name\n"
    )
    assert fast_imports(source, known) == {"ffrepro", "ffrepro.a", "ffrepro.b", "ffrepro.b.c",
                                           "ffrepro.d", "ffrepro.e", "ffrepro.f"}  # fmt: skip
    all_slow = source.replace("@pytest.mark.parametrize('x', [1])", "@pytest.mark.slow")
    assert fast_imports(all_slow, known) == set()
    assert fast_imports("CODE = 'import no such; code'\nCLI = 'ffrepro import'\n", known) == set()
    assert fast_imports("from ffrepro import a\n", known) == {"ffrepro", "ffrepro.a"}  # conftest
    assert fast_imports("def test_cli():\n    run(['-m', 'ffrepro'])\n", known) == {
        "ffrepro", "ffrepro.__main__"}  # fmt: skip


def test_the_fast_tests_import_every_module_and_no_file_is_slow_as_a_whole():
    """Every module of ffrepro (found on disk: a new or moved one counts at once) is imported, or
    run with ``python -m``, by a test that ``pytest -m "not slow"`` runs."""
    files, known = sorted(TESTS.rglob("*.py")), modules(SRC)
    reached = set().union(*(fast_imports(p.read_text(), known) for p in files))
    assert sorted(known - with_faces(reached, SRC)) == []
    slow_files = {str(p.relative_to(TESTS)): marks for p in files
                  if "slow" in " ".join(marks := module_marks(p.read_text()))}  # fmt: skip
    assert slow_files == {}
