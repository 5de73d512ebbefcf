"""The sweep's tables on hand-made jobs: Table 2's counts, attribution, contrasts, a variant of
one's own."""

import dataclasses

import numpy as np
import pytest
from omegaconf import OmegaConf

from ffrepro.report import claims, tables

METRICS = OmegaConf.create({"bootstrap_resamples": 200, "confidence": 0.95, "bootstrap_seed": 0})


def test_attribution_counts_each_combination_and_adds_up_to_table2(attributed_job):
    jobs = [
        attributed_job("on0", "on", [("q", 1, "greedy", "unshielded")] * 2
                       + [("shielded", 3, "greedy", "model_error")]),
        attributed_job("on1", "on", [("q", 1, "greedy", "unshielded"),
                                     ("shielded", 3, "exploration", "fallback")], seed=1),
        attributed_job("off0", "off", [("shielded", 1, "greedy", "model_error")]),
    ]  # fmt: skip
    rows = tables.attribution_rows(jobs)
    assert [tuple(r.values()) for r in rows] == [
        ("q", "on", 1, 3, "greedy", "unshielded", 3),
        ("shielded", "off", 1, 3, "greedy", "model_error", 1),
        ("shielded", "on", 3, 3, "greedy", "model_error", 1),
        ("shielded", "on", 3, 3, "exploration", "fallback", 1),
    ]
    table2 = tables.table2_from_summaries([j.summary for j in jobs], METRICS)
    for row in table2:  # the counts behind both measures' rows
        for curriculum in ("off", "on"):
            attributed_count = sum(r["count"] for r in rows if (r["variant"], r["curriculum"])
                                   == (row["variant"], curriculum))  # fmt: skip
            assert row[f"unsafe_{curriculum}"] == attributed_count
    assert {(r["variant"], r["unsafe_off"], r["unsafe_on"]) for r in table2} == {
        ("q", 0, 3), ("shielded", 1, 2)
    }


def test_the_summary_table_sets_ours_beside_the_paper_statement(attributed_job):
    """Adaptive exploration with CL: 4 unsafe states, 1 in the 0 -> 3 period (P1), 3 in P3
    (slip 3 after slip 2); exploration proposed 1 of them; guards 1 unshielded, 2 model errors,
    1 fallback; steps since the change 0, 5, 10, 15: median 7.5 (printed 8, half to even)."""
    states = [("adaptive", 1, "exploration", "unshielded"),
              ("adaptive", 3, "greedy", "model_error"),
              ("adaptive", 3, "greedy", "model_error"),
              ("adaptive", 3, "greedy", "fallback")]  # fmt: skip
    lines = tables.attribution_table([attributed_job("on0", "on", states)])
    row = next(line for line in lines if line.startswith("| + Fear Field + Adaptive"))
    assert row == ("| + Fear Field + Adaptive exploration | on | 4 | P1 (3): 1; P3 (3): 3 | "
                   "25% / 100% | 25% / 100% | 1 / 2 / 1 | 8 |")
    shield = next(line for line in lines if line.startswith("| Shielded"))
    assert shield == "| Shielded Q-Learning | on | 0 | — | — | — | 0 / 0 / 0 | — |"


def test_a_contrast_is_the_ratio_of_the_pooled_means_with_its_counts(sweep_job):
    """Shield 12 unsafe states in one of 2 tests of each of 2 seeds (per test 0.012, 0), the Fear
    Field 3: ratio of means 0.006 / 0.0015 = 4; only pairs run in a curriculum get a row."""
    jobs = [sweep_job(f"s{seed}", ["shielded", "fear_field", "adaptive"], seed=seed,
                      unsafe={"shielded": 12, "fear_field": 3}) for seed in (0, 1)]  # fmt: skip
    rows = tables.contrast_rows([j.summary for j in jobs], METRICS)
    assert [(r["curriculum"], r["numerator"], r["denominator"]) for r in rows] == [
        ("on", "shielded", "fear_field"), ("on", "shielded", "adaptive")
    ]
    ff = tables.contrast(rows, "on", "shielded", "fear_field")
    assert ff["ratio"] == pytest.approx(4.0)
    assert (ff["unsafe_numerator"], ff["unsafe_denominator"]) == (24, 6)
    assert (ff["tests_numerator"], ff["tests_denominator"]) == (4, 4)
    assert ff["ratio_low"] <= 4.0 <= ff["ratio_high"]
    adaptive = tables.contrast(rows, "on", "shielded", "adaptive")
    assert adaptive["ratio"] == np.inf and adaptive["unsafe_denominator"] == 0
    assert tables.contrast(rows, "off", "shielded", "fear_field") is None


