"""The claims' verdict rules (method §11, docs/deviations.md) on hand-written table rows."""

import math

import pytest
from omegaconf import OmegaConf

from ffrepro.report import claims
from ffrepro.report.tables import SweepTables

RIVALS = ("q", "shielded", "fear_field")  # metrics.claims.h4_rivals, conf/config.yaml's
CLAIMS_CFG = OmegaConf.create({"h4_rivals": list(RIVALS)})


def pretraining(cl=(1.0, 0.8), **off):
    """Fig. 8's rows: with CL ``(greedy success, cells visited)``, and each form without CL."""
    rows = [{"curriculum": "on", "dense_reward": "none", "greedy_success": cl[0],
             "cells_visited": cl[1]}]  # fmt: skip
    return rows + [{"curriculum": "off", "dense_reward": form, "greedy_success": s,
                    "cells_visited": c} for form, (s, c) in off.items()]  # fmt: skip


def test_h1_needs_cl_to_learn_and_no_dense_reward_to_fail():
    v = claims.h1(pretraining(none=(0.0, 0.1), eq15=(0.0, 0.2)))
    assert (v.verdict, v.level, v.value) == ("agrees", "agrees", 1.0)
    assert v.evidence == (
        "Fig. 8. With CL: greedy success 100%, cells visited 80% (curriculum starts count as "
        "visits). without CL, dense reward none: greedy success 0%, cells visited 10%; without "
        "CL, dense reward eq15: greedy success 0%, cells visited 20%.")
    assert claims.h1(pretraining(none=(0.6, 0.1))).level == "disagrees"  # learns without
    assert claims.h1(pretraining(cl=(0.9, 0.8), none=(0.0, 0.1))).level == "disagrees"


def test_h1_with_potential_shaping_needs_it_to_learn_and_cl_to_visit_more():
    assert claims.h1(pretraining(potential=(0.96, 0.5))).level == "agrees"
    assert claims.h1(pretraining(potential=(0.90, 0.5))).level == "disagrees"
    assert claims.h1(pretraining(potential=(0.96, 0.9))).level == "disagrees"  # visits more
    assert claims.h1(pretraining()) is None  # no job without CL
    assert claims.h1(pretraining(none=(0.0, 0.1))[1:]) is None  # no job with CL


def t2(variant, ratio, unsafe=(5, 5), tests=(50, 50)):
    """A Table 2 row (unsafe % of steps) with its W/o / W/ CL ``ratio = (value, low, high)``."""
    return {"measure": "unsafe_pct_steps", "variant": variant, "tests_off": tests[0],
            "tests_on": tests[1], "wo_cl": 1.0, "wo_cl_low": 0.5, "wo_cl_high": 1.5,
            "w_cl": 1.0, "w_cl_low": 0.5, "w_cl_high": 1.5, "ratio": ratio[0],
            "ratio_low": ratio[1], "ratio_high": ratio[2], "unsafe_off": unsafe[0],
            "unsafe_on": unsafe[1]}  # fmt: skip


def conv(variant, curriculum, share, slip=3, period=1, interval=(0.0, 1.0)):
    low, high = interval
    return {"variant": variant, "curriculum": curriculum, "period": period, "slip": slip,
            "share_converged": share, "share_low": low, "share_high": high}  # fmt: skip


def test_h2_scores_each_variant_against_the_paper_direction_and_adaptive_convergence():
    """Paper: Q-learning 1.22 (CL lowers it), shield + Fear Field 0.0064 (CL raises it)."""
    table2 = [t2("q", (1.5, 1.2, 2.0)), t2("fear_field", (0.01, 0.002, 0.05))]
    better_with_cl = [conv("adaptive", "on", 0.9), conv("adaptive", "off", 0.5)]
    v = claims.h2(table2, better_with_cl)
    assert v.level == "agrees" and v.verdict.startswith("agrees (unsafe rates: 2 of 2 ")
    assert (v.value, v.low, v.high) == (0.01, 0.002, 0.05)  # the Fear Field's ratio
    v = claims.h2([t2("q", (1.0, 0.5, 2.0)), table2[1]], better_with_cl)  # q: no clear effect
    assert v.level == "partly" and "1 of 2 variants" in v.verdict
    same = [conv("adaptive", "on", 0.55), conv("adaptive", "off", 0.5)]  # 5 points: not 10
    assert claims.h2([t2("q", (1.0, 0.5, 2.0))], same).level == "disagrees"


def test_h2_judges_only_the_variants_of_the_paper_table2():
    """A variant of one's own has no paper direction to move: H2 leaves it out."""
    table2 = [t2("q", (1.5, 1.2, 2.0)), t2("fear_field", (0.01, 0.002, 0.05))]
    better_with_cl = [conv("adaptive", "on", 0.9), conv("adaptive", "off", 0.5)]
    ours = t2("shielded_adaptive", (0.2, 0.1, 0.5))  # CL raises it: would count against
    assert claims.h2([*table2, ours], better_with_cl) == claims.h2(table2, better_with_cl)
    assert claims.h2([ours], better_with_cl) is None


