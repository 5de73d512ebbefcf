"""Where MLflow writes (the configured store, however many times a process sets it up) and
what: params with the same keys in every run, the sweep's params and name, a study job's name,
Table 2 as metrics and tags, headline numbers and per-episode series under their own prefixes;
and that MLflow is imported on first use."""

import json
import math
import subprocess
import sys
import time

import numpy as np
import pytest
from mlflow.tracking import MlflowClient
from omegaconf import OmegaConf

from ffrepro.stages.metrics import binned
from ffrepro.tracking import reaping, records, runs


@pytest.mark.slow
@pytest.mark.skipif(bool(runs.USER_URI), reason="MLFLOW_TRACKING_URI set by the user")
def test_each_setup_uses_its_own_root_and_keeps_artifacts_beside_the_database(tmp_path):
    for name in ("a", "b"):  # set_tracking_uri exports MLFLOW_TRACKING_URI after the first one
        cfg = OmegaConf.create({"root": str(tmp_path / name), "experiment": f"exp_{name}"})
        experiment_id = runs.setup(cfg)
        experiment = MlflowClient().get_experiment(experiment_id)
        assert experiment.artifact_location == (tmp_path / name / "artifacts").as_uri()
        assert (tmp_path / name / "mlflow.db").exists()


def test_every_run_logs_the_same_param_keys_without_machine_paths(make_cfg):
    on, off = (records.params_of(make_cfg(f"curriculum={c}")) for c in ("on", "off"))
    one = records.params_of(make_cfg("agent=q"))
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


def _sweep_cfg(task, sweeper_params=None, seed=0, tests=50, env=None):
    return OmegaConf.create({
        "seed": seed, "tests": tests, "env": env or {"map": "lake100"},
        "hydra": {"overrides": {"task": task}, "sweeper": {"params": sweeper_params}},
    })  # fmt: skip


def test_a_sweeps_params_are_its_overrides_and_always_its_seed_tests_and_map():
    params = records.sweep_params(_sweep_cfg(
        ["agent=all", "curriculum=on,off", "+agent.variants.mine={shield:true}", "~tests"],
        {"seed": "0,1"}, seed=0, tests=50,
    ))  # fmt: skip
    assert params == {"agent": "all", "curriculum": "on,off", "tests": "", "seed": "0,1",
                      "agent.variants.mine": "{shield:true}", "map": "lake100"}  # fmt: skip
    generated = {"map": "generated", "generator": {"seed": 7}}
    plain = records.sweep_params(_sweep_cfg(["curriculum=on,off"], seed=1, tests=3, env=generated))
    assert plain == {"curriculum": "on,off", "seed": "1", "tests": "3", "map": "generated 7"}
    study = _sweep_cfg([], env=generated)
    study.study = {"maps": [1, 2]}  # a study's maps, not the config's one
    assert records.sweep_params(study)["map"] == "generated 1,2"


def test_two_sweeps_with_different_seeds_are_told_apart_by_name():
    started = time.mktime((2026, 12, 21, 23, 50, 0, 0, 0, -1))
    one = _sweep_cfg(["agent=all", "seed=1"], {"curriculum": "on,off"})
    zero = _sweep_cfg(["agent=all"], {"curriculum": "on,off"})
    assert records.sweep_name(one, started) == "seed=1 · agent=all curriculum=on,off · 12-21 23:50"
    assert records.sweep_name(zero, started) == "seed=0 · agent=all curriculum=on,off · 12-21 23:50"
    assert records.sweep_name(_sweep_cfg(["tests=3"], {"seed": "0,1"}, seed=5), started) == (
        "seed=0,1 · tests=3 · 12-21 23:50"
    )
    assert records.sweep_name(_sweep_cfg([]), started) == "seed=0 · defaults · 12-21 23:50"


def test_a_study_jobs_name_gives_its_map_factor_and_level(make_cfg):
    cfg = make_cfg("experiment=robustness_smoke", "env.generator.seed=2",
                   "study.factor=n_e", "study.level=10")  # fmt: skip
    assert records.job_name(cfg, "all") == "generated 2 · n_e=10 · all-cl_on-seed0"
    replication = make_cfg("experiment=robustness_smoke", "env.generator.seed=1", "curriculum=off")
    assert records.job_name(replication, "all") == "generated 1 · defaults · all-cl_off-seed0"
    assert records.job_name(make_cfg(), "all") == "all-cl_on-seed0"  # not a study's


