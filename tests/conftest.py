import dataclasses
import fcntl
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from ffrepro.context import JobContext
from ffrepro.report.jobs import JobData

os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")  # as the CLI sets it (ffrepro.__main__)

CONF = Path(__file__).resolve().parents[1] / "conf"


def pytest_collection_modifyitems(items):
    """The slow tests first, each file's in its order: pytest-xdist's workers then share the long
    ones from the start and the short ones fill in at the end. In file order the warm-up's cold
    compile (tests/test_warmup.py, about 2 minutes) came among the last, where one worker
    could be left running it alone (.ci/run: 939 s at a765b82, 789 s with this and worksteal)."""
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)


@pytest.fixture(scope="module")
def mlflow_server(tmp_path_factory):
    """``(uri, artifacts folder)`` of an ``mlflow server`` on 127.0.0.1 (a free port), a team's
    or a cluster's store (docs/cluster.md), for the module's tests."""
    folder = tmp_path_factory.mktemp("mlflow-server")
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    uri = f"http://127.0.0.1:{port}"
    server = subprocess.Popen(
        [sys.executable, "-m", "mlflow", "server", "--host", "127.0.0.1", "--port", str(port),
         "--workers", "1", "--backend-store-uri", f"sqlite:///{folder / 'server.db'}",
         "--artifacts-destination", str(folder / "artifacts")],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 120
        while True:
            try:
                with urllib.request.urlopen(f"{uri}/health", timeout=2) as answer:
                    if answer.status == 200:
                        break
            except OSError:
                assert server.poll() is None, "mlflow server exited"
                assert time.monotonic() < deadline, "mlflow server did not start in 120 s"
                time.sleep(0.5)
        yield uri, folder / "artifacts"
    finally:  # the server's worker processes are in its session: end them all
        os.killpg(server.pid, signal.SIGTERM)
        try:
            server.wait(timeout=15)
        except subprocess.TimeoutExpired:
            os.killpg(server.pid, signal.SIGKILL)
            server.wait(timeout=15)


@dataclasses.dataclass(frozen=True)
class Ran:
    """A sweep run once for the whole run: its working folder (the MLflow and result stores are
    there), what it printed, its report's folder."""

    folder: Path
    stdout: str
    report: Path


def _shared_folder(tmp_path_factory, name: str, make) -> tuple[Path, str]:
    """The folder ``name`` that ``make(folder)`` fills once for the whole run, and what ``make``
    returned. Under pytest-xdist (``-n 2``, as CI runs the suite) each worker has a session of its
    own: the first worker that asks makes it, under a lock in their common temporary folder, and
    the other waits for it, then reads it (pytest-xdist's pattern for a session fixture; its
    ``xdist_group`` marks, which would pin every test that reads it to one worker, have no effect
    with pytest 9.2)."""
    root = tmp_path_factory.getbasetemp()
    if "PYTEST_XDIST_WORKER" in os.environ:
        root = root.parent
    folder, made = root / name, root / f"{name}.made"
    with open(root / f"{name}.lock", "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # (released as the file closes)
        if not made.exists():
            shutil.rmtree(folder, ignore_errors=True)
            folder.mkdir()
            made.write_text(make(folder))
    return folder, made.read_text()


def _ran_once(tmp_path_factory, name: str, *args: str) -> Ran:
    from test_pipeline import ffrepro  # the CLI in a subprocess

    def run(folder: Path) -> str:  # what it printed, and its report (before a test adds others)
        out = ffrepro("-m", *args, cwd=folder)
        (report,) = (folder / "reports").iterdir()
        return json.dumps({"stdout": out.stdout, "report": report.name})

    folder, made = _shared_folder(tmp_path_factory, name, run)
    ran = json.loads(made)
    return Ran(folder, ran["stdout"], folder / "reports" / ran["report"])


# Sweeps that several tests check, each a different part of what it left: run once a run (by
# either xdist worker). A test that changes a file in one changes none that another test reads.


@pytest.fixture(scope="session")
def shared_folder(tmp_path_factory):
    """``shared_folder(name, make)``: the folder ``name`` that ``make(folder)`` fills once for the
    whole run, by either xdist worker, and what ``make`` returned."""
    return lambda name, make: _shared_folder(tmp_path_factory, name, make)


@pytest.fixture(scope="session")
def smoke_sweep(tmp_path_factory) -> Ran:
    """``python -m ffrepro -m experiment=smoke`` (its report in reports/<sweep folder>)."""
    return _ran_once(tmp_path_factory, "smoke-sweep", "experiment=smoke")


@pytest.fixture(scope="session")
def robustness_smoke_study(tmp_path_factory) -> Ran:
    """``python -m ffrepro -m experiment=robustness_smoke`` (reports/robustness_smoke)."""
    return _ran_once(tmp_path_factory, "robustness-smoke", "experiment=robustness_smoke")


@pytest.fixture
def make_cfg():
    """Compose the project config with overrides, as the CLI would (without running it)."""

    def make(*overrides):
        with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
            return compose("config", overrides=list(overrides))

    return make


@pytest.fixture
def job_of(make_cfg):
    """``job_of(*overrides)``: the :class:`~ffrepro.context.JobContext` of the config with
    ``overrides`` (no store: nothing runs)."""

    def job(*overrides):
        return JobContext(make_cfg("paths.store=/nonexistent", *overrides), None)

    return job


# Hand-made jobs of a sweep (ffrepro.report.jobs.JobData), for the report's bookkeeping and tables.
SWITCHES = {
    "q": {"shield": False, "fear_field": False, "adaptive_exploration": False},
    "shielded": {"shield": True, "fear_field": False, "adaptive_exploration": False},
    "fear_field": {"shield": True, "fear_field": True, "adaptive_exploration": False},
    "adaptive": {"shield": True, "fear_field": True, "adaptive_exploration": True},
    "shielded_adaptive": {"shield": True, "fear_field": False, "adaptive_exploration": True},
}


def job(folder, variants, seed=0, curriculum="on", alpha=0.4, unsafe=None):
    """A job of ``tests = 2`` whose variants reached ``unsafe[name]`` unsafe states in test 0."""
    unsafe = unsafe or {}
    cfg = OmegaConf.create({
        "seed": seed, "qlearning": {"alpha": alpha}, "curriculum": {"name": curriculum},
        "agent": {"variants": {name: SWITCHES[name] for name in variants}},
    })  # fmt: skip
    summary = {"seed": seed, "curriculum": curriculum, "tests": 2, "variants": {
        name: {"unsafe_total": unsafe.get(name, 0),
               "per_test": {measure: [unsafe.get(name, 0) / 1000, 0.0]
                            for measure in ("unsafe_pct_steps", "unsafe_pct_eq14")}}
        for name in variants
    }}  # fmt: skip
    curves = {name: {"reward": np.zeros(3)} for name in variants}
    return JobData(folder=Path(folder), summary=summary, cfg=cfg, curves=curves, pretraining={})


PERIODS = [[0, 10], [3, 10], [2, 10], [3, 10]]  # P1 is the paper's 0 -> 3 change, P3 is not


def attributed(folder, curriculum, states, seed=0, also=("shielded",)):
    """A job whose unsafe states are ``states``: (variant, period, source, guard) each; the
    variants ``also`` ran too."""
    names = sorted({s[0] for s in states} | set(also))
    j = job(folder, names, seed=seed, curriculum=curriculum,
            unsafe={n: sum(s[0] == n for s in states) for n in names})  # fmt: skip
    j.cfg.schedule = {"periods": PERIODS}
    return dataclasses.replace(j, unsafe_states=[
        {"variant": v, "test": 0, "episode": 10 * p + i, "period": p, "slip": PERIODS[p][0],
         "steps_since_change": 5 * i, "source": source, "guard": guard}
        for i, (v, p, source, guard) in enumerate(states)
    ])  # fmt: skip



@pytest.fixture
def sweep_job():
    """``sweep_job(folder, variants, seed=0, curriculum="on", alpha=0.4, unsafe=None)``: a job of
    2 tests whose variants reached ``unsafe[name]`` unsafe states in test 0."""
    return job


@pytest.fixture
def attributed_job():
    """``attributed_job(folder, curriculum, states, seed=0, also=("shielded",))``: a job whose
    unsafe states are ``states``, (variant, period, source, guard) each, on :data:`PERIODS`."""
    return attributed
