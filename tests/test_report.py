"""The report's bookkeeping across jobs and its verdict rules, on hand-made jobs."""

from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

from ffrepro import report
from ffrepro.report import JobData

SWITCHES = {
    "q": {"shield": False, "fear_field": False, "adaptive_exploration": False},
    "shielded": {"shield": True, "fear_field": False, "adaptive_exploration": False},
    "fear_field": {"shield": True, "fear_field": True, "adaptive_exploration": False},
}
BOOT = dict(resamples=200, confidence=0.95, seed=0)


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
    return JobData(Path(folder), summary, cfg, curves, {})


def test_a_variant_repeated_by_a_second_job_is_counted_once():
    jobs = [
        job("all", ["q", "shielded"]),
        job("q", ["q"]),  # agent=glob(*) runs q alone as well as in `all`
        job("q_seed1", ["q"], seed=1),  # another seed: other tests
        job("q_alpha", ["q"], alpha=0.2),  # another config: other numbers
    ]
    kept = report._counted_once(jobs)
    assert [j.folder.name for j in kept] == ["all", "q_seed1", "q_alpha"]
    assert list(kept[0].summary["variants"]) == ["q", "shielded"]


def test_h3_is_not_measurable_when_neither_variant_reached_an_unsafe_state():
    jobs = [job("a", ["shielded", "fear_field"]), job("b", ["shielded", "fear_field"], seed=1)]
    verdict = report.claim_h3(jobs, BOOT)[1]
    assert verdict == "not measurable"
    jobs[0].summary["variants"]["shielded"].update(unsafe_total=12)
    jobs[0].summary["variants"]["shielded"]["per_test"]["unsafe_pct_steps"][0] = 0.012
    assert report.claim_h3(jobs, BOOT)[1] == "agrees"  # 12 against none


def test_h2_is_left_out_when_the_sweep_ran_one_curriculum():
    jobs = [job("a", ["q", "shielded"], unsafe={"q": 5, "shielded": 3})]
    rows = report.table2_from_summaries([j.summary for j in jobs], OmegaConf.create(
        {"bootstrap_resamples": 200, "confidence": 0.95, "bootstrap_seed": 0}))
    assert report.claim_h2(jobs, rows, []) is None