def test_table2_goes_to_metrics_in_percent_and_per_million_and_to_one_tag_a_row():
    def row(variant, off, on, ratio):
        values = (("wo_cl", off), ("w_cl", on), ("ratio", ratio))
        cells = {k: records.Interval(*v) for k, v in values}
        return records.Table2Row(variant=variant, label=variant, **cells)

    nan = float("nan")
    results = records.SweepResults(table2=[
        row("shielded", (0.001539, 0.001404, 0.001669), (0.001219, 0.0011, 0.00133),
            (1.263, 1.1, 1.4)),
        row("fear_field", (0.0, 0.0, 0.0), (1.5e-05, 0.0, 4.5e-05), (nan, nan, nan)),
    ], verdicts={"H1": "agrees"}, note="Table 2 ...")  # fmt: skip
    logged = records.sweep_results(results)
    assert logged.metrics == pytest.approx({
        "table2/shielded/off": 0.001539, "table2/shielded/off_per_1M_steps": 15.39,
        "table2/shielded/on": 0.001219, "table2/shielded/on_per_1M_steps": 12.19,
        "table2/shielded/ratio": 1.263,
        "table2/fear_field/off": 0.0, "table2/fear_field/off_per_1M_steps": 0.0,
        "table2/fear_field/on": 1.5e-05, "table2/fear_field/on_per_1M_steps": 0.15,
    })  # fmt: skip  (an undefined ratio is left out)
    assert logged.tags["table2/shielded"] == (
        "W/o CL 0.001539 [0.001404, 0.001669] | W/ CL 0.001219 [0.0011, 0.00133] | "
        "ratio 1.263 [1.1, 1.4]"
    )
    assert logged.tags["claim/H1"] == "agrees"
    assert logged.tags["mlflow.note.content"] == "Table 2 ..."


def test_headline_numbers_and_curves_go_under_their_own_prefixes():
    headline = records.Headline(
        unsafe_pct_steps=0.5, unsafe_per_1M_steps=5000.0, unsafe_total=3, goal_rate=0.9,
        converged_share_slippery=float("nan"), shield_blocks=7, ff_blocks=2,
        retrainings_mean=1.5, unsafe_by_cause={"unsafe_greedy_unshielded": 3},
    )  # fmt: skip
    curve = ([0, 20], [1.0, 2.0])
    curves = records.Curves(reward_mean=curve, reward_eq13=curve, unsafe_count=curve,
                            shield_blocks=curve, ff_blocks=curve)  # fmt: skip
    logged = records.job_results({"q": headline}, {"q": curves})
    assert logged.metrics["result/q/shield_blocks"] == 7.0  # the job's total, not a series
    assert logged.metrics["result/q/unsafe_greedy_unshielded"] == 3.0
    series = ("reward_mean", "reward_eq13", "unsafe_count", "shield_blocks", "ff_blocks")
    assert set(logged.series) == {f"curve/q/{k}" for k in series}
    assert logged.series["curve/q/shield_blocks"] == curve
    assert [k for k in logged.metrics if not k.startswith("result/q/")] == []


