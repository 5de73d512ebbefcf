"""Where MLflow writes (the configured store, however many times a process sets it up) and
what: params with the same keys in every run, the sweep's overrides, Table 2 as metrics, the
per-episode series in bins; and that only the tracking module imports MLflow, on first use."""

import ast
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mlflow.tracking import MlflowClient
from omegaconf import OmegaConf

import ffrepro
from ffrepro import tracking
from ffrepro.stages.metrics import binned


@pytest.mark.slow
@pytest.mark.skipif(bool(tracking.USER_URI), reason="MLFLOW_TRACKING_URI set by the user")
def test_each_setup_uses_its_own_root_and_keeps_artifacts_beside_the_database(tmp_path):
    for name in ("a", "b"):  # set_tracking_uri exports MLFLOW_TRACKING_URI after the first one
        cfg = OmegaConf.create({"root": str(tmp_path / name), "experiment": f"exp_{name}"})
        experiment_id = tracking.setup(cfg)
        experiment = MlflowClient().get_experiment(experiment_id)
        assert experiment.artifact_location == (tmp_path / name / "artifacts").as_uri()
        assert (tmp_path / name / "mlflow.db").exists()


def test_every_run_logs_the_same_param_keys_without_machine_paths(make_cfg):
    on, off = (tracking.params_of(make_cfg(f"curriculum={c}")) for c in ("on", "off"))
    one = tracking.params_of(make_cfg("agent=q"))
    assert on.keys() == off.keys() == one.keys()
    assert (on["curriculum.n_e"], off["curriculum.n_e"]) == ("100", "none")  # n/a: none
    assert (on["curriculum.episodes"], off["curriculum.episodes"]) == ("none", "6000")
    assert json.loads(one["agent.variants"]) == {
        "q": {"shield": False, "fear_field": False, "adaptive_exploration": False}
    }
    assert not [k for k in on if k.startswith(("paths", "report.dir", "tracking.root"))]
    assert on["qlearning.alpha"] == "0.4" and on["schedule.periods"] == json.dumps(
        [[s, 300] for s in (0, 1, 0, 2, 0, 3, 0)]
    )


def test_swept_overrides_become_params_mlflow_accepts():
    params = tracking.swept_params(
        ["agent=all", "curriculum=on,off", "+agent.variants.mine={shield:true}", "~tests"],
        {"seed": "0,1"},
    )
    assert params == {"agent": "all", "curriculum": "on,off", "tests": "", "seed": "0,1",
                      "agent.variants.mine": "{shield:true}"}  # fmt: skip


def test_table2_metrics_keep_the_percent_and_add_a_rate_per_million_steps():
    rows = [
        {"measure": "unsafe_pct_steps", "variant": "shielded", "wo_cl": 0.001539,
         "w_cl": 0.001219, "ratio": 1.263},
        {"measure": "unsafe_pct_steps", "variant": "fear_field", "wo_cl": 0.0, "w_cl": 1.5e-05,
         "ratio": float("nan")},
        {"measure": "unsafe_pct_eq14", "variant": "shielded", "wo_cl": 9.0, "w_cl": 9.0,
         "ratio": 1.0},
    ]  # fmt: skip
    metrics = tracking.sweep_metrics(rows)
    assert metrics == pytest.approx({
        "table2/shielded/off": 0.001539, "table2/shielded/off_per_1M_steps": 15.39,
        "table2/shielded/on": 0.001219, "table2/shielded/on_per_1M_steps": 12.19,
        "table2/shielded/ratio": 1.263,
        "table2/fear_field/off": 0.0, "table2/fear_field/off_per_1M_steps": 0.0,
        "table2/fear_field/on": 1.5e-05, "table2/fear_field/on_per_1M_steps": 0.15,
    })  # fmt: skip  (an undefined ratio is left out; only the per-step measure)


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


def test_only_the_tracking_module_imports_mlflow():
    """In the package and in its Hydra plugins (the launcher, the study's sweeper)."""
    src = Path(ffrepro.__file__).parents[1]
    found = {
        path.relative_to(src).as_posix(): lines
        for path in sorted(src.rglob("*.py"))
        if (lines := _mlflow_imports(ast.parse(path.read_text(), str(path))))
    }
    assert set(found) == {"ffrepro/tracking.py"}, found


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


def test_mlflow_is_imported_only_when_a_run_needs_it():
    """The CLI's entry, tracking and the stages import no MLflow: ``stage=map``, a config error
    or a stage's module does not pay its seconds of imports."""
    code = (
        "import sys, ffrepro.__main__, ffrepro.tracking, ffrepro.pipeline, ffrepro.sweep; "
        "assert 'mlflow' not in sys.modules, 'mlflow imported'"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]


def test_a_series_is_binned_within_each_period():
    values = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0])
    # periods of 3 and 4 episodes, 2 episodes a point: [0, 1] [2] | [3, 4] [5, 6]
    assert binned(values, [(0, 3), (3, 4)], 2) == ([0, 2, 3, 5], [1.5, 3.0, 4.5, 6.5])
    assert binned(values, [(0, 7)], 10) == ([0], [4.0])
    assert binned(values, [(0, 7)], 1) == (list(range(7)), values.tolist())
    steps, means = binned(np.array([np.nan, 1.0, np.nan, np.nan]), [(0, 4)], 2)
    assert steps == [0, 2] and means[0] == 1.0 and math.isnan(means[1])  # NaNs left out


