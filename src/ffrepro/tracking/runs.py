"""MLflow runs: one parent run per multirun, one child run per job (method §10, issue 4).

The only module of ffrepro that imports MLflow (a test scans the source), on first use: a process
that opens no run (``stage=map``, a config error) does not pay its seconds of imports. What a job
and a sweep log, and under which names, is decided in :mod:`ffrepro.tracking.records`; :func:`log`
writes it in as few batches as MLflow takes.

The default store is embedded: SQLite at an absolute path with the artifacts beside it
(``<tracking.root>/mlflow.db`` and ``<tracking.root>/artifacts``), since MLflow >= 3.13 refuses
the ``./mlruns`` file store and its own default depends on the working directory.
``MLFLOW_TRACKING_URI`` overrides it. Telemetry is off.

Reliability (issue 13): a tracking server that does not answer stops ffrepro at once with one line
(:func:`check_reachable`); the embedded store is created under a file lock, so concurrent first
uses do not race on its tables. Every run this module opens is registered with
:mod:`ffrepro.tracking.interrupts` (which ends it KILLED on SIGINT and SIGTERM) and carries the
process tags that :mod:`ffrepro.tracking.reaping` reads.
"""

from __future__ import annotations

import json
import os
import sys
import time
import urllib.error
import urllib.parse
import urllib.request
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING

from omegaconf import DictConfig

from ffrepro.store import CannotWrite
from ffrepro.tracking import interrupts
from ffrepro.tracking.interrupts import KILLED, raise_pending, release_interrupted
from ffrepro.tracking.reaping import process_tags, reap_dead_runs, store_lock
from ffrepro.tracking.records import TABLE, Logged, SweepResults, sweep_results, table2_columns

if TYPE_CHECKING:
    from mlflow.tracking import MlflowClient

PARENT_FILE = "mlflow_parent_run_id"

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


FAILED, FINISHED = "FAILED", "FINISHED"  # MLflow's run statuses (and KILLED)


def _mlflow():
    """MLflow, imported on first use (seconds): a process that opens no run does not pay it."""
    import mlflow

    return mlflow


def mlflow_client(uri: str | None = None) -> MlflowClient:
    """A client of the store at ``uri`` (default: the one :func:`setup` set)."""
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
    if not isinstance(name, str) or not name.strip() or not name.isprintable():
        raise TrackingError(f"tracking.experiment={name!r}: must be a name (not empty, without "
                            "control characters)")  # fmt: skip
    uri = tracking_uri(tracking.root)
    check_reachable(uri)
    db = Path(uri.removeprefix("sqlite:///")) if uri.startswith("sqlite:///") else None
    if db is not None and db.is_dir():  # (MLflow would retry opening it for minutes)
        raise TrackingError(f"{db}: is a folder, not the MLflow database; move it aside")
    if db is not None and db.is_file() and db.stat().st_size == 0:
        print(f"ffrepro: warning: the MLflow database {db} is empty (0 bytes): a new history "
              "starts in it", file=sys.stderr)  # fmt: skip
    _mlflow().set_tracking_uri(uri)
    try:
        with store_lock(uri):  # the first use of a fresh SQLite file creates its tables
            client = mlflow_client()
            found = client.get_experiment_by_name(tracking.experiment)
            if found is None:
                root = Path(tracking.root).expanduser().resolve()
                location = None if USER_URI else (root / "artifacts").as_uri()
                experiment_id = client.create_experiment(tracking.experiment, location)
            else:
                experiment_id = found.experiment_id
        reap_dead_runs(client, experiment_id)
    except Exception as err:  # (SQLAlchemy's 80 lines, which do not name the file)
        reason = str(getattr(err, "orig", None) or err).strip().splitlines()[0]
        if db is None:  # (a scheme MLflow has no store for, its retired file store, ...)
            raise TrackingError(f"MLFLOW_TRACKING_URI={uri}: MLflow cannot use it ({reason})"
                                ) from None  # fmt: skip
        raise TrackingError(
            f"{db}: the MLflow database cannot be used ({reason}); move it aside to start a new "
            "history"
        ) from None
    return experiment_id



