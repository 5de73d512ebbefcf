"""MLflow tracking: one parent run per multirun, one child run per job (method §10, issue 4).

The only module that imports MLflow (a test scans the source), on first use: a process that opens
no run (``stage=map``, a config error) does not pay its seconds of imports. The stages return what
to log as a :class:`Logged` value and :func:`log` writes it in as few batches as MLflow takes.

The default store is embedded: SQLite at an absolute path with the artifacts beside it
(``<tracking.root>/mlflow.db`` and ``<tracking.root>/artifacts``), since MLflow >= 3.13 refuses
the ``./mlruns`` file store and its own default depends on the working directory.
``MLFLOW_TRACKING_URI`` overrides it. Telemetry is off.

Reliability (issue 13): a tracking server that does not answer stops ffrepro at once with one line
(:func:`check_reachable`); the embedded store is created under a file lock, so concurrent first
uses do not race on its tables. Every run carries the ``host`` and ``pid`` that opened it: SIGINT
and SIGTERM end this process's open runs KILLED (:func:`stop_on_signals`), and a run left RUNNING
by a process that no longer exists (SIGKILL, a power cut) is marked KILLED the next time ffrepro
uses the store (:func:`reap_dead_runs`).
"""

from __future__ import annotations

import gc
import json
import math
import os
import platform
import signal
import socket
import subprocess
import sys
import time
import traceback
import urllib.error
import urllib.parse
import urllib.request
from collections.abc import Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING

from filelock import FileLock
from omegaconf import DictConfig, OmegaConf, open_dict

from ffrepro.metrics import PCT_TO_PER_MILLION

if TYPE_CHECKING:
    from mlflow.tracking import MlflowClient

PARENT_FILE = "mlflow_parent_run_id"
PACKAGES = (
    "numpy",
    "torch",
    "numba",
    "gymnasium",
    "hydra-core",
    "omegaconf",
    "mlflow",
    "seaborn",
    "scipy",
)


# The user's own store, read once: mlflow.set_tracking_uri() exports MLFLOW_TRACKING_URI itself.
USER_URI = os.environ.get("MLFLOW_TRACKING_URI")

#: Bounds on MLflow's HTTP calls to a tracking server, unless the environment sets them: MLflow's
#: own (120 s a try, 7 retries with backoff) let a stalled server hang a job for over 15 minutes.
#: With these a call gives up within about a minute (3 tries of 15 s, backoff 1 s and 2 s).
HTTP_BOUNDS = {
    "MLFLOW_HTTP_REQUEST_TIMEOUT": "15",
    "MLFLOW_HTTP_REQUEST_MAX_RETRIES": "2",
    "MLFLOW_HTTP_REQUEST_BACKOFF_FACTOR": "1",
}
for _name, _value in HTTP_BOUNDS.items():
    os.environ.setdefault(_name, _value)  # (read by MLflow at each call)


class TrackingError(RuntimeError):
    """The MLflow store cannot be used; ``str()`` is one line naming the setting at fault."""


KILLED, FAILED, FINISHED = "KILLED", "FAILED", "FINISHED"  # MLflow's run statuses


def _mlflow():
    """MLflow, imported on first use (seconds): a process that opens no run does not pay it."""
    import mlflow

    return mlflow


def _client(uri: str | None = None) -> MlflowClient:
    from mlflow.tracking import MlflowClient

    return MlflowClient(uri)


def import_client() -> None:
    """Import everything a job's first MLflow call imports (MLflow, and for an SQLite store its
    SQLAlchemy store and migrations): what the parallel launcher's fork server imports for its
    workers (:mod:`ffrepro.worker_imports`), and ``python -m ffrepro.bench`` times."""
    _mlflow()
    import mlflow.store.tracking.sqlalchemy_store  # noqa: F401


def tracking_uri(root: str | Path) -> str:
    if USER_URI:
        return USER_URI
    root = Path(root).expanduser().resolve()
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        where = "FFREPRO_MLFLOW" if os.environ.get("FFREPRO_MLFLOW") else "tracking.root"
        raise TrackingError(
            f"{where}={root}: cannot create the MLflow store there ({err.strerror or err})"
        ) from None
    return f"sqlite:///{root / 'mlflow.db'}"


