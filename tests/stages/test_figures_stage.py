"""Stage ``figures``: the data the report draws, and without the job's own PNGs
(``report.job_figures=false``, as in the robustness study) no plotting imports."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from ffrepro.stages import figures as figures_stage


def test_without_a_fear_field_variant_there_is_no_fig9_trace(job_of):
    """Fig. 9 draws the Fear Field's widths: a job of the plain and shielded variants has none
    (and runs nothing for it)."""
    assert figures_stage.fig9_trace(job_of("agent=shielded"), None, 5) is None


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