def log_sweep(run_id: str, results: SweepResults) -> None:
    """A sweep's results on its parent run (:func:`~ffrepro.tracking.records.sweep_results`), and
    Table 2 as an MLflow table."""
    log(run_id, sweep_results(results))
    client = mlflow_client()
    if results.table2 and TABLE not in {a.path for a in client.list_artifacts(run_id)}:
        # (log_table appends to a table already there: a rebuilt report keeps the first one)
        with _artifact_written(client, run_id, TABLE, "the sweep's Table 2"):
            client.log_table(run_id, data=table2_columns(results.table2), artifact_file=TABLE)


def start_sweep(experiment_id: str, name: str, tags: dict[str, str], params: dict[str, str]):
    """Open the sweep's parent run (tagged with this process, see :func:`reap_dead_runs`) with
    its swept params; returns its id. It stays open across the jobs: :func:`end_run` ends it."""
    from mlflow.entities import Param

    client = mlflow_client()
    run = client.create_run(experiment_id, run_name=name, tags=tags | process_tags())
    client.log_batch(run.info.run_id, params=[Param(k, v) for k, v in params.items()])
    _opened(run.info.run_id)
    return run.info.run_id


def finished_run(experiment_id: str, name: str, parent_id: str, logged: Logged,
                 tags: dict[str, str]) -> str:
    """A child run of ``parent_id`` holding ``logged``, ended FINISHED at once (a calibration
    trial's: its jobs have their own runs); returns its id."""
    client = mlflow_client()
    run = client.create_run(experiment_id, run_name=name,
                            tags=tags | {"mlflow.parentRunId": parent_id})  # fmt: skip
    log(run.info.run_id, logged)
    client.set_terminated(run.info.run_id, FINISHED)
    return run.info.run_id


def end_run(run_id: str, status: str) -> None:
    """End a run opened with :func:`start_sweep` (``FINISHED``, ``FAILED``, ``KILLED``)."""
    mlflow_client().set_terminated(run_id, status)
    interrupts.closed(run_id)


def fail_left_open() -> list[str]:
    """End FAILED, in one line, the runs this process opened and left RUNNING: a sweep cut
    short by an error after its parent run opened (in the sweeper, or in Hydra between the
    callbacks, where none ends it). A run another process ended (a worker failing its sweep)
    is only forgotten. Returns the runs it ended."""
    ended = []
    for run_id in interrupts.open_runs():
        try:
            if mlflow_client().get_run(run_id).info.status == "RUNNING":
                end_run(run_id, FAILED)
                ended.append(run_id)
        except Exception as err:  # (the store may be what failed)
            print(f"ffrepro: could not end MLflow run {run_id}: {err}", file=sys.stderr)
        interrupts.closed(run_id)
    if ended:
        print(f"ffrepro: the sweep stopped on an error; MLflow run{'s' if len(ended) > 1 else ''} "
              f"{', '.join(ended)} ended FAILED", file=sys.stderr)  # fmt: skip
    return ended


def latest_sweep(experiment: str) -> tuple[str, str] | None:
    """``(sweep folder, parent run id)`` of the newest finished sweep in ``experiment``."""
    client = mlflow_client()
    found = client.get_experiment_by_name(experiment)
    runs = [] if found is None else client.search_runs(
        [found.experiment_id], "tags.kind = 'sweep' and attributes.status = 'FINISHED'",
        order_by=["start_time DESC"], max_results=1,
    )  # fmt: skip
    return (runs[0].data.tags["sweep_dir"], runs[0].info.run_id) if runs else None


def sweep_of_run(run_id: str) -> str | None:
    """The sweep folder of the parent run ``run_id``; None when there is no such run."""
    try:
        return mlflow_client().get_run(run_id).data.tags["sweep_dir"]
    except Exception:  # (MLflow raises its own exception, or a KeyError for another run)
        return None


