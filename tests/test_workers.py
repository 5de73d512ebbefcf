"""The parallel launcher's fork server (:mod:`ffrepro.workers`): started only for that launcher,
and a worker forked from it starts with what a job imports loaded and SIGINT and SIGTERM held
(it takes them once its own handlers are in place)."""

from __future__ import annotations

import json
import multiprocessing
import os
import signal
import subprocess
import sys

import pytest

PROBE = '''
import json, signal, sys

def report(conn):
    loaded = [m for m in ("ffrepro.pipeline", "mlflow", "matplotlib") if m in sys.modules]
    held = sorted(int(s) for s in signal.pthread_sigmask(signal.SIG_BLOCK, []))
    conn.send(json.dumps([loaded, held]))
'''

MAIN = '''
import json, sys
from multiprocessing import forkserver
from omegaconf import OmegaConf
from ffrepro import workers

def launcher(target):
    return OmegaConf.create({"hydra": {"launcher": {"_target_": target, "n_jobs": 2}}})

workers.start_early(launcher("hydra._internal.core_plugins.basic_launcher.BasicLauncher"))
started_for_basic = forkserver._forkserver._forkserver_pid is not None
workers.start_early(launcher(workers.LAUNCHER))
import probe
ctx = workers.context()
ours, theirs = ctx.Pipe()
worker = ctx.Process(target=probe.report, args=(theirs,))
worker.start()
print(json.dumps([started_for_basic, ctx.get_start_method(), json.loads(ours.recv())]))
worker.join()
'''


@pytest.mark.skipif("forkserver" not in multiprocessing.get_all_start_methods(),
                    reason="no fork server here: workers are spawned")  # fmt: skip
def test_a_forked_worker_starts_with_a_jobs_imports_and_the_stop_signals_held(tmp_path):
    (tmp_path / "probe.py").write_text(PROBE)
    env = os.environ | {"PYTHONPATH": str(tmp_path), "MLFLOW_DISABLE_TELEMETRY": "true"}
    out = subprocess.run([sys.executable, "-c", MAIN], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=120)  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    started_for_basic, method, (loaded, held) = json.loads(out.stdout)
    assert started_for_basic is False
    assert method == "forkserver"
    assert loaded == ["ffrepro.pipeline", "mlflow", "matplotlib"]
    assert {int(signal.SIGINT), int(signal.SIGTERM)} <= set(held)


@pytest.mark.parametrize("n_jobs, ok", [(2, True), (-1, True), (0, False), (-2, False),
                                        ("two", False), (True, False), (1.0, False)])  # fmt: skip
def test_a_number_of_workers_is_a_whole_number_of_at_least_one_or_minus_one(n_jobs, ok):
    from ffrepro.workers import bad_n_jobs

    why = bad_n_jobs(n_jobs)
    assert (why is None) == ok
    assert ok or why == (f"hydra.launcher.n_jobs={n_jobs!r}: must be an integer >= 1 (or -1: one "
                         "per core)")  # fmt: skip


HELD = """
import signal, sys
import ffrepro.worker_imports
held = signal.pthread_sigmask(signal.SIG_BLOCK, [])
print(int(signal.SIGINT) in map(int, held), int(signal.SIGTERM) in map(int, held),
      all(m in sys.modules for m in ("ffrepro.pipeline", "ffrepro.report.plots", "mlflow")))
"""


def test_the_fork_servers_imports_hold_the_stop_signals_and_load_what_a_job_imports():
    env = os.environ | {"MLFLOW_DISABLE_TELEMETRY": "true"}
    out = subprocess.run([sys.executable, "-c", HELD], env=env, capture_output=True, text=True,
                         timeout=120)  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.split() == ["True", "True", "True"]