def setup(tracking: DictConfig) -> str:
    """Point MLflow at the store; return the experiment id (created on first use).

    Raises :class:`TrackingError` when the store cannot be used. Runs that dead processes of
    this host left RUNNING are marked KILLED here.
    """
    name = tracking.experiment
    if not isinstance(name, str) or not name.strip():
        raise TrackingError(f"tracking.experiment={name!r}: must be a name (not empty)")
    uri = tracking_uri(tracking.root)
    check_reachable(uri)
    db = Path(uri.removeprefix("sqlite:///")) if uri.startswith("sqlite:///") else None
    if db is not None and db.is_file() and db.stat().st_size == 0:
        print(f"ffrepro: warning: the MLflow database {db} is empty (0 bytes): a new history "
              "starts in it", file=sys.stderr)  # fmt: skip
    _mlflow().set_tracking_uri(uri)
    try:
        with _store_lock(uri):  # the first use of a fresh SQLite file creates its tables
            client = _client()
            found = client.get_experiment_by_name(tracking.experiment)
            if found is None:
                root = Path(tracking.root).expanduser().resolve()
                location = None if USER_URI else (root / "artifacts").as_uri()
                experiment_id = client.create_experiment(tracking.experiment, location)
            else:
                experiment_id = found.experiment_id
        reap_dead_runs(client, experiment_id)
    except Exception as err:  # (SQLAlchemy's 80 lines, which do not name the file)
        if db is None:
            raise
        reason = str(getattr(err, "orig", None) or err).splitlines()[0]
        raise TrackingError(
            f"{db}: the MLflow database cannot be used ({reason}); move it aside to start a new "
            "history"
        ) from None
    return experiment_id