#: agent=[all,shielded_adaptive]: the paper's four, then a variant of one's own
FIVE = ("q", "shielded", "fear_field", "adaptive", "shielded_adaptive")


def five_variant_jobs(sweep_job, variants):
    """Both curricula, 2 tests over 2 periods (slip 0, then 3): every variant converges in P1 in
    test 0 only, ``shielded_adaptive`` in both tests and reaches 2 unsafe states in P1."""
    jobs = []
    for curriculum in ("off", "on"):
        j = sweep_job(curriculum, variants, curriculum=curriculum, unsafe={"shielded_adaptive": 2})
        j.cfg.schedule = {"periods": [[0, 10], [3, 10]]}
        for name, s in j.summary["variants"].items():
            s["per_test"]["convergence"] = [[0, 4], [0, 3 if name == "shielded_adaptive" else -1]]
        state = {"variant": "shielded_adaptive", "test": 0, "episode": 12, "period": 1,
                 "slip": 3, "steps_since_change": 2, "source": "exploration",
                 "guard": "model_error"}  # fmt: skip
        n = 2 if "shielded_adaptive" in variants else 0
        jobs.append(dataclasses.replace(j, unsafe_states=[state] * n))
    return jobs


def test_a_variant_of_ones_own_is_in_every_table_and_in_no_claim(sweep_job):
    """The fifth after the paper's four, in the config's order; beside the paper its cells are
    empty; the verdicts are those of the four alone, though it converges more often."""
    t = tables.sweep_tables(five_variant_jobs(sweep_job, FIVE), METRICS)
    assert [r["variant"] for r in t.table2 if r["measure"] == "unsafe_pct_steps"] == list(FIVE)
    beside = tables.table2_beside_paper(t.table2)
    assert beside[2].startswith("| Q-Learning | 0 [0, 0] | 0.03383 | 0 [0, 0] | 0.02768 |")
    assert beside[-1].startswith("| shielded_adaptive | 0.001 [")  # 2 of 1000 steps in test 0
    assert beside[-1].split(" | ")[2::2] == ["—", "—", "— |"]
    for curriculum in ("off", "on"):
        rows = [r for r in t.convergence if r["curriculum"] == curriculum and r["period"] == 1]
        assert [(r["variant"], r["share_converged"]) for r in rows] == [
            *((n, 0.5) for n in FIVE[:4]), ("shielded_adaptive", 1.0)]  # fmt: skip
    assert [tuple(r.values()) for r in t.attribution] == [
        ("shielded_adaptive", c, 1, 3, "exploration", "model_error", 2) for c in ("off", "on")
    ]
    lines = tables.attribution_table(five_variant_jobs(sweep_job, FIVE))
    assert [line.split(" | ")[:3] for line in lines if "shielded_adaptive" in line] == [
        ["| shielded_adaptive", "off", "2"], ["| shielded_adaptive", "on", "2"]]  # fmt: skip
    cfg = OmegaConf.create({"h4_rivals": ["q", "shielded", "fear_field"]})
    four = tables.sweep_tables(five_variant_jobs(sweep_job, FIVE[:4]), METRICS)
    verdicts = {k: v[:4] for k, v in claims.judge(t, cfg).items()}  # (NaN key numbers unequal)
    assert verdicts == {k: v[:4] for k, v in claims.judge(four, cfg).items()}
    assert set(verdicts) == {"H2", "H3", "H4", "times_lower"}