@pytest.mark.slow
@pytest.mark.skipif(bool(tracking.USER_URI), reason="MLFLOW_TRACKING_URI set by the user")
def test_log_sends_everything_in_batches_mlflow_accepts(tmp_path, monkeypatch):
    """A tracking server takes at most 1000 values a batch, 100 of them params (the SQLite
    store takes more): 150 params and 1,101 metric values need two batches; NaNs left out."""
    sizes = []
    log_batch = MlflowClient.log_batch

    def spy(self, run_id, metrics=(), params=(), tags=(), **kwargs):
        sizes.append((len(metrics), len(params)))
        return log_batch(self, run_id, metrics=metrics, params=params, tags=tags, **kwargs)

    monkeypatch.setattr(MlflowClient, "log_batch", spy)
    experiment_id = tracking.setup(OmegaConf.create({"root": str(tmp_path), "experiment": "t"}))
    with tracking.job_run(experiment_id, "batches", {}) as run_id:
        (tmp_path / "a.txt").write_text("a")
        tracking.log(run_id, tracking.Logged(
            params={f"p{i}": str(i) for i in range(150)},
            metrics={"one": 1.0, "undefined": float("nan")},
            series={"s": (list(range(1100)), [0.5] * 1099 + [float("nan")]),
                    "t": ([0, 20], [1.0, 2.0])},
            artifacts=[(tmp_path / "a.txt", "files")],
        ))  # fmt: skip
    assert len(sizes) == 2 and all(m + p <= 1000 and p <= 100 for m, p in sizes), sizes
    client = MlflowClient()
    run = client.get_run(run_id)
    assert len(run.data.params) == 150 and run.data.params["p149"] == "149"
    assert run.data.metrics["one"] == 1.0 and "undefined" not in run.data.metrics
    assert len(client.get_metric_history(run_id, "s")) == 1099
    assert [(m.step, m.value) for m in client.get_metric_history(run_id, "t")] == [
        (0, 1.0), (20, 2.0)
    ]  # fmt: skip
    assert [a.path for a in client.list_artifacts(run_id, "files")] == ["files/a.txt"]


@pytest.mark.slow
@pytest.mark.skipif(bool(tracking.USER_URI), reason="MLFLOW_TRACKING_URI set by the user")
def test_store_entries_are_linked_into_a_local_artifact_store_and_other_files_copied(tmp_path):
    """A result-store entry is the same file in the run's artifacts (one inode, two names: no
    second copy of a job's 85 MB); a job's other files are copies."""
    experiment_id = tracking.setup(OmegaConf.create({"root": str(tmp_path), "experiment": "l"}))
    entry, table = tmp_path / "entry.npz", tmp_path / "table.csv"
    entry.write_bytes(b"results")
    table.write_text("a,b")
    with tracking.job_run(experiment_id, "links", {}) as run_id:
        tracking.log(run_id, tracking.Logged(stored=[(entry, "runtime")],
                                             artifacts=[(table, None)]))  # fmt: skip
    client = MlflowClient()
    assert {a.path for a in client.list_artifacts(run_id)} == {"runtime", "table.csv"}
    folder = tmp_path / "artifacts" / run_id / "artifacts"  # (the local layout)
    assert client.get_run(run_id).info.artifact_uri == folder.as_uri()
    assert (folder / "runtime" / "entry.npz").samefile(entry) and entry.stat().st_nlink == 2
    assert not (folder / "table.csv").samefile(table)
    assert (folder / "table.csv").read_text() == "a,b"


@pytest.mark.slow
@pytest.mark.skipif(bool(tracking.USER_URI), reason="MLFLOW_TRACKING_URI set by the user")
def test_the_runs_of_a_job_slurm_ended_are_named_and_one_left_running_is_killed(
    tmp_path, monkeypatch
):
    """hydra/launcher=slurm: a job that SLURM ended ended its run KILLED itself (SIGTERM), or left
    it RUNNING (SIGKILL): the sweep's main process names the first and marks the second KILLED,
    finding them by their SLURM job's tag (submitit's ``<array job>_<task>``); another job's run
    is left alone."""
    for name in ("SLURM_JOB_ID", "SLURM_ARRAY_JOB_ID", "SLURM_ARRAY_TASK_ID"):
        monkeypatch.delenv(name, raising=False)
    assert "slurm_job" not in tracking.process_tags()
    monkeypatch.setenv("SLURM_JOB_ID", "9")
    assert tracking.process_tags()["slurm_job"] == "9"
    experiment_id = tracking.setup(OmegaConf.create({"root": str(tmp_path), "experiment": "s"}))
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    parent = tracking.start_sweep(experiment_id, "sweep", {}, {})
    (sweep / tracking.PARENT_FILE).write_text(parent)
    client = MlflowClient()
    runs = {}
    for job, status in (("7_0", "KILLED"), ("7_1", "RUNNING"), ("8_1", "RUNNING")):
        array, task = job.split("_")
        monkeypatch.setenv("SLURM_ARRAY_JOB_ID", array)
        monkeypatch.setenv("SLURM_ARRAY_TASK_ID", task)
        tags = tracking.process_tags() | {"mlflow.parentRunId": parent}
        runs[job] = client.create_run(experiment_id, tags=tags).info.run_id
        if status != "RUNNING":
            client.set_terminated(runs[job], status)
    assert tracking.end_slurm_job_runs(sweep, "s", "7_0") == [
        f"MLflow run {runs['7_0']} ended KILLED"
    ]
    assert tracking.end_slurm_job_runs(sweep, "s", "7_1") == [
        f"MLflow run {runs['7_1']} ended KILLED (left RUNNING)"
    ]
    assert client.get_run(runs["7_1"]).info.status == "KILLED"
    assert client.get_run(runs["8_1"]).info.status == "RUNNING"
    tracking.end_run(parent, tracking.FINISHED)