@contextmanager
def job_run(experiment_id: str, name: str, tags: dict[str, str], parent_id: str | None = None):
    """A run that ends FINISHED, FAILED when the job raises, KILLED when it is interrupted."""
    all_tags = dict(tags) | process_tags()
    all_tags |= {"mlflow.parentRunId": parent_id} if parent_id else {}
    mlflow = _mlflow()
    run = mlflow.start_run(experiment_id=experiment_id, run_name=name, tags=all_tags)
    run_id = run.info.run_id
    _opened(run_id, fluent=True)
    try:
        yield run_id
        raise_pending()  # a signal whose exception Python dropped (it landed in a GC callback)
    except KeyboardInterrupt as err:
        release_interrupted(err)
        try:
            mlflow.end_run(KILLED)
        except Exception:  # still open: stop_on_signals tries again, and says so if it fails
            pass
        else:
            interrupts.closed(run_id)
            interrupts.killed(run_id)
        raise
    except BaseException:
        mlflow.end_run(FAILED)
        interrupts.closed(run_id)
        raise
    mlflow.end_run()
    interrupts.closed(run_id)


def _opened(run_id: str, fluent: bool = False) -> None:
    """Register ``run_id`` with :mod:`~ffrepro.tracking.interrupts`: an interrupt ends it through
    its store (and ends MLflow's active run too, for a ``fluent`` one of :func:`job_run`)."""
    uri = _mlflow().get_tracking_uri()

    def end(status: str) -> None:
        try:
            mlflow_client(uri).set_terminated(run_id, status)
        finally:
            if fluent and _mlflow().active_run() is not None:
                try:
                    _mlflow().end_run(status)
                except Exception:  # (ended above already, through its id)
                    pass

    interrupts.opened(run_id, end)


def log(run_id: str, logged: Logged) -> None:
    """``logged`` on the run: params, metrics, series and tags in as few batches as MLflow takes
    (at most 1000 values a batch, 100 of them params), then the files."""
    from mlflow.entities import Metric, Param, RunTag

    now = int(time.time() * 1000)
    metrics = [Metric(k, float(v), now, 0) for k, v in logged.metrics.items() if v == v]
    metrics += [
        Metric(name, float(v), now, int(step))
        for name, (steps, values) in logged.series.items()
        for step, v in zip(steps, values, strict=True)
        if v == v
    ]
    params = [Param(k, str(v)) for k, v in logged.params.items()]
    tags = [RunTag(k, str(v)) for k, v in logged.tags.items()]
    client = mlflow_client()
    while metrics or params or tags:
        batch_params, params = params[:100], params[100:]
        size = 1000 - len(batch_params)
        batch, metrics = metrics[:size], metrics[size:]
        size -= len(batch)
        batch_tags, tags = tags[:size], tags[size:]
        client.log_batch(run_id, metrics=batch, params=batch_params, tags=batch_tags)
    for path, folder in logged.artifacts:
        _copy(client, run_id, Path(path), folder)
    if logged.store_entries:
        root = _local_artifacts(client, run_id)
        for path, folder in logged.store_entries:
            if root is None or not _hard_link(Path(path), root / (folder or "")):
                _copy(client, run_id, Path(path), folder)


def _copy(client: MlflowClient, run_id: str, path: Path, folder: str | None) -> None:
    """MLflow's copy of ``path`` into the run's artifacts (:func:`_artifact_written`)."""
    with _artifact_written(client, run_id, f"{folder + '/' if folder else ''}{path.name}", path):
        client.log_artifact(run_id, str(path), folder)


@contextmanager
def _artifact_written(client: MlflowClient, run_id: str, name: str, what) -> Iterator[None]:
    """MLflow writing the artifact ``name`` (from ``what``); an ``OSError`` (a full disk) is
    :class:`~ffrepro.store.CannotWrite` naming where it was to go and what. MLflow writes a
    temporary file and renames it: no partial copy is left under the artifact's name."""
    try:
        yield
    except OSError as err:
        root = _local_artifacts(client, run_id) or client.get_run(run_id).info.artifact_uri
        why = f"{err.strerror or err}; MLflow's copy of {what}"
        raise CannotWrite(err.errno, why, f"{root}/{name}") from None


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