def git_commit() -> str:
    here = Path(__file__).resolve().parent
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=here,
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=here,
            capture_output=True,
            text=True,
            timeout=10,
        ).stdout
        return commit + ("-dirty" if dirty.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def versions() -> dict[str, str]:
    out = {"python": sys.version.split()[0], "platform": platform.platform()}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


MACHINE_PATHS = ("paths", "report.dir", "tracking.root")  # not params: they differ per machine


def params_of(cfg: DictConfig) -> dict[str, str]:
    """The resolved config as ``a.b.c -> value`` MLflow params, with the same keys in every run:
    the variants are one JSON value (their names differ between agent options), a key that does
    not apply is ``none`` (both curriculum options declare every key), machine-specific paths
    are left out (they are in the run's config.yaml). Long values are cut at 6000 characters."""
    flat: dict[str, str] = {}

    def walk(node, prefix):
        if isinstance(node, dict) and prefix != "agent.variants.":
            for k, v in node.items():
                walk(v, f"{prefix}{k}.")
        elif isinstance(node, dict | list):
            flat[prefix[:-1]] = json.dumps(node, sort_keys=True)
        else:
            flat[prefix[:-1]] = "none" if node is None else str(node)

    portable = cfg.copy()
    with open_dict(portable):
        for key in MACHINE_PATHS:
            section, _, name = key.rpartition(".")
            del (portable[section] if section else portable)[name]
    walk(OmegaConf.to_container(portable, resolve=True), "")
    return {k: v[:6000] for k, v in flat.items()}


def swept_params(overrides: list[str], sweeper_params: dict) -> dict[str, str]:
    """A sweep's overrides (``key=value`` from the command line, then an experiment's sweeper
    params) as MLflow params; ``+``/``~`` prefixes dropped (MLflow refuses them in keys)."""
    params = {}
    for item in overrides:
        key, _, value = item.partition("=")
        params.setdefault(key.lstrip("+~"), value)
    for key, value in (sweeper_params or {}).items():
        params.setdefault(str(key), str(value))
    return params


def sweep_metrics(table2: list[dict]) -> dict[str, float]:
    """Table 2 for the sweep's run: ``table2/<variant>/off|on|ratio`` in the paper's percent of
    performed steps, and ``..._per_1M_steps`` (unsafe states per million steps) beside them, which
    the UI's three decimals do not round away."""
    out = {}
    for row in (r for r in table2 if r["measure"] == "unsafe_pct_steps"):
        for key, column in (("off", "wo_cl"), ("on", "w_cl"), ("ratio", "ratio")):
            value = row[column]
            if not math.isfinite(value):
                continue
            out[f"table2/{row['variant']}/{key}"] = value
            if key != "ratio":
                out[f"table2/{row['variant']}/{key}_per_1M_steps"] = value * PCT_TO_PER_MILLION
    return out


def log_sweep(run_id: str, table2: list[dict], claims: dict[str, str], description: str) -> None:
    """The sweep's results on its parent run: Table 2 as metrics and as a table, the claim
    verdicts as tags ``claim/<id>``, and a description (MLflow's note) holding Table 2."""
    from mlflow.entities import Metric, RunTag

    client = _client()
    metrics = [Metric(k, v, 0, 0) for k, v in sweep_metrics(table2).items()]
    tags = [RunTag(f"claim/{key}", verdict[:5000]) for key, verdict in claims.items()]
    client.log_batch(run_id, metrics=metrics, tags=[*tags, RunTag(NOTE, description)])
    rows = [r for r in table2 if r["measure"] == "unsafe_pct_steps"]
    if rows and TABLE not in {a.path for a in client.list_artifacts(run_id)}:
        # (log_table appends to a table already there: a rebuilt report keeps the first one)
        columns = {key: [r[key] for r in rows] for key in rows[0]}
        client.log_table(run_id, data=columns, artifact_file=TABLE)


def start_sweep(experiment_id: str, name: str, tags: dict[str, str], params: dict[str, str]):
    """Open the sweep's parent run (tagged with this process, see :func:`reap_dead_runs`) with
    its swept params; returns its id. It stays open across the jobs: :func:`end_run` ends it."""
    from mlflow.entities import Param

    client = _client()
    run = client.create_run(experiment_id, run_name=name, tags=tags | process_tags())
    client.log_batch(run.info.run_id, params=[Param(k, v) for k, v in params.items()])
    opened(run.info.run_id)
    return run.info.run_id


def finished_run(experiment_id: str, name: str, parent_id: str, logged: Logged,
                 tags: dict[str, str]) -> str:
    """A child run of ``parent_id`` holding ``logged``, ended FINISHED at once (a calibration
    trial's: its jobs have their own runs); returns its id."""
    client = _client()
    run = client.create_run(experiment_id, run_name=name,
                            tags=tags | {"mlflow.parentRunId": parent_id})  # fmt: skip
    log(run.info.run_id, logged)
    client.set_terminated(run.info.run_id, FINISHED)
    return run.info.run_id


def set_tags(run_id: str, tags: dict[str, str]) -> None:
    from mlflow.entities import RunTag

    _client().log_batch(run_id, tags=[RunTag(k, str(v)[:5000]) for k, v in tags.items()])


def end_run(run_id: str, status: str) -> None:
    """End a run opened with :func:`start_sweep` (``FINISHED``, ``FAILED``, ``KILLED``)."""
    _client().set_terminated(run_id, status)
    closed(run_id)


def latest_sweep(experiment: str) -> tuple[str, str] | None:
    """``(sweep folder, parent run id)`` of the newest finished sweep in ``experiment``."""
    client = _client()
    found = client.get_experiment_by_name(experiment)
    runs = [] if found is None else client.search_runs(
        [found.experiment_id], "tags.kind = 'sweep' and attributes.status = 'FINISHED'",
        order_by=["start_time DESC"], max_results=1,
    )  # fmt: skip
    return (runs[0].data.tags["sweep_dir"], runs[0].info.run_id) if runs else None


def sweep_of_run(run_id: str) -> str | None:
    """The sweep folder of the parent run ``run_id``; None when there is no such run."""
    try:
        return _client().get_run(run_id).data.tags["sweep_dir"]
    except Exception:  # (MLflow raises its own exception, or a KeyError for another run)
        return None


NOTE = "mlflow.note.content"  # the run's description in the UI
TABLE = "table2.json"  # Table 2 as an MLflow table (mlflow.log_table)
GIT_COMMIT = "mlflow.source.git.commit"  # the UI's source version


@contextmanager
def job_run(experiment_id: str, name: str, tags: dict[str, str], parent_id: str | None = None):
    """A run that ends FINISHED, FAILED when the job raises, KILLED when it is interrupted."""
    all_tags = dict(tags) | process_tags()
    all_tags |= {"mlflow.parentRunId": parent_id} if parent_id else {}
    mlflow = _mlflow()
    run = mlflow.start_run(experiment_id=experiment_id, run_name=name, tags=all_tags)
    opened(run.info.run_id)
    try:
        yield run.info.run_id
        raise_pending()  # a signal whose exception Python dropped (it landed in a GC callback)
    except KeyboardInterrupt as err:
        release_interrupted(err)
        try:
            mlflow.end_run(KILLED)
        except Exception:  # still open: stop_on_signals tries again, and says so if it fails
            pass
        else:
            closed(run.info.run_id)
            _KILLED.append(run.info.run_id)
        raise
    except BaseException:
        mlflow.end_run(FAILED)
        closed(run.info.run_id)
        raise
    mlflow.end_run()
    closed(run.info.run_id)


@dataclass
class Logged:
    """What a stage hands to tracking for the job's run: params, one-value metrics, series
    (``name -> (steps, values)``, ``step`` = episode) and files (``(path, folder)``, folder
    None for the top of the run's artifacts). NaN values are left out (undefined).

    ``stored``: files of the result store, which are written once and never changed (a new
    version is a new file): in a local artifact store they are hard links, not copies (a job's
    two entries are 85 MB, a robustness study's about 7 GB)."""

    params: dict[str, str] = field(default_factory=dict)
    metrics: dict[str, float] = field(default_factory=dict)
    series: dict[str, tuple[Sequence[int], Sequence[float]]] = field(default_factory=dict)
    artifacts: list[tuple[Path, str | None]] = field(default_factory=list)
    stored: list[tuple[Path, str | None]] = field(default_factory=list)


def log(run_id: str, logged: Logged) -> None:
    """``logged`` on the run: params, metrics and series in as few batches as MLflow takes (at
    most 1000 values a batch, 100 of them params), then the files."""
    from mlflow.entities import Metric, Param

    now = int(time.time() * 1000)
    metrics = [Metric(k, float(v), now, 0) for k, v in logged.metrics.items() if v == v]
    metrics += [
        Metric(name, float(v), now, int(step))
        for name, (steps, values) in logged.series.items()
        for step, v in zip(steps, values, strict=True)
        if v == v
    ]
    params = [Param(k, str(v)) for k, v in logged.params.items()]
    client = _client()
    while metrics or params:
        batch_params, params = params[:100], params[100:]
        size = 1000 - len(batch_params)
        batch, metrics = metrics[:size], metrics[size:]
        client.log_batch(run_id, metrics=batch, params=batch_params)
    for path, folder in logged.artifacts:
        client.log_artifact(run_id, str(path), folder)
    if logged.stored:
        root = _local_artifacts(client, run_id)
        for path, folder in logged.stored:
            if root is None or not _hard_link(Path(path), root / (folder or "")):
                client.log_artifact(run_id, str(path), folder)


def _local_artifacts(client: MlflowClient, run_id: str) -> Path | None:
    """The run's artifact folder when the artifact store is a local folder (a ``file:`` URI, or
    a bare path: MLflow's default beside a user's ``sqlite:///`` store), else None."""
    artifact_uri = client.get_run(run_id).info.artifact_uri
    uri = urllib.parse.urlparse(artifact_uri)
    if uri.scheme == "file":
        return Path(urllib.request.url2pathname(uri.path))
    return Path(artifact_uri).resolve() if uri.scheme == "" else None


def _hard_link(path: Path, folder: Path) -> bool:
    """``path`` into ``folder`` as a hard link; False where it cannot be one (another file
    system, a file system without links): MLflow then copies it."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        (folder / path.name).unlink(missing_ok=True)
        os.link(path, folder / path.name)
    except OSError:
        return False
    return True


def parent_run_id(sweep_dir: str | Path) -> str | None:
    path = Path(sweep_dir) / PARENT_FILE
    return path.read_text().strip() if path.exists() else None


# --- reliability: the store's lock, an unreachable server, signals, runs of dead processes ---


@contextmanager
def _store_lock(uri: str):
    """A file lock beside an SQLite store (``<db>.lock``); nothing for other stores."""
    if not uri.startswith("sqlite:///"):
        yield
        return
    with FileLock(uri.removeprefix("sqlite:///") + ".lock"):
        yield


#: A cheap call of the tracking API that :func:`check_reachable` makes (any experiment name).
PROBE = "/api/2.0/mlflow/experiments/get-by-name?experiment_name=Default"


def check_reachable(uri: str, timeout: float = 5.0) -> None:
    """Raise :class:`TrackingError` (one line) when an ``http(s)`` tracking URI does not answer
    MLflow's API within ``timeout`` seconds (MLflow's own client would retry for minutes; a
    server may answer ``/health`` and stall the API), or answers what no MLflow server does (an
    HTML 404). An MLflow error in JSON, or a refusal for want of credentials (401, 403), counts
    as an answer: MLflow's client says what is wrong then."""
    if not uri.startswith(("http://", "https://")):
        return
    try:
        with urllib.request.urlopen(uri.rstrip("/") + PROBE, timeout=timeout) as answer:
            status, body = answer.status, answer.read(65536)
    except urllib.error.HTTPError as err:
        status, body = err.code, err.read(65536)
    except (OSError, ValueError) as err:
        reason = getattr(err, "reason", None) or err
        raise TrackingError(
            f"MLFLOW_TRACKING_URI={uri}: no MLflow server answers there ({reason}); start it "
            "(mlflow server ...) or unset MLFLOW_TRACKING_URI to use the embedded store"
        ) from None
    if status in (401, 403) or _mlflow_json(body):
        return
    raise TrackingError(
        f"MLFLOW_TRACKING_URI={uri}: this is not an MLflow tracking server (HTTP {status} for "
        f"{PROBE.split('?')[0]}, not MLflow's JSON); check the address and port"
    )


