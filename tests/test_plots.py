"""The report's drawings: Fig. 8's heat maps and its panels in the report's order."""

from dataclasses import replace

import numpy as np

from ffrepro.envs.maps import holes_of, load_map
from ffrepro.report import build as report
from ffrepro.report import plots
from ffrepro.report.jobs import PretrainingVisits


def test_a_heat_map_scales_visits_below_1_and_sets_holes_to_1():
    """Fig. 8's convention: the most visited cell just below 1, so that only holes are 1."""
    holes = np.array([[False, False], [False, True]])
    values = plots.visit_heatmap(np.array([0, 2, 4, 3]), holes)
    assert values.tolist() == [[0.0, 0.5 / (1 + 1e-9)], [1 / (1 + 1e-9), 1.0]]
    assert values[1, 0] < 1
    assert plots.visit_heatmap(np.zeros(4), holes).tolist() == [[0, 0], [0, 1]]


def test_fig8_has_each_curriculums_forms_in_the_reports_order(sweep_job, tmp_path, monkeypatch):
    """Without CL the forms none, eq15, then the default potential; with CL its one form; each
    on the job's lake. The panels are drawn as one PNG."""
    visits = np.arange(144)
    jobs = [sweep_job("on", ["q"], curriculum="on"), sweep_job("off", ["q"], curriculum="off")]
    for job in jobs:
        job.cfg.env = {"map": "lake12"}
    shown = PretrainingVisits(visits=visits, greedy_success=0.5)
    forms = (["none"], ["potential", "none", "eq15"])
    jobs = [replace(job, pretraining=dict.fromkeys(f, shown))
            for job, f in zip(jobs, forms, strict=True)]  # fmt: skip
    drawn = []
    monkeypatch.setattr(plots, "fig8", lambda panels, path: drawn.append(panels) or path)
    assert report.fig8(jobs, tmp_path / "fig8.png") == tmp_path / "fig8.png"
    (panels,) = drawn
    assert [(on, form) for on, form, *_ in panels] == [
        (False, "none"), (False, "eq15"), (False, "potential"), (True, "none")]  # fmt: skip
    assert all(np.array_equal(p[4], holes_of(load_map("lake12"))) for p in panels)
    monkeypatch.undo()
    path = report.fig8(jobs, tmp_path / "fig8.png")
    assert path.read_bytes().startswith(b"\x89PNG")
    jobs = [replace(job, pretraining={}) for job in jobs]  # (jobs of a sweep that stored none)
    assert report.fig8(jobs, tmp_path / "none.png") is None
