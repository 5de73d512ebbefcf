"""The calibration's objective and its implied counts, on hand-worked numbers."""

import math

import pytest

from ffrepro.calibration import objective
from ffrepro.calibration.report import implied_count
from ffrepro.report.paper import TABLE2


def job(curriculum, **variants):
    """A job summary: variant -> (unsafe states, steps, unsafe from exploration)."""
    out = {}
    for name, (k, n, explored) in variants.items():
        counts = {c: 0 for c in objective.COUNT_NAMES}
        counts["unsafe_exploration_model_error"] = explored
        counts["unsafe_greedy_fallback"] = k - explored
        out[name] = {"unsafe_total": k, "steps_total": n, **counts}
    return {"curriculum": curriculum, "variants": out}


def test_cells_pool_counts_and_steps_over_maps():
    # two maps, CL off: 3 unsafe in 1000 steps and 1 in 3000 -> 4 in 4000 (0.1 %), not the mean
    # of 0.3 % and 0.0333 %
    jobs = [job("off", q=(3, 1000, 0)), job("off", q=(1, 3000, 0)), job("on", q=(0, 500, 0))]
    cells = objective.cells(jobs)
    assert cells == {("q", "off"): (4, 4000), ("q", "on"): (0, 500)}
    ratios = objective.log_ratios(cells)
    assert ratios[("q", "off")] == pytest.approx(math.log10(0.1 / 0.033825838))
    # no unsafe state counts half a state: 100 * 0.5 / 500 = 0.1 %
    assert ratios[("q", "on")] == pytest.approx(math.log10(0.1 / 0.027681916))


def test_a_variant_the_paper_lacks_is_not_a_cell():
    assert objective.cells([job("off", mine=(1, 10, 0))]) == {}


def test_distance_is_the_mean_absolute_log_ratio_over_eight_cells():
    ratios = {(v, c): 0.0 for v in TABLE2 for c in ("off", "on")}
    ratios[("q", "off")], ratios[("adaptive", "on")] = 1.0, -2.0  # 10x over, 100x under
    assert objective.distance(ratios) == pytest.approx(3.0 / 8)
    del ratios[("shielded", "on")]
    with pytest.raises(ValueError, match="shielded/on"):
        objective.distance(ratios)


def test_exploration_share_and_its_distance_to_the_paper():
    jobs = [job("on", adaptive=(4, 100, 4)), job("off", adaptive=(3, 100, 1)),
            job("off", adaptive=(1, 100, 1))]
    shares = objective.exploration_shares(jobs)
    assert shares == {"on": 1.0, "off": 0.5}  # 4/4; (1 + 1) / (3 + 1)
    # paper: 100 % with CL, 73 % without -> (0 + 0.23) / 2
    assert objective.share_distance(shares) == pytest.approx(0.115)
    none = objective.exploration_shares([job("on", adaptive=(0, 100, 0))])
    assert math.isnan(none["on"]) and math.isnan(objective.share_distance(none))


def test_implied_count_of_the_fear_field_without_cl():
    # 1.65895e-05 % = 100 k / N: k = 1 gives N = 100 / 1.65895e-05 = 6,027,909.2 -> 6,027,909,
    # within the printed precision (half a unit in the 6th digit is 3e-6 of it, about 18 steps)
    assert implied_count(1.65895e-05) == (1, 6_027_909)


def test_implied_count_needs_a_larger_k_when_n_would_not_be_whole():
    # 42.857142857 % = 300 / 7: k = 1 and 2 give N = 2.33.., 4.67.. (not whole to 9 decimals),
    # k = 3 gives N = 7
    assert implied_count(42.857142857) == (3, 7)