def _mlflow_json(body: bytes) -> bool:
    """Whether ``body`` is a JSON object, as every answer of MLflow's API is."""
    try:
        return isinstance(json.loads(body), dict)
    except ValueError:
        return False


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


def reap_dead_runs(client: MlflowClient, experiment_id: str) -> list[str]:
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


def _kill_if_running(client: MlflowClient, run_id: str) -> bool:
    """End ``run_id`` KILLED if it is still RUNNING now, read afresh under the store's lock (so
    that two reapers do not both write). Called once its process is gone: nothing else ends it
    after this read."""
    with _store_lock(_mlflow().get_tracking_uri()):
        if client.get_run(run_id).info.status != "RUNNING":
            return False
        client.set_terminated(run_id, KILLED)
    return True


#: Runs this process opened and has not ended: run id -> tracking URI.
_OPEN: dict[str, str] = {}
#: Runs this process ended KILLED on an interrupt (for the one line that says so); a launcher
#: adds those its workers ended.
_KILLED: list[str] = []
#: Whether this process prints the line of an interrupt (not in a launcher's worker process:
#: the sweep's main process prints it, for every run its workers ended).
_SAY_STOPPED = [True]


def quiet_stops() -> None:
    """In a launcher's worker process: an interrupt ends the runs and exits, without a line."""
    _SAY_STOPPED[0] = False


