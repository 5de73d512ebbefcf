"""The imports between ffrepro's parts point one way: rules (agents) <- compiled loops (kernels) <-
drivers <- MLflow tracking <- stages <- the report <- pipeline <- CLI, with the lake (envs) and
the random numbers (rng) below them; and only ``tracking/runs.py`` imports MLflow. The report sits
between the stages and the pipeline: it computes a damaged job file or Fig. 9's trace again through
the stages, and the pipeline writes each job's folder through it (``report.jobs``) and draws the
job's PNGs with it.

A part is a subpackage (``agents``, ``envs``, ``report``, ...) or a top-level module
(``config``, ``sweep``, ...); ``ffrepro`` is the package's own ``__init__``. Every import counts,
also one inside a function: a lazy import hides a cycle from Python, not from a reader.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import ffrepro

SRC = Path(ffrepro.__file__).parent

# Each part may import only parts of a lower layer, never these.
LAYERS = ["rng", "envs", "agents", "kernels", "drivers", "tracking", "stages", "report",
          "pipeline", "__main__"]  # fmt: skip


def _part(root: Path, dotted: str) -> str | None:
    """The part that the module ``dotted`` (``ffrepro.x.y``) belongs to; None outside ffrepro."""
    names = dotted.split(".")
    if names[0] != "ffrepro":
        return None
    if len(names) == 1:
        return "ffrepro"
    head = names[1]
    if (root / head).is_dir() or (root / f"{head}.py").is_file():
        return head
    return "ffrepro"  # a name defined in ffrepro/__init__.py


def _own_part(root: Path, path: Path) -> str:
    rel = path.relative_to(root)
    if len(rel.parts) == 1:
        return "ffrepro" if rel.name == "__init__.py" else rel.stem
    return rel.parts[0]


def import_graph(root: Path) -> dict[str, set[str]]:
    """``{part: parts it imports}`` from the source under ``root`` (the ``ffrepro`` folder)."""
    graph: dict[str, set[str]] = {}
    for path in sorted(root.rglob("*.py")):
        own = _own_part(root, path)
        targets = graph.setdefault(own, set())
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                dotted = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                # ``from ffrepro import tracking`` imports the module ffrepro.tracking
                dotted = [f"{node.module}.{alias.name}" for alias in node.names]
            else:
                continue
            targets.update(p for d in dotted if (p := _part(root, d)) not in (None, own))
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one part (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def upward_imports(graph: dict[str, set[str]]) -> list[str]:
    """``"a -> b"`` for each part ``a`` of :data:`LAYERS` that imports a part ``b`` above it."""
    bad = []
    for i, part in enumerate(LAYERS):
        for above in LAYERS[i + 1 :]:
            if above in graph.get(part, ()):
                bad.append(f"{part} -> {above}")
    return bad


def test_cycles_are_found():
    """A hand-made graph: one 3-cycle, one 2-cycle, and a part on no cycle."""
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a", "d"}, "d": {"e"}, "e": {"d"}, "f": {"a"}}
    assert sorted(cycles(graph)) == [["a", "b", "c"], ["d", "e"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_upward_imports_are_found():
    graph = {"agents": {"envs", "kernels"}, "kernels": {"agents"}, "envs": {"rng", "drivers"}}
    assert upward_imports(graph) == ["envs -> drivers", "agents -> kernels"]


def test_graph_reads_every_import_form(tmp_path):
    """``import``, ``from ... import``, a name of ``__init__`` and an import inside a function."""
    pkg = tmp_path / "ffrepro"
    (pkg / "agents").mkdir(parents=True)
    (pkg / "__init__.py").write_text("from ffrepro import folders\n")
    (pkg / "folders.py").write_text("")
    (pkg / "store.py").write_text("import ffrepro.agents.rules\n")
    (pkg / "agents" / "__init__.py").write_text("from ffrepro import use_cache\n")
    (pkg / "agents" / "rules.py").write_text(
        "import numpy\nfrom ffrepro.agents import other\n\n"
        "def f():\n    from ffrepro import store\n"
    )
    graph = import_graph(pkg)
    assert graph == {
        "ffrepro": {"folders"},
        "folders": set(),
        "store": {"agents"},
        "agents": {"ffrepro", "store"},
    }


@pytest.mark.parametrize("check", ["cycles", "layers"])
def test_ffrepro_imports_point_one_way(check):
    graph = import_graph(SRC)
    read = {"agents", "kernels", "envs", "tracking", "stages", "report"}
    assert read <= set(graph)  # the source was read
    if check == "cycles":
        assert cycles(graph) == [], "import cycles between ffrepro's parts"
    else:
        assert upward_imports(graph) == [], "imports against the layers " + " <- ".join(LAYERS)


def test_rng_imports_no_subpackage():
    """The random numbers are a leaf: only the package's own ``__init__`` (the Numba cache)."""
    graph = import_graph(SRC)
    assert "rng" in graph and graph["rng"] <= {"ffrepro"}


def _mlflow_imports(tree: ast.AST) -> list[int]:
    """Lines that import mlflow: ``import``/``from`` statements anywhere (lazy ones included),
    and ``importlib.import_module("mlflow...")`` / ``__import__("mlflow...")``."""
    lines = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and not node.level:
            names = [node.module or ""]
        elif isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant):
            func = node.func
            called = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
            names = [str(node.args[0].value)] if called in ("import_module", "__import__") else []
        else:
            continue
        if any(name == "mlflow" or name.startswith("mlflow.") for name in names):
            lines.append(node.lineno)
    return lines


def test_only_tracking_runs_imports_mlflow():
    """In the package and in its Hydra plugins (the launchers): every other module goes through
    :mod:`ffrepro.tracking.runs`."""
    src = SRC.parent
    found = {
        path.relative_to(src).as_posix(): lines
        for path in sorted(src.rglob("*.py"))
        if (lines := _mlflow_imports(ast.parse(path.read_text(), str(path))))
    }
    assert set(found) == {"ffrepro/tracking/runs.py"}, found


def test_the_scan_sees_lazy_and_dynamic_imports():
    code = """
def f():
    from mlflow.entities import Metric
    import os, mlflow.tracking
    importlib.import_module("mlflow")
import mlflowish
from . import mlflow
"""
    assert _mlflow_imports(ast.parse(code)) == [3, 4, 5]


def test_the_rules_loops_and_drivers_draw_no_progress_bars():
    """Progress reaches the drivers as a callback (``on_chunk``, ``on_round``): the bars (and the
    Hydra job they name) belong to the stages."""
    graph = import_graph(SRC)
    assert [p for p in ("agents", "kernels", "drivers") if "progress" in graph[p]] == []