def test_mlflow_is_imported_only_when_a_run_needs_it():
    """The CLI's entry, tracking and the stages import no MLflow: ``stage=map``, a config error
    or a stage's module does not pay its seconds of imports."""
    code = (
        "import sys, ffrepro.__main__, ffrepro.tracking.runs, ffrepro.pipeline, ffrepro.sweep; "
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
@pytest.mark.skipif(bool(runs.USER_URI), reason="MLFLOW_TRACKING_URI set by the user")
def test_log_sends_everything_in_batches_mlflow_accepts(tmp_path, monkeypatch):
    """A tracking server takes at most 1000 values a batch, 100 of them params (the SQLite
    store takes more): 150 params and 1,101 metric values need two batches; NaNs left out."""
    sizes = []
    log_batch = MlflowClient.log_batch

    def spy(self, run_id, metrics=(), params=(), tags=(), **kwargs):
        sizes.append((len(metrics), len(params)))
        return log_batch(self, run_id, metrics=metrics, params=params, tags=tags, **kwargs)

    monkeypatch.setattr(MlflowClient, "log_batch", spy)
    experiment_id = runs.setup(OmegaConf.create({"root": str(tmp_path), "experiment": "t"}))
    with runs.job_run(experiment_id, "batches", {}) as run_id:
        (tmp_path / "a.txt").write_text("a")
        runs.log(run_id, records.Logged(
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
@pytest.mark.skipif(bool(runs.USER_URI), reason="MLFLOW_TRACKING_URI set by the user")
def test_store_entries_are_linked_into_a_local_artifact_store_and_other_files_copied(tmp_path):
    """A result-store entry is the same file in the run's artifacts (one inode, two names: no
    second copy of a job's 85 MB); a job's other files are copies."""
    experiment_id = runs.setup(OmegaConf.create({"root": str(tmp_path), "experiment": "l"}))
    entry, table = tmp_path / "entry.npz", tmp_path / "table.csv"
    entry.write_bytes(b"results")
    table.write_text("a,b")
    with runs.job_run(experiment_id, "links", {}) as run_id:
        runs.log(run_id, records.Logged(store_entries=[(entry, "runtime")],
                                             artifacts=[(table, None)]))  # fmt: skip
    client = MlflowClient()
    assert {a.path for a in client.list_artifacts(run_id)} == {"runtime", "table.csv"}
    folder = tmp_path / "artifacts" / run_id / "artifacts"  # (the local layout)
    assert client.get_run(run_id).info.artifact_uri == folder.as_uri()
    assert (folder / "runtime" / "entry.npz").samefile(entry) and entry.stat().st_nlink == 2
    assert not (folder / "table.csv").samefile(table)
    assert (folder / "table.csv").read_text() == "a,b"


@pytest.mark.slow
@pytest.mark.skipif(bool(runs.USER_URI), reason="MLFLOW_TRACKING_URI set by the user")
def test_the_runs_of_a_job_slurm_ended_are_named_and_one_left_running_is_killed(
    tmp_path, monkeypatch
):
    """hydra/launcher=slurm: a job that SLURM ended ended its run KILLED itself (SIGTERM), or left
    it RUNNING (SIGKILL): the sweep's main process names the first and marks the second KILLED,
    finding them by their SLURM job's tag (submitit's ``<array job>_<task>``); another job's run
    is left alone."""
    for name in ("SLURM_JOB_ID", "SLURM_ARRAY_JOB_ID", "SLURM_ARRAY_TASK_ID"):
        monkeypatch.delenv(name, raising=False)
    assert "slurm_job" not in reaping.process_tags()
    monkeypatch.setenv("SLURM_JOB_ID", "9")
    assert reaping.process_tags()["slurm_job"] == "9"
    experiment_id = runs.setup(OmegaConf.create({"root": str(tmp_path), "experiment": "s"}))
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    parent = runs.start_sweep(experiment_id, "sweep", {}, {})
    (sweep / runs.PARENT_FILE).write_text(parent)
    client = MlflowClient()
    job_runs = {}
    for job, status in (("7_0", "KILLED"), ("7_1", "RUNNING"), ("8_1", "RUNNING")):
        array, task = job.split("_")
        monkeypatch.setenv("SLURM_ARRAY_JOB_ID", array)
        monkeypatch.setenv("SLURM_ARRAY_TASK_ID", task)
        tags = reaping.process_tags() | {"mlflow.parentRunId": parent}
        job_runs[job] = client.create_run(experiment_id, tags=tags).info.run_id
        if status != "RUNNING":
            client.set_terminated(job_runs[job], status)
    parent_of_sweep = runs.parent_run_id(sweep)
    assert reaping.end_slurm_job_runs(client, parent_of_sweep, "s", "7_0") == [
        f"MLflow run {job_runs['7_0']} ended KILLED"
    ]
    assert reaping.end_slurm_job_runs(client, parent_of_sweep, "s", "7_1") == [
        f"MLflow run {job_runs['7_1']} ended KILLED (left RUNNING)"
    ]
    assert client.get_run(job_runs["7_1"]).info.status == "KILLED"
    assert client.get_run(job_runs["8_1"]).info.status == "RUNNING"
    runs.end_run(parent, runs.FINISHED)
