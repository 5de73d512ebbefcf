"""Stage ``figures``: without the job's own PNGs (``report.job_figures=false``, as in the
robustness study) a job pays no plotting imports."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest


@pytest.mark.slow
def test_a_job_without_its_figures_imports_no_plotting(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("MLFLOW_TRACKING_URI", "FFREPRO_STORE")}
    job = [sys.executable, "-X", "importtime", "-m", "ffrepro", "experiment=smoke", "tests=1",
           "report.fig9_episodes_per_period=5", "report.job_figures=false"]  # fmt: skip
    out = subprocess.run(job, cwd=tmp_path, env=env | {"MLFLOW_DISABLE_TELEMETRY": "true"},
                         capture_output=True, text=True, timeout=600)  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    imported = {line.split("|")[-1].strip() for line in out.stderr.splitlines()
                if line.startswith("import time:")}  # fmt: skip
    assert {"matplotlib", "seaborn", "ffrepro.report.plots"}.isdisjoint(imported)
    (job_dir,) = {path.parent for path in tmp_path.glob("outputs/*/*/summary.json")}
    assert (job_dir / "fig9.npz").exists()  # the stage ran: the data the report draws is there
    assert not list(job_dir.glob("*.png"))
