"""MLflow tracking: one parent run per multirun, one child run per job (SPEC §10, issue 4).

The default store is embedded: SQLite at an absolute path with the artifacts beside it
(``<tracking.root>/mlflow.db`` and ``<tracking.root>/artifacts``), since MLflow >= 3.13 refuses
the ``./mlruns`` file store and its own default depends on the working directory.
``MLFLOW_TRACKING_URI`` overrides it. Telemetry is off.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
from contextlib import contextmanager
from importlib import metadata
from pathlib import Path

import mlflow
from mlflow.entities import Metric, RunStatus
from mlflow.tracking import MlflowClient
from omegaconf import DictConfig, OmegaConf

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


def tracking_uri(root: str | Path) -> str:
    if USER_URI:
        return USER_URI
    root = Path(root).expanduser().resolve()
    root.mkdir(parents=True, exist_ok=True)
    return f"sqlite:///{root / 'mlflow.db'}"


def setup(tracking: DictConfig) -> str:
    """Point MLflow at the store; return the experiment id (created on first use)."""
    mlflow.set_tracking_uri(tracking_uri(tracking.root))
    client = MlflowClient()
    found = client.get_experiment_by_name(tracking.experiment)
    if found is not None:
        return found.experiment_id
    location = None
    if not USER_URI:
        location = (Path(tracking.root).expanduser().resolve() / "artifacts").as_uri()
    return client.create_experiment(tracking.experiment, artifact_location=location)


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


def flatten(cfg: DictConfig) -> dict[str, str]:
    """The resolved config as ``a.b.c -> value`` MLflow params (long values cut at 6000)."""
    flat: dict[str, str] = {}

    def walk(node, prefix):
        if isinstance(node, dict):
            for k, v in node.items():
                walk(v, f"{prefix}{k}.")
        else:
            flat[prefix[:-1]] = json.dumps(node) if isinstance(node, list) else str(node)

    walk(OmegaConf.to_container(cfg, resolve=True), "")
    return {k: v[:6000] for k, v in flat.items()}


@contextmanager
def job_run(experiment_id: str, name: str, tags: dict[str, str], parent_id: str | None = None):
    """A run that ends FINISHED, or FAILED when the job raises (or is interrupted)."""
    all_tags = dict(tags) | ({"mlflow.parentRunId": parent_id} if parent_id else {})
    run = mlflow.start_run(experiment_id=experiment_id, run_name=name, tags=all_tags)
    try:
        yield run
    except BaseException:
        mlflow.end_run(RunStatus.to_string(RunStatus.FAILED))
        raise
    mlflow.end_run()


def log_series(run_id: str, series: dict[str, list[float]]) -> None:
    """Per-episode metrics, ``step = episode``, in batches of 1000 (MLflow's limit)."""
    client = MlflowClient()
    metrics = [
        Metric(name, float(v), 0, step)
        for name, values in series.items()
        for step, v in enumerate(values)
        if v == v
    ]  # NaNs left out
    for start in range(0, len(metrics), 1000):
        client.log_batch(run_id, metrics=metrics[start : start + 1000])


def log_params(cfg: DictConfig) -> None:
    params = flatten(cfg)
    items = list(params.items())
    for start in range(0, len(items), 100):
        mlflow.log_params(dict(items[start : start + 100]))


def parent_run_id(sweep_dir: str | Path) -> str | None:
    path = Path(sweep_dir) / PARENT_FILE
    return path.read_text().strip() if path.exists() else None
