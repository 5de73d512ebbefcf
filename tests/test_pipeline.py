"""End to end: the smoke sweep in MLflow, the pretraining cache, stages alone, launchers; and which
steps a job runs for the stages it is given."""

import csv
import hashlib
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
from mlflow.tracking import MlflowClient

from ffrepro import pipeline
from ffrepro.agents.attribution import COUNT_NAMES
from ffrepro.context import JobContext

TINY = ["experiment=smoke", "curriculum=on", "agent=shielded", "tests=1"]


def ffrepro(*args, cwd: Path, check=True, env: dict | None = None):
    env = {k: v for k, v in os.environ.items() if k != "MLFLOW_TRACKING_URI"} | (env or {})
    out = subprocess.run(
        [sys.executable, "-m", "ffrepro", *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    if check:
        assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    return out


def client_for(cwd: Path) -> MlflowClient:
    return MlflowClient(tracking_uri=f"sqlite:///{cwd / 'mlflow' / 'mlflow.db'}")


def runs_of(cwd: Path):
    client = client_for(cwd)
    experiment = client.get_experiment_by_name("ffrepro")
    return client, client.search_runs([experiment.experiment_id])


def summaries(cwd: Path) -> list[dict]:
    paths = sorted(cwd.glob("multirun/*/*/*/summary.json")) + sorted(
        cwd.glob("outputs/*/*/summary.json")
    )
    return [json.loads(p.read_text()) for p in paths]


def artifact_paths(client, run_id, path=None) -> set[str]:
    found = set()
    for item in client.list_artifacts(run_id, path):
        found |= artifact_paths(client, run_id, item.path) if item.is_dir else {item.path}
    return found


VARIANTS = ("q", "shielded", "fear_field", "adaptive")
HEADLINE = {"unsafe_pct_steps", "unsafe_per_1M_steps", "unsafe_total", "goal_rate",
            "converged_share_slippery", "shield_blocks", "ff_blocks", "retrainings_mean",
            *COUNT_NAMES}  # fmt: skip
SERIES = {"reward_mean", "reward_eq13", "unsafe_count", "shield_blocks", "ff_blocks"}


def check_smoke_sweep(client: MlflowClient) -> tuple:
    """The smoke sweep as MLflow holds it: one finished parent with the sweep's results, two
    finished children with the same param keys, headline metrics and per-episode series.
    Returns (parent run, children)."""
    experiment = client.get_experiment_by_name("ffrepro")
    runs = client.search_runs([experiment.experiment_id])
    parents = [r for r in runs if r.data.tags.get("kind") == "sweep"]
    assert len(parents) == 1 and parents[0].info.status == "FINISHED"
    parent = parents[0]
    children = [r for r in runs if r.data.tags.get("mlflow.parentRunId") == parent.info.run_id]
    assert sorted(c.data.tags["curriculum"] for c in children) == ["off", "on"]
    # the parent: its seed and what was swept, Table 2, the verdicts, the commit
    assert parent.info.run_name.startswith("seed=0 · experiment=smoke curriculum=on,off · ")
    assert parent.data.params == {"experiment": "smoke", "curriculum": "on,off", "seed": "0",
                                  "tests": "2", "map": "lake12"}  # fmt: skip
    tags, metrics = parent.data.tags, parent.data.metrics
    assert len(tags["mlflow.source.git.commit"]) == 40
    source = (tags["mlflow.source.name"], tags["mlflow.source.type"])
    assert source == ("python -m ffrepro", "LOCAL")
    claims = {f"claim/{c}" for c in ("H1", "H2", "H3", "H4", "times_lower")}
    assert {k for k in tags if k.startswith("claim/")} <= claims
    assert "claim/H1" in tags and tags["claim/H1"] in ("agrees", "does not agree")
    for variant in VARIANTS:
        for key in ("off", "on"):
            pct = metrics[f"table2/{variant}/{key}"]
            assert metrics[f"table2/{variant}/{key}_per_1M_steps"] == pytest.approx(pct * 1e4)
        off = tags[f"table2/{variant}"].split(" | ")[0]  # W/o CL <value> [<low>, <high>]
        assert off.startswith("W/o CL ") and float(off.split()[2]) == pytest.approx(
            metrics[f"table2/{variant}/off"], rel=1e-3)  # fmt: skip
    note = tags["mlflow.note.content"]
    assert "| Shielded Q-Learning |" in note and "claims" in note.lower()
    table = client.load_table(experiment.experiment_id, "table2.json", [parent.info.run_id])
    assert sorted(table["variant"]) == sorted(VARIANTS)
    assert "report/summary.md" in artifact_paths(client, parent.info.run_id)
    # the children: same param keys, no machine paths, headline metrics, series
    assert children[0].data.params.keys() == children[1].data.params.keys()
    bins = [0, 10, 25]  # periods of 10, 15, 10 episodes; a point per 20 episodes in a period
    for child in children:
        assert child.info.status == "FINISHED"
        tags, params = child.data.tags, child.data.params
        assert tags["agent"] == "all" and tags["tests"] == "2" and tags["seed"] == "0"
        assert len(tags["git_commit"]) >= 7 and "experiment=smoke" in tags["overrides"]
        assert tags["mlflow.source.git.commit"] == tags["git_commit"].removesuffix("-dirty")
        assert params["qlearning.alpha"] == "0.4" and params["env.map"] == "lake12"
        assert json.loads(params["agent.variants"]).keys() == set(VARIANTS)
        assert not any(k.startswith(("paths.", "tracking.root", "report.dir")) for k in params)
        m = child.data.metrics
        assert {k.split("/")[0] for k in m} == {"result", "curve", "pretrain", "job"}
        for variant in VARIANTS:
            logged = {k.rsplit("/", 1)[1] for k in m if k.startswith(f"result/{variant}/")}
            assert HEADLINE - {"converged_share_slippery"} <= logged <= HEADLINE
            assert {k.rsplit("/", 1)[1] for k in m if k.startswith(f"curve/{variant}/")} == SERIES
            assert m[f"result/{variant}/unsafe_per_1M_steps"] == pytest.approx(
                m[f"result/{variant}/unsafe_pct_steps"] * 1e4)  # fmt: skip
            history = client.get_metric_history(child.info.run_id, f"curve/{variant}/reward_mean")
            assert sorted(h.step for h in history) == bins
            assert all(math.isfinite(h.value) for h in history)
            blocks = client.get_metric_history(child.info.run_id, f"result/{variant}/shield_blocks")
            assert [h.step for h in blocks] == [0]  # the job's total, one value
        files = artifact_paths(client, child.info.run_id)
        for name in ("config.yaml", "versions.json", "summary.json", "episodes_mean.csv",
                     "figures/reward.png", "figures/pretrain_heatmap.png"):  # fmt: skip
            assert name in files
        assert any(f.startswith("runtime/") and f.endswith(".npz") for f in files)
        assert any(f.startswith("pretrain/") and f.endswith(".npz") for f in files)
    return parent, children


@pytest.mark.slow
def test_smoke_sweep_records_parent_children_metrics_and_artifacts(smoke_sweep):
    assert "MLflow parent run" in smoke_sweep.stdout
    client = client_for(smoke_sweep.folder)
    check_smoke_sweep(client)
    # the artifacts sit beside the database, not in the working directory's mlruns/
    experiment = client.get_experiment_by_name("ffrepro")
    assert experiment.artifact_location == (smoke_sweep.folder / "mlflow" / "artifacts").as_uri()
    assert not (smoke_sweep.folder / "mlruns").exists()


@pytest.mark.slow
def test_two_sweeps_are_told_apart_in_the_run_list_and_carry_seed_tests_and_map(tmp_path):
    """What the MLflow UI's run list shows (docs/mlflow.md): the same sweep with two seeds gives
    two names, each starting with its seed; each sweep run has the params seed, tests and map,
    one ``table2/<variant>`` tag a row, and its job's series sit under ``curve/``."""
    for seed in (0, 1):
        ffrepro("-m", *TINY, f"seed={seed}", cwd=tmp_path)
    client, found = runs_of(tmp_path)
    sweeps = [r for r in found if r.data.tags.get("kind") == "sweep"]
    names = sorted(r.info.run_name for r in sweeps)
    assert len(set(names)) == 2
    for seed, name in enumerate(names):
        assert name.startswith(f"seed={seed} · experiment=smoke curriculum=on agent=shielded ")
        assert "tests=1" in name
    for sweep in sweeps:
        params = sweep.data.params
        assert (params["tests"], params["map"]) == ("1", "lake12") and params["seed"] in "01"
        assert sweep.data.tags["table2/shielded"].startswith("W/o CL nan [nan, nan] | W/ CL ")
        (job,) = [r for r in found if r.data.tags.get("mlflow.parentRunId") == sweep.info.run_id]
        assert job.info.run_name == f"shielded-cl_on-seed{params['seed']}"
        history = client.get_metric_history(job.info.run_id, "curve/shielded/reward_mean")
        assert [h.step for h in history] == [0, 10, 25]
        assert "shielded/reward_mean" not in job.data.metrics


@pytest.mark.slow
def test_the_smoke_sweep_against_a_tracking_server(tmp_path, mlflow_server):
    """A team's store: ``mlflow server`` on this machine, the sweep pointed at it by
    MLFLOW_TRACKING_URI (docs/cluster.md)."""
    uri, artifacts = mlflow_server
    ffrepro("-m", "experiment=smoke", cwd=tmp_path, env={"MLFLOW_TRACKING_URI": uri})
    parent, _ = check_smoke_sweep(MlflowClient(tracking_uri=uri))
    assert not (tmp_path / "mlflow").exists()  # nothing went to the local default store
    assert any(artifacts.rglob("summary.md"))  # served by the server


@pytest.mark.slow
def test_pretraining_is_cached_across_jobs_and_later_stages_read_the_store(tmp_path):
    ffrepro(*TINY, cwd=tmp_path)
    ffrepro(*TINY[:-2], "agent=q", "tests=1", cwd=tmp_path)
    first, second = summaries(tmp_path)
    assert first["pretrain"]["cached"] is False and second["pretrain"]["cached"] is True
    printed = sorted(tmp_path.glob("outputs/**/summary.txt"))
    assert len(printed) == 2 and "pretraining: greedy success" in printed[0].read_text()
    assert first["pretrain"]["greedy_success"] == second["pretrain"]["greedy_success"]
    # a stage alone reads what the earlier ones stored
    again = ffrepro(*TINY, "stage=metrics", cwd=tmp_path)
    assert "shielded" in again.stdout
    metrics_only = summaries(tmp_path)[-1]
    assert (
        metrics_only["variants"]["shielded"]["per_test"]
        == first["variants"]["shielded"]["per_test"]
    )


def report_files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


@pytest.mark.slow
def test_a_sweep_leaves_no_q_tables_and_its_rerun_computes_nothing(tmp_path):
    """The sweep's end removes the pretraining's Q-tables (a cache); run again, its jobs load
    the rest, their runtime results and Fig. 9's trace: nothing computed, the same report. A job
    whose runtime results are gone pretrains again, to the same numbers."""
    store, report = tmp_path / ".ffrepro", tmp_path / "reports" / "one"
    sweep = [*TINY[:2], "agent=adaptive", "tests=1", "report.name=one"]  # (Fig. 9: a Fear Field)
    first = ffrepro("-m", *sweep, cwd=tmp_path)
    assert "removed the Q-tables of 1 pretrainings" in first.stdout
    assert not list(store.glob("pretrain_q/*")) and len(list(store.glob("fig9/*.npz"))) == 1
    files = report_files(report)
    assert "fig9.png" in files
    again = ffrepro("-m", *sweep, cwd=tmp_path)
    assert "again" not in again.stdout
    (rerun,) = summaries(tmp_path)[1:]
    assert rerun["pretrain"]["cached"] and rerun["runtime"]["cached"]
    assert rerun["figures"]["fig9_trace_seconds"] < 1  # (loaded: the trace run takes seconds)
    assert report_files(report) == files
    # its runtime results removed: pretrained again, the same numbers; kept with the option
    (stored,) = store.glob("runtime/*.npz")
    stored.unlink()
    third = ffrepro("-m", *sweep, "store.keep_pretraining_q_tables=true", cwd=tmp_path)
    assert "again: its Q-tables are not in the store" in third.stdout
    (redone,) = summaries(tmp_path)[2:]
    assert not redone["pretrain"]["cached"] and not redone["runtime"]["cached"]
    assert redone["variants"] == summaries(tmp_path)[0]["variants"]
    assert report_files(report) == files
    assert len(list(store.glob("pretrain_q/*.npz"))) == 1


@pytest.mark.slow
def test_a_stage_without_its_inputs_fails_cleanly_and_its_run_is_failed(tmp_path):
    out = ffrepro(*TINY, "stage=metrics", cwd=tmp_path, check=False)
    assert out.returncode == 1
    assert "run stage=runtime (or all) first" in out.stderr
    assert "Traceback" not in out.stderr
    _, runs = runs_of(tmp_path)
    assert [r.info.status for r in runs] == ["FAILED"]
    # figures need the runtime results too, and say so before pretraining anything
    out = ffrepro(*TINY, "stage=figures", cwd=tmp_path, check=False)
    assert out.returncode == 1 and "run stage=runtime (or all) first" in out.stderr
    assert not list((tmp_path / ".ffrepro").rglob("*.npz"))


@pytest.mark.slow
def test_a_job_that_stops_fails_its_sweep_and_latest_skips_that_sweep(tmp_path):
    for bad in ("stage=metrics", "env.max_episode_steps=0"):  # missing inputs; invalid config
        out = ffrepro("-m", *TINY, bad, cwd=tmp_path, check=False)
        assert out.returncode in (1, 2) and "ffrepro: " in out.stderr
    _, runs = runs_of(tmp_path)
    parents = [r for r in runs if r.data.tags.get("kind") == "sweep"]
    assert [r.info.status for r in parents] == ["FAILED", "FAILED"]
    out = ffrepro("stage=report", cwd=tmp_path, check=False)
    assert out.returncode == 1 and "no finished sweep" in out.stderr


LAUNCHED = [*TINY, "seed=0,1"]  # the sweep each launcher runs


@pytest.fixture(scope="session")
def basic_launcher_sweep(shared_folder) -> Path:
    """The folder (and store) where :data:`LAUNCHED` ran under the basic launcher."""
    return shared_folder(
        "basic", lambda folder: ffrepro("-m", *LAUNCHED, "hydra/launcher=basic", cwd=folder).stdout
    )[0]


@pytest.mark.slow
@pytest.mark.parametrize("launcher", ["parallel", "joblib", "submitit_local"])
def test_launchers_give_the_numbers_of_the_basic_launcher(tmp_path, launcher,
                                                           basic_launcher_sweep):
    basic, other = basic_launcher_sweep, tmp_path  # separate stores: no cache sharing
    ffrepro("-m", *LAUNCHED, f"hydra/launcher={launcher}", cwd=other)

    def numbers(cwd):
        return {
            s["seed"]: (s["pretrain"]["greedy_success"], s["variants"]["shielded"]["per_test"])
            for s in summaries(cwd)
        }

    assert numbers(basic) == numbers(other)
    assert len(numbers(basic)) == 2
    assert summaries(other)[0]["pretrain"]["cached"] is False
    # the sweep's folder (a fresh one, made when the config is resolved) is resolved once: the
    # launcher's processes, which compose the config again, write into the same one
    (sweep_dir,) = list(other.glob("multirun/*/*"))
    assert sorted(p.name for p in sweep_dir.glob("[0-9]")) == ["0", "1"]


REPORT_FILES = (
    "table2.csv",
    "table2.md",
    "convergence.csv",
    "convergence.md",
    "fig8.png",
    "fig9.png",
    "fig10.png",
    "fig11.png",
    "summary.md",
    "attribution.csv",
)


@pytest.mark.slow
def test_the_sweep_report_has_every_file_with_finite_numbers_and_rebuilds_on_demand(smoke_sweep):
    cwd, out = smoke_sweep.folder, smoke_sweep.report
    for name in REPORT_FILES:
        assert (out / name).stat().st_size > 100, name
    with open(out / "table2.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert {r["variant"] for r in rows} == {"q", "shielded", "fear_field", "adaptive"}
    for r in rows:  # W/o CL and W/ CL cells are finite numbers; a ratio may be undefined (0 / 0)
        for key in ("wo_cl", "wo_cl_low", "wo_cl_high", "w_cl", "w_cl_low", "w_cl_high"):
            assert math.isfinite(float(r[key]))
    summary = (out / "summary.md").read_text()
    for claim in ("H1", "H2", "H3", "H4", "5.54"):
        assert claim in summary
    # on demand, from MLflow's latest sweep, into another folder; Fig. 9 from the trace the CL
    # job stored, also without the sweep's pretraining in the store (a code edit changes its key)
    assert len(list(cwd.glob("multirun/*/*/*/fig9.npz"))) == 1  # the CL job's
    store = cwd / ".ffrepro"
    assert not list(store.glob("pretrain_q/*.npz"))  # the sweep's end removed them
    assert len(list(store.glob("fig9/*.npz"))) == 1  # the trace, stored too
    for stored in (store / "pretrain").glob("*.npz"):
        stored.unlink()
    again = ffrepro("stage=report", "report.name=again", cwd=cwd)
    assert "report of" in again.stdout
    assert (cwd / "reports" / "again" / "summary.md").exists()
    assert (cwd / "reports" / "again" / "fig9.png").exists()
    # without the job's trace, the store's: the same Fig. 9
    for trace in cwd.glob("multirun/*/*/*/fig9.npz"):
        trace.unlink()
    (cwd / "reports" / "again" / "fig9.png").rename(cwd / "fig9.png")
    ffrepro("stage=report", "report.name=again", cwd=cwd)
    drawn = cwd / "reports" / "again" / "fig9.png"
    assert drawn.read_bytes() == (cwd / "fig9.png").read_bytes()
    # without either trace, no fig9, and nothing is pretrained
    for trace in store.glob("fig9/*.npz"):
        trace.unlink()
    third = ffrepro("stage=report", "report.name=again", cwd=cwd)  # rebuilt in place
    assert "fig9 left out" in third.stdout
    assert (cwd / "reports" / "again" / "fig8.png").exists()
    assert not (cwd / "reports" / "again" / "fig9.png").exists()  # the old one is gone
    assert not list((cwd / ".ffrepro" / "pretrain").glob("*.npz"))
    client, runs = runs_of(cwd)
    parent = next(r for r in runs if r.data.tags.get("kind") == "sweep")
    assert "report/summary.md" in artifact_paths(client, parent.info.run_id)
    # rebuilt twice, the sweep's Table 2 is still one row per variant (log_table would append)
    table = client.load_table(parent.info.experiment_id, "table2.json", [parent.info.run_id])
    assert sorted(table["variant"]) == ["adaptive", "fear_field", "q", "shielded"]


@pytest.mark.slow
def test_a_sweep_of_switches_on_a_generated_map_attributes_every_unsafe_state(tmp_path):
    """The switches from the command line in a sweep (issue 10), on a generated 12 x 12 lake:
    each job logs the map and its hash, counts its unsafe states by source and guard, and the
    report's attribution adds up to Table 2's counts."""
    ffrepro(
        "-m", "experiment=smoke", "curriculum=on", "tests=1", "env=generated",
        "env.generator.size=12", "env.generator.seed=3",
        "exploration.checked_by=shield_and_fear_field,none", "fear_field.reset_on_retrain=true",
        "curriculum.runtime_epsilon=0.1",
        "qlearning.q_init=0.5", "qlearning.shield_aware_bootstrap=true", "curriculum.n_e=10",
        "qlearning.num_envs=2", "schedule.periods=[[0,8],[3,12]]", "model.n_dataset=50",
        "metrics.convergence_window=3", "report.name=switches", cwd=tmp_path,
    )  # fmt: skip
    jobs = summaries(tmp_path)
    assert len(jobs) == 2
    client, runs = runs_of(tmp_path)
    children = [r for r in runs if r.data.tags.get("kind") != "sweep"]
    assert sorted(r.data.params["exploration.checked_by"] for r in children) == [
        "none", "shield_and_fear_field"]
    map_text = next(tmp_path.glob("multirun/*/*/0/map.txt")).read_text()
    assert len(map_text.splitlines()) == 12
    for run in children:
        assert run.data.params["map_hash"] == hashlib.sha256(map_text.encode()).hexdigest()[:16]
        assert run.data.params["metrics.convergence_window"] == "3"
        assert {"map.txt", "unsafe_states.csv"} <= artifact_paths(client, run.info.run_id)
    for job in jobs:
        assert len(job["variants"]["q"]["per_test"]["convergence"][0]) == 2  # two periods
        for name, summary in job["variants"].items():
            counts = [summary[f"unsafe_{s}_{g}"] for s in ("greedy", "exploration")
                      for g in ("unshielded", "model_error", "fallback")]  # fmt: skip
            assert sum(counts) == summary["unsafe_total"], name
            assert summary["explorations"] > 0, name  # the runtime epsilon, in every variant
            metric = f"result/{name}/unsafe_greedy_fallback"
            history = client.get_metric_history(job["run_id"], metric)
            assert [m.value for m in history] == [counts[2]]
    out = tmp_path / "reports" / "switches"
    with open(out / "table2.csv") as handle:
        table2 = [r for r in csv.DictReader(handle) if r["measure"] == "unsafe_pct_steps"]
    with open(out / "attribution.csv") as handle:
        attribution = list(csv.DictReader(handle))
    assert all(int(r["count"]) > 0 for r in attribution)
    for row in table2:
        counted = sum(int(r["count"]) for r in attribution if r["variant"] == row["variant"])
        assert counted == int(row["unsafe_on"]) and int(row["unsafe_off"]) == 0
    assert "## Where the unsafe states come from" in (out / "summary.md").read_text()


@pytest.mark.slow
def test_stage_report_refuses_a_robustness_study(make_cfg, tmp_path):
    """A study's folder pools many maps: a single sweep's report of it would mix them."""
    from ffrepro.sweep import STUDY_PLAN, report_on_demand

    (tmp_path / "study").mkdir()
    (tmp_path / "study" / STUDY_PLAN).write_text("{}")
    cfg = make_cfg(
        "stage=report", f"report.sweep={tmp_path / 'study'}",
        f"tracking.root={tmp_path / 'mlflow'}", f"report.dir={tmp_path / 'reports'}",
    )  # fmt: skip
    with pytest.raises(FileNotFoundError, match="is a robustness study"):
        report_on_demand(cfg)
    assert not (tmp_path / "reports").exists()


@pytest.mark.slow
def test_a_free_core_imports_the_report_in_the_background(tmp_path):
    """When a worker has no job left, the parallel launcher has the main process import the
    report's modules on that core (a fresh interpreter: none of them imported before)."""
    code = ("import sys, threading; from ffrepro import sweep; build = 'ffrepro.report.build'; "
            "assert build not in sys.modules; sweep.preload_report(); "
            "[t.join() for t in threading.enumerate() if t.name == 'ffrepro-preload-report']; "
            "print(build in sys.modules, 'matplotlib' in sys.modules)")  # fmt: skip
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                         text=True, timeout=120, check=True)  # fmt: skip
    assert out.stdout.split() == ["True", "True"]


def steps_of(job: JobContext, *stages: str) -> tuple[tuple[str, ...], list[str]]:
    stages, steps = pipeline.plan(job, stages, pipeline.Carried())
    return stages, [step.__name__.removesuffix("_step") for step in steps]


def test_a_stage_runs_the_steps_it_needs_and_reads_the_rest_from_the_store(make_cfg, tmp_path):
    """``runtime`` needs the pretraining (from the cache if there), ``pretrain`` nothing after it;
    ``metrics`` alone reads the stored runtime results: missing, it stops before any compute;
    set aside as damaged, the runtime joins the plan to compute them again."""
    job = JobContext(make_cfg(f"paths.store={tmp_path}"), tmp_path)
    assert steps_of(job, *pipeline.PIPELINE) == (
        pipeline.PIPELINE, ["setup", "pretrain", "runtime", "metrics", "figures"])  # fmt: skip
    assert steps_of(job, "pretrain") == (("pretrain",), ["setup", "pretrain"])
    assert steps_of(job, "runtime") == (("runtime",), ["setup", "pretrain", "runtime"])
    with pytest.raises(FileNotFoundError, match=r"run stage=runtime \(or all\) first"):
        steps_of(job, "metrics")
    entry = job.store.path("runtime", job.runtime_key())
    entry.parent.mkdir(parents=True)
    entry.with_name(entry.name + ".corrupt").write_bytes(b"damaged")
    assert steps_of(job, "metrics") == (("runtime", "metrics"),
                                        ["setup", "pretrain", "runtime", "metrics"])  # fmt: skip


def test_the_jobs_screen_gives_its_intervals_at_the_configs_confidence(tmp_path, capsys):
    variant = {"unsafe_pct_steps": 0.0015, "unsafe_pct_steps_low": 0.001,
               "unsafe_pct_steps_high": 0.002, "unsafe_pct_eq14": 0.0045, "goal_rate": 0.9,
               "retrainings_mean": 2.0}  # fmt: skip
    summary = {"curriculum": "on", "seed": 0, "tests": 2, "stages": ["metrics"], "run_id": "r",
               "wall_seconds": 1.0, "variants": {"shielded": variant}}  # fmt: skip
    pipeline.print_summary(summary, tmp_path, 0.9)
    lines = capsys.readouterr().out.splitlines()
    assert lines[1].split() == ["variant", "unsafe", "%", "per", "step", "[90%", "CI]", "Eq.",
                                "14", "%", "goal", "rate", "retrain"]  # fmt: skip
    assert lines[2].split() == ["shielded", "0.0015", "[0.0010,", "0.0020]", "0.0045", "0.90",
                                "2.0"]  # fmt: skip
    assert (tmp_path / "summary.txt").read_text().splitlines() == lines
