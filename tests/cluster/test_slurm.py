"""The cluster path on a real one-node SLURM cluster (``tests/cluster/start-slurm.sh``, which
``.ci/run`` calls): ``pipelines/cluster.sh`` exactly, its jobs logging to an ``mlflow server``,
the store on a folder every "node" sees (docs/cluster.md)."""

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
from mlflow.tracking import MlflowClient

ROOT = Path(__file__).resolve().parents[2]


def _slurm_up() -> bool:
    try:
        return subprocess.run(["sinfo", "-h"], capture_output=True, timeout=20).returncode == 0
    except (OSError, subprocess.SubprocessError):
        return False


pytestmark = pytest.mark.skipif(
    not _slurm_up(),
    reason="no SLURM reachable (sinfo fails): bash tests/cluster/start-slurm.sh starts one (root, "
    "apt-get)",
)

# the test cluster's partition; one CPU a job, so that the node's two run two jobs at once
SITE = {"PARTITION": "debug", "CPUS": "1", "MEM_GB": "2", "TIMEOUT_MIN": "10"}


def env_for(**extra) -> dict:
    return {k: v for k, v in os.environ.items() if k != "MLFLOW_TRACKING_URI"} | extra


def cluster(uri: str, store: Path, *overrides: str, **site) -> subprocess.Popen:
    """``pipelines/cluster.sh overrides`` (SLURM exports this environment, PYTHONPATH too)."""
    return subprocess.Popen(
        ["bash", str(ROOT / "pipelines" / "cluster.sh"), *overrides], cwd=ROOT,
        env=env_for(MLFLOW_TRACKING_URI=uri, FFREPRO_STORE=str(store), **SITE | site),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip


def finished(process: subprocess.Popen, timeout: float) -> tuple[int, str]:
    _, err = process.communicate(timeout=timeout)
    return process.returncode, err


def slurm_states(sweep: Path) -> dict[str, str]:
    """SLURM's state of each job submitit ran for the sweep (its ``.submitit/<job id>``)."""
    ids = [p.name for p in (sweep / ".submitit").iterdir() if p.is_dir() and "_" in p.name]
    out = subprocess.run(["sacct", "-n", "-X", "-P", "-o", "JobID,State", "-j", ",".join(ids)],
                         capture_output=True, text=True, check=True).stdout  # fmt: skip
    states = dict(line.split("|", 1) for line in out.splitlines())
    return {i: states.get(i, "not in sacct") for i in ids}


def sweep_runs(client: MlflowClient, sweep: Path):
    """The sweep's parent run and its job runs on the server."""
    parent = (sweep / "mlflow_parent_run_id").read_text().strip()
    experiments = [e.experiment_id for e in client.search_experiments()]
    children = client.search_runs(experiments, f"tags.mlflow.parentRunId = '{parent}'")
    return client.get_run(parent), children


@pytest.mark.slow
@pytest.mark.parametrize("experiment, local", [("smoke", "smoke_sweep"),
                                               ("robustness_smoke", "robustness_smoke_study")])
def test_a_sweep_on_slurm_reaches_the_server_and_gives_the_local_tables(
    tmp_path, mlflow_server, experiment, local, request
):
    """The sweep on SLURM, and its ``local`` run on this machine (the default parallel launcher,
    the embedded store: conftest.py's, which other tests check too)."""
    uri, _ = mlflow_server
    local = request.getfixturevalue(local).report
    reports = [f"experiment={experiment}", f"report.name={experiment}"]
    sweep, shared = tmp_path / "sweep", tmp_path / "shared"  # (every node sees /tmp here)
    code, err = finished(cluster(uri, shared / "store", *reports, f"hydra.sweep.dir={sweep}",
                                 f"report.dir={shared / 'reports'}"), 900)  # fmt: skip
    assert code == 0, err
    jobs = sorted(p.parent.name for p in sweep.glob("*/summary.json"))
    states = slurm_states(sweep)
    assert len(states) == len(jobs) > 1 and set(states.values()) == {"COMPLETED"}, states
    parent, children = sweep_runs(MlflowClient(uri), sweep)
    assert parent.info.status == "FINISHED"
    assert sorted(r.info.status for r in children) == ["FINISHED"] * len(jobs)
    assert {r.data.tags["slurm_job"] for r in children} == set(states)  # each run's SLURM job
    tables = sorted(p.name for p in local.glob("*.csv"))
    assert "table2.csv" in tables
    for name in tables:
        on_slurm = shared / "reports" / experiment / name
        assert on_slurm.read_bytes() == (local / name).read_bytes(), name


@pytest.mark.slow
def test_a_cancelled_job_and_one_past_its_time_limit_end_their_runs(tmp_path, mlflow_server):
    """Two jobs that would run for hours (``model.epochs``) under a one-minute limit, without
    submitit's warning signal before it (``signal_delay_s=0``: SLURM's SIGTERM at the limit):
    SLURM cancels one (``scancel``) once both runs are open, the other runs past its limit. Each
    run ends KILLED or FAILED, each job in one line of the sweep, whose parent run fails."""
    uri, _ = mlflow_server
    client = MlflowClient(uri)
    sweep = tmp_path / "sweep"
    process = cluster(uri, tmp_path / "store", "experiment=smoke", "model.epochs=100000",
                      "tests=20",
                      "hydra.launcher.signal_delay_s=0", f"hydra.sweep.dir={sweep}",
                      f"report.dir={tmp_path}", TIMEOUT_MIN="1")  # fmt: skip
    try:
        deadline = time.monotonic() + 300
        while True:  # both jobs' runs open
            assert process.poll() is None, process.communicate()[1]
            assert time.monotonic() < deadline, "the jobs' runs did not open in 300 s"
            if (sweep / "mlflow_parent_run_id").exists():
                _, runs = sweep_runs(client, sweep)
                if len(runs) == 2 and all(r.info.status == "RUNNING" for r in runs):
                    break
            time.sleep(2)
        cancelled = next(r.data.tags["slurm_job"] for r in runs
                         if r.data.tags["curriculum"] == "off")  # fmt: skip
        subprocess.run(["scancel", cancelled], check=True)
        code, err = finished(process, 300)
    finally:
        if process.poll() is None:
            process.send_signal(signal.SIGTERM)
            process.wait(60)
            subprocess.run(["scancel", "--name=ffrepro"])
    assert code == 1, err
    parent, runs = sweep_runs(client, sweep)
    assert parent.info.status == "FAILED"
    assert len(runs) == 2 and {r.info.status for r in runs} <= {"KILLED", "FAILED"}, err
    lines = [line for line in err.splitlines() if line.startswith("ffrepro: job")]
    assert len(lines) == 2, err
    by_job = {r.data.tags["slurm_job"]: r for r in runs}
    for line in lines:
        job = line.split("SLURM job ")[1].split()[0]
        assert f"MLflow run {by_job[job].info.run_id} ended {by_job[job].info.status}" in line
        assert f"ended {'CANCELLED' if job == cancelled else 'TIMEOUT'}" in line
    assert "Traceback" not in err
