"""The job folder's format (:mod:`ffrepro.report.jobs`): what is written is read back, and a
sweep's jobs give each variant's results once."""

from types import SimpleNamespace

import numpy as np

from ffrepro.report import jobs
from ffrepro.report.jobs import counted_once


def test_fig8s_data_is_summed_over_tests_and_read_back_as_written(tmp_path):
    """Each dense-reward form's visits (summed over tests) and greedy success, ``fig8.npz``."""
    visits = np.arange(8).reshape(2, 4)  # two tests of four cells
    pretrained = {"none": SimpleNamespace(visits=visits, greedy_success=0.25),
                  "eq15": SimpleNamespace(visits=2 * visits, greedy_success=1.0)}  # fmt: skip
    shown = jobs.write_figure_data(tmp_path, pretrained, None, {})
    assert shown["none"].visits.tolist() == [4, 6, 8, 10] and shown["eq15"].greedy_success == 1.0
    with np.load(tmp_path / "fig8.npz") as stored:
        back = jobs._pretraining(dict(stored))
    assert sorted(back) == ["eq15", "none"]
    assert back["eq15"].visits.tolist() == [8, 12, 16, 20] and back["none"].greedy_success == 0.25


def test_a_variant_repeated_by_a_second_job_is_counted_once(sweep_job):
    jobs = [
        sweep_job("all", ["q", "shielded"]),
        sweep_job("q", ["q"]),  # agent=glob(*) runs q alone as well as in `all`
        sweep_job("q_seed1", ["q"], seed=1),  # another seed: other tests
        sweep_job("q_alpha", ["q"], alpha=0.2),  # another config: other numbers
    ]
    kept = counted_once(jobs)
    assert [j.folder.name for j in kept] == ["all", "q_seed1", "q_alpha"]
    assert list(kept[0].summary["variants"]) == ["q", "shielded"]


def test_a_repeated_variant_drops_its_unsafe_states_too(attributed_job):
    first = attributed_job("all", "on", [("q", 1, "greedy", "unshielded")])
    again = attributed_job("q", "on", [("q", 1, "greedy", "unshielded")], also=("fear_field",))
    kept = counted_once([first, again])
    assert [list(j.summary["variants"]) for j in kept] == [["q", "shielded"], ["fear_field"]]
    assert [r["variant"] for j in kept for r in j.unsafe_states] == ["q"]