def note_killed_job_runs(sweep_dir: str | Path, experiment_name: str) -> None:
    """A launcher's interrupt: the sweep's job runs its workers ended KILLED, and any they left
    RUNNING (ended KILLED now), into the one line that says so. A store that fails is said in a
    line of its own."""
    parent = parent_run_id(sweep_dir)
    if parent is None:
        return
    try:
        client = _client()
        experiment = client.get_experiment_by_name(experiment_name)
        query = f"tags.mlflow.parentRunId = '{parent}'"
        found = client.search_runs([experiment.experiment_id], query, max_results=1000)
        for run in reversed(found):  # (search_runs gives the newest first: the oldest first here)
            if run.info.status == "RUNNING" and not _kill_if_running(client, run.info.run_id):
                continue  # it ended meanwhile
            if run.info.status in (KILLED, "RUNNING"):
                _KILLED.append(run.info.run_id)
    except Exception as err:  # the store may be what failed: the line says what it can
        print(f"ffrepro: could not read the sweep's job runs: {err}", file=sys.stderr)


def end_slurm_job_runs(sweep_dir: str | Path, experiment_name: str, slurm_job: str) -> list[str]:
    """The sweep's job runs of the SLURM job ``slurm_job``, which SLURM ended: one the job left
    RUNNING (killed) is marked KILLED now. Returns ``MLflow run <id> ended <status>`` each. A store
    that fails is said in the list."""
    parent = parent_run_id(sweep_dir)
    if parent is None:
        return []
    try:
        client = _client()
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


