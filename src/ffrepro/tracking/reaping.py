"""Runs left behind (issue 13): every run carries the ``host`` and ``pid`` that opened it, and the
process's identity (``/proc``: boot, pid namespace, start time), so that a run left RUNNING by a
process that no longer exists (SIGKILL, a power cut) is marked KILLED the next time ffrepro uses
the store; and the runs of a launcher's workers, or of a SLURM job that SLURM ended, are ended
from the sweep's main process.

Each function takes an ``MlflowClient`` (:func:`ffrepro.tracking.runs.client`): only
:mod:`ffrepro.tracking.runs` imports MLflow.
"""

from __future__ import annotations

import os
import socket
import sys
from contextlib import contextmanager
from pathlib import Path

from filelock import FileLock

from ffrepro.tracking.interrupts import KILLED, killed


@contextmanager
def store_lock(uri: str):
    """A file lock beside an SQLite store (``<db>.lock``): the first use of a fresh file creates
    its tables, and two reapers must not both end a run; nothing for other stores."""
    if not uri.startswith("sqlite:///"):
        yield
        return
    with FileLock(uri.removeprefix("sqlite:///") + ".lock"):
        yield


def _process_key(pid: int) -> str | None:
    """What tells a process apart from a later one with the same pid on this host: the boot,
    the pid namespace and the process's start time (Linux); None where it cannot be read."""
    try:
        boot = Path("/proc/sys/kernel/random/boot_id").read_text().strip()
        namespace = os.readlink(f"/proc/{pid}/ns/pid")
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return f"{boot}/{namespace}/{fields[19]}"  # field 22 of stat: start time since boot


def process_tags() -> dict[str, str]:
    """Tags naming the process that opens a run (read by :func:`reap_dead_runs`), and in a SLURM
    job its id as submitit names it (``<array job>_<task>``; read by :func:`end_slurm_job_runs`)."""
    tags = {
        "host": socket.gethostname(),
        "pid": str(os.getpid()),
        "process": _process_key(os.getpid()) or "",
    }
    env = os.environ
    if "SLURM_ARRAY_JOB_ID" in env:
        tags["slurm_job"] = f"{env['SLURM_ARRAY_JOB_ID']}_{env.get('SLURM_ARRAY_TASK_ID', '0')}"
    elif "SLURM_JOB_ID" in env:
        tags["slurm_job"] = env["SLURM_JOB_ID"]
    return tags


def _gone(pid: int, key: str) -> bool:
    """True only when the process recorded as ``pid``/``key`` on this host surely ended."""
    own = _process_key(os.getpid())
    if own and key:
        boot, namespace, _ = key.split("/", 2)
        own_boot, own_namespace, _ = own.split("/", 2)
        if boot != own_boot:
            return True  # the machine rebooted since
        if namespace != own_namespace:
            return False  # another container with this host name: cannot tell
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        pass  # alive, another user's
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        state = ""
    return state == "Z" or bool(key) and _process_key(pid) not in (None, key)


def reap_dead_runs(client, experiment_id: str) -> list[str]:
    """Mark KILLED the RUNNING runs of ``experiment_id`` whose process, on this host, ended
    without closing them; say so in one line each. Returns their ids."""
    host = socket.gethostname()
    query = f"attributes.status = 'RUNNING' and tags.host = '{host}'"
    reaped = []
    for run in client.search_runs([experiment_id], query, max_results=1000):
        pid = run.data.tags.get("pid", "")
        if not pid.isdigit() or not _gone(int(pid), run.data.tags.get("process", "")):
            continue
        if not _kill_if_running(client, run.info.run_id):
            continue  # its process ended it (FINISHED, FAILED) after the search: leave it so
        reaped.append(run.info.run_id)
        print(
            f"ffrepro: MLflow run {run.info.run_name} ({run.info.run_id}) was left RUNNING by "
            f"process {pid}, which has ended: marked KILLED",
            file=sys.stderr,
        )
    return reaped


def _kill_if_running(client, run_id: str) -> bool:
    """End ``run_id`` KILLED if it is still RUNNING now, read afresh under the store's lock (so
    that two reapers do not both write). Called once its process is gone: nothing else ends it
    after this read."""
    with store_lock(client.tracking_uri):
        if client.get_run(run_id).info.status != "RUNNING":
            return False
        client.set_terminated(run_id, KILLED)
    return True


def note_killed_job_runs(client, parent: str | None, experiment_name: str) -> None:
    """A launcher's interrupt: the job runs of the sweep's parent run ``parent`` its workers
    ended KILLED, and any they left RUNNING (ended KILLED now), into the one line that says so.
    A store that fails is said in a line of its own."""
    if parent is None:
        return
    try:
        experiment = client.get_experiment_by_name(experiment_name)
        query = f"tags.mlflow.parentRunId = '{parent}'"
        found = client.search_runs([experiment.experiment_id], query, max_results=1000)
        for run in reversed(found):  # (search_runs gives the newest first: the oldest first here)
            if run.info.status == "RUNNING" and not _kill_if_running(client, run.info.run_id):
                continue  # it ended meanwhile
            if run.info.status in (KILLED, "RUNNING"):
                killed(run.info.run_id)
    except Exception as err:  # the store may be what failed: the line says what it can
        print(f"ffrepro: could not read the sweep's job runs: {err}", file=sys.stderr)


def end_slurm_job_runs(client, parent: str | None, experiment_name: str,
                       slurm_job: str) -> list[str]:  # fmt: skip
    """The job runs of the sweep's parent run ``parent`` of the SLURM job ``slurm_job``, which
    SLURM ended: one the job left RUNNING (killed) is marked KILLED now. Returns ``MLflow run <id>
    ended <status>`` each. A store that fails is said in the list."""
    if parent is None:
        return []
    try:
        experiment = client.get_experiment_by_name(experiment_name)
        query = f"tags.mlflow.parentRunId = '{parent}' and tags.slurm_job = '{slurm_job}'"
        ended = []
        for run in client.search_runs([experiment.experiment_id], query, max_results=1000):
            status = run.info.status
            if status == "RUNNING":
                client.set_terminated(run.info.run_id, KILLED)
                status = f"{KILLED} (left RUNNING)"
            ended.append(f"MLflow run {run.info.run_id} ended {status}")
        return ended
    except Exception as err:  # the store may be what failed: the line says what it can
        return [f"its MLflow runs could not be read ({err})"]