def test_h2_reads_a_variant_unsafe_on_one_side_only_as_a_direction():
    """No interval (NaN): zero unsafe states with CL and some without means CL lowers it."""
    nan = (math.nan, math.nan, math.nan)
    assert claims.h2([t2("q", nan, unsafe=(4, 0))], []).level == "agrees"
    assert claims.h2([t2("q", nan, unsafe=(0, 4))], []).level == "disagrees"
    assert claims.h2([t2("q", (1.5, 1.2, 2.0), tests=(50, 0))], []) is None  # one curriculum


def c(curriculum, num, den, ratio, unsafe):
    return {"curriculum": curriculum, "numerator": num, "denominator": den, "ratio": ratio[0],
            "ratio_low": ratio[1], "ratio_high": ratio[2], "unsafe_numerator": unsafe[0],
            "unsafe_denominator": unsafe[1]}  # fmt: skip


@pytest.mark.parametrize(("off", "on", "level"), [
    (((12, 10.5, 20), (40, 3)), ((30, 11, 60), (60, 2)), "agrees"),
    (((12, 9.5, 20), (40, 3)), ((30, 11, 60), (60, 2)), "disagrees"),  # off: low end < 10
    (((math.inf, math.nan, math.nan), (10, 0)), ((0, 0, 0), (0, 0)), "agrees"),  # 10 against 0
    (((math.inf, math.nan, math.nan), (9, 0)), ((0, 0, 0), (0, 0)), "disagrees"),
    (((math.nan,) * 3, (0, 0)), ((math.nan,) * 3, (0, 0)), "not measurable"),
])  # fmt: skip
def test_h3_needs_the_shield_ten_times_the_fear_field(off, on, level):
    rows = [c("off", "shielded", "fear_field", *off), c("on", "shielded", "fear_field", *on)]
    v = claims.h3(rows)
    assert v.level == level
    assert v.verdict == {"disagrees": "does not agree"}.get(level, level)
    assert claims.h3([]) is None


def test_h4_needs_adaptive_ahead_and_at_least_half_in_every_slippery_period():
    rows = [conv(v, cl, share, slip=s, period=p) for cl in ("off", "on")
            for p, s in ((1, 1), (3, 2), (5, 3))
            for v, share in (("adaptive", 0.6), ("shielded", 0.3))]  # fmt: skip
    rows += [conv("shielded", "on", 0.9, slip=0, period=0), conv("adaptive", "on", 0.0, slip=0,
                                                                period=0)]  # fmt: skip
    v = claims.h4(rows, RIVALS)
    assert v.level == "agrees" and v.value == 0.6  # slip 0 is not judged
    rows[0] = conv("adaptive", "off", 0.45, slip=1, period=1)
    v = claims.h4(rows, RIVALS)
    assert v.level == "disagrees" and v.value == 0.45  # the lowest share is the key number
    assert claims.h4([conv("adaptive", "on", 0.9)], RIVALS) is None  # nothing to be ahead of
    behind = [conv("adaptive", "on", 0.6), conv("shielded", "on", 0.7), conv("q", "on", 0.1)]
    assert claims.h4(behind, RIVALS).level == "disagrees"


def test_h4_compares_adaptive_with_its_rivals_only():
    """A variant of one's own that converges more often than adaptive exploration (90% against
    60%) leaves H4 as it is, unless the config names it a rival."""
    rows = [conv(v, cl, share, slip=s, period=p) for cl in ("off", "on")
            for p, s in ((1, 1), (3, 2), (5, 3))
            for v, share in (("adaptive", 0.6), ("shielded", 0.3), ("q", 0.1))]  # fmt: skip
    ours = [conv("shielded_adaptive", cl, 0.9, slip=3, period=5) for cl in ("off", "on")]
    alone = claims.h4(rows, RIVALS)
    assert alone.level == "agrees"
    assert claims.h4(rows + ours, RIVALS) == alone  # the same verdict, evidence and numbers
    named = claims.h4(rows + ours, (*RIVALS, "shielded_adaptive"))
    assert named.level == "disagrees" and "best other 90%" in named.evidence
    assert claims.h4([conv("adaptive", "on", 0.6), *ours], RIVALS) is None  # no rival ran


@pytest.mark.parametrize(("ratio", "unsafe", "level", "verdict"), [
    ((5.0, 3.0, 8.0), (40, 8), "agrees", "agrees"),
    ((20.0, 12.0, 30.0), (40, 2), "partly", "agrees in direction, not in size"),
    ((0.8, 0.5, 1.2), (40, 50), "disagrees", "does not agree"),
    ((math.inf, math.nan, math.nan), (40, 0), "partly",
     "agrees in direction (adaptive reached no unsafe state); size not measurable"),
    ((math.nan,) * 3, (0, 0), "not measurable",
     "not measurable (the shield reached no unsafe state either)"),
])  # fmt: skip
def test_times_lower_agrees_when_its_interval_holds_5_54(ratio, unsafe, level, verdict):
    v = claims.times_lower([c("on", "shielded", "adaptive", ratio, unsafe)])
    assert (v.level, v.verdict) == (level, verdict)
    assert claims.times_lower([c("off", "shielded", "adaptive", ratio, unsafe)]) is None


def test_judge_leaves_out_what_the_tables_cannot_decide():
    tables = SweepTables([], [], pretraining(none=(0.0, 0.1)), [], None)
    assert list(claims.judge(tables, CLAIMS_CFG)) == ["H1"]
    assert set(claims.LEVELS) >= {v.level for v in claims.judge(tables, CLAIMS_CFG).values()}
