"""The sweep's tables on hand-made jobs: Table 2's counts, attribution, contrasts."""

import numpy as np
import pytest
from omegaconf import OmegaConf

from ffrepro.report import tables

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