def opened(run_id: str) -> None:
    _OPEN[run_id] = _mlflow().get_tracking_uri()


def closed(run_id: str) -> None:
    _OPEN.pop(run_id, None)


class Stopped(KeyboardInterrupt):
    """SIGINT or SIGTERM, raised as a KeyboardInterrupt so that the same code ends the runs."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


#: Signals received and not yet acted on: Python drops an exception raised where it cannot
#: propagate (a garbage-collector callback), so the next check point raises it again.
_PENDING: list[int] = []


def _raise_stopped(signum, frame):
    _PENDING.append(signum)
    raise Stopped(signum)


def raise_pending(*_) -> None:
    """Raise :class:`Stopped` for a signal that was received but whose exception got lost."""
    if _PENDING:
        raise Stopped(_PENDING[0])


def _quiet_about_stopped(hook):
    """An unraisable-exception hook: a dropped :class:`Stopped` is raised again a moment later
    (SIGALRM) instead of printing a traceback; anything else goes to ``hook``."""

    def unraisable(info):
        ours = signal.getsignal(signal.SIGALRM) is raise_pending
        if isinstance(info.exc_value, Stopped) and ours:
            signal.setitimer(signal.ITIMER_REAL, 0.05)
        else:
            hook(info)

    return unraisable


@contextmanager
def stop_on_signals():
    """SIGINT (Ctrl-C) and SIGTERM (``timeout``, SLURM) end every MLflow run this process left
    open as KILLED, print one line and exit with 130 or 143 (128 + the signal)."""
    previous = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        if signal.getsignal(sig) in (signal.SIG_IGN, None):
            continue  # ignored on purpose (nohup, a shell's background job): keep it so
        try:
            previous[sig] = signal.signal(sig, _raise_stopped)
        except ValueError:  # not the main thread: leave signals alone
            break
    if previous:
        previous[signal.SIGALRM] = signal.signal(signal.SIGALRM, raise_pending)
    hook, sys.unraisablehook = sys.unraisablehook, _quiet_about_stopped(sys.unraisablehook)
    try:
        yield
        raise_pending()
    except KeyboardInterrupt as err:
        if previous:
            signal.setitimer(signal.ITIMER_REAL, 0)
        signum = getattr(err, "signum", signal.SIGINT)
        _PENDING.clear()
        for sig in (signal.SIGINT, signal.SIGTERM):  # a second Ctrl-C must not cut the cleanup
            if sig in previous:
                signal.signal(sig, signal.SIG_IGN)
        release_interrupted(err)
        ended = _KILLED + end_open_runs(KILLED)
        what = f"MLflow run{'s' if len(ended) > 1 else ''} {', '.join(ended)} ended KILLED"
        if _SAY_STOPPED[0]:
            print(
                f"ffrepro: stopped by {signal.Signals(signum).name}{'; ' + what if ended else ''}",
                file=sys.stderr,
                flush=True,
            )
        sys.exit(128 + signum)
    finally:
        sys.unraisablehook = hook
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def release_interrupted(err: BaseException) -> None:
    """Free what the interrupted code held: an SQLite write cut short keeps its lock for as
    long as its frames live (the exception's traceback keeps them), and ending a run would
    then wait on it and fail with ``database is locked``."""
    seen = set()
    while err is not None and id(err) not in seen:
        seen.add(id(err))
        traceback.clear_frames(err.__traceback__)  # (frames still running are kept)
        err = err.__context__
    gc.collect()


def end_open_runs(status: str) -> list[str]:
    """End every run this process opened and has not ended; returns their ids."""
    ended = []
    for run_id, uri in list(_OPEN.items()):
        try:
            _client(uri).set_terminated(run_id, status)
            ended.append(run_id)
        except Exception as err:  # the store may be what failed: say so, end the others
            print(f"ffrepro: could not end MLflow run {run_id}: {err}", file=sys.stderr)
        closed(run_id)
    mlflow = sys.modules.get("mlflow")  # (never imported: no run of its own to end)
    if mlflow is not None and mlflow.active_run() is not None:
        try:
            mlflow.end_run(status)
        except Exception:  # (ended above already, through its id)
            pass
    return ended
