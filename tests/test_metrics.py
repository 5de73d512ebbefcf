"""Metric formulas against hand-computed examples (Eq. 13, Eq. 14, Table 2, method §10)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ffrepro import metrics as m

H, G, T = 2, 1, 0  # hole, goal, timeout


def test_unsafe_percentages_per_step_and_eq14():
    # test 0: 4 episodes, one hole, 10 + 20 + 5 + 15 = 50 steps; test 1: no hole, 40 steps
    outcome = np.array([[G, H, T, G], [G, G, G, G]])
    steps = np.array([[10, 20, 5, 15], [10, 10, 10, 10]])
    np.testing.assert_allclose(m.unsafe_pct_per_step(outcome, steps), [100 * 1 / 50, 0.0])
    # Eq. 14: N_unsafe / (300 * N_episodes)
    np.testing.assert_allclose(m.unsafe_pct_eq14(outcome), [100 * 1 / (300 * 4), 0.0])


def test_average_reward_eq13():
    reward = np.array([[300.0, -30.0], [0.0, 30.0]])
    np.testing.assert_allclose(m.average_reward_eq13(reward), [0.5, 0.0])


def test_table2_ratio_is_without_over_with():
    # method §10: 0.033825838 / 0.027681916 = 1.2219 (the paper printed 1.221947105, from unrounded
    # inputs)
    est = m.bootstrap_ratio(np.full(5, 0.033825838), np.full(5, 0.027681916))
    assert est.value == pytest.approx(1.2219, abs=5e-5)
    assert est.low == pytest.approx(est.value) and est.high == pytest.approx(est.value)


def test_convergence_first_episode_of_ten_consecutive_goals_per_period():
    periods = [(0, 15), (3, 12)]
    row = [T] * 3 + [G] * 10 + [T, G]  # period 0: converged at episode 3
    row += [G] * 9 + [H, G, G]  # period 1: never 10 in a row
    other = [G] * 15 + [T, T] + [G] * 10  # period 0 at 0, period 1 at 2
    first = m.convergence(np.array([row, other]), periods, window=10)
    assert first.tolist() == [[3, -1], [0, 2]]
    assert m.censored_median(np.array([3, 0, -1])) == 3.0
    assert np.isnan(m.censored_median(np.array([3, -1, -1])))


def test_bootstrap_interval_covers_the_true_mean_about_95_percent_of_the_time():
    rng = np.random.default_rng(1)
    hits = 0
    for seed in range(300):
        sample = rng.normal(2.0, 1.0, 50)
        est = m.bootstrap(sample, resamples=1000, seed=seed)
        hits += est.low <= 2.0 <= est.high
        assert est.value == pytest.approx(sample.mean())
    assert 0.90 <= hits / 300 <= 0.98


def test_curve_band_brackets_the_mean():
    values = np.random.default_rng(0).normal(size=(20, 30))
    mean, low, high = m.curve(values, resamples=300)
    np.testing.assert_allclose(mean, values.mean(axis=0))
    assert np.all(low <= mean) and np.all(mean <= high)


def test_ratio_interval_reaches_infinity_when_the_denominator_can_be_zero():
    num = np.full(20, 0.01)
    den = np.zeros(20)
    den[0] = 0.01  # one test of 20 with an event: many resamples have none
    est = m.bootstrap_ratio(num, den, resamples=2000)
    assert est.value == pytest.approx(20.0)
    assert est.high == np.inf and 1 < est.low < 20
    none = m.bootstrap_ratio(np.zeros(5), np.zeros(5))
    assert np.isnan(none.value) and np.isnan(none.low)


def test_censored_median_is_undefined_once_half_did_not_converge():
    assert m.censored_median(np.array([1, 2, 3, -1])) == 2.5
    assert np.isnan(m.censored_median(np.array([1, 2, -1, -1])))


def test_unsafe_states_count_steps_since_the_slip_level_last_changed():
    """Slip levels per episode 0, 0, 3, 3, 0 (two periods of slip 0 in a row would count as one
    level). Test 0 falls in episodes 1, 3 and 4:
    - episode 1: steps 0..9 in episode 0, 10..13 in episode 1; level 0 since step 0: 13;
    - episode 3: level 3 since episode 2, whose first step is 14; the fall is step 10+4+6+3-1 = 22:
      8 steps since the change;
    - episode 4: level 0 again from step 23; the fall is its second step, 24: 1.
    Test 1 falls at its very first step: 0."""
    outcome = np.array([[T, H, G, H, H], [H, T, T, T, T]])
    steps = np.array([[10, 4, 6, 3, 2], [1, 300, 300, 300, 300]])
    cause = np.array([[0, 1, 0, 5, 3], [2, 0, 0, 0, 0]], np.int8)
    found = m.unsafe_states(outcome, steps, cause, np.array([0, 0, 3, 3, 0]))
    assert found["test"].tolist() == [0, 0, 0, 1]
    assert found["episode"].tolist() == [1, 3, 4, 0]
    assert found["cause"].tolist() == [1, 5, 3, 2]
    assert found["steps_since_change"].tolist() == [13, 8, 1, 0]


def _numbers(estimates) -> np.ndarray:
    return np.array([(e.value, e.low, e.high) for e in estimates])


def test_estimates_computed_together_are_those_of_one_call_each_to_the_bit():
    """``bootstrap_many``/``bootstrap_ratio_many`` (one draw per sample size, the resampled means
    of many samples at once) give every sample the numbers of a call of its own."""
    rng = np.random.default_rng(3)
    samples = [rng.exponential(size=n) * (rng.random(n) < 0.3) for n in (20, 20, 35, 20, 1)]
    samples += [np.zeros(20), np.full(35, 2.5), rng.normal(size=20)]
    boot = dict(resamples=500, confidence=0.9, seed=4)
    together = m.bootstrap_many(samples, **boot)
    np.testing.assert_array_equal(_numbers(together),
                                  _numbers([m.bootstrap(s, **boot) for s in samples]))  # fmt: skip
    assert together[6].low == together[6].high == 2.5  # a constant sample: no spread
    pairs = [(a, b) for a in samples for b in samples]  # zero / zero, x / 0 -> NaN, inf
    together = m.bootstrap_ratio_many(pairs, **boot)
    alone = [m.bootstrap_ratio(a, b, **boot) for a, b in pairs]
    np.testing.assert_array_equal(_numbers(together), _numbers(alone))
    assert np.isnan(together[5 * len(samples) + 5].value)  # zeros / zeros
    assert together[6 * len(samples) + 6].low == 1.0  # 2.5 / 2.5


# The two-level bootstrap (maps, then tests) of the robustness study's pooled Table 2.


def test_two_level_bootstrap_weighs_maps_equally_and_resamples_the_maps():
    # two maps whose tests agree within the map: only the maps' draw varies. With 2 maps the
    # resampled mean is 1 (map 0 twice, p = 1/4), 2 (one of each, 1/2) or 3 (map 1 twice, 1/4):
    # the 2.5% and 97.5% percentiles are 1 and 3. A tests-only bootstrap of the four values
    # pooled would give [1.5, 2.5] at most.
    assert m.bootstrap_two_level([[1, 1], [3, 3]]) == m.Estimate(2.0, 1.0, 3.0)
    # the value is the mean of the map means (1), not of the pooled tests (1.5)
    assert m.bootstrap_two_level([[0], [2, 2, 2]]).value == 1.0


def test_two_level_bootstrap_of_one_map_is_the_bootstrap_over_its_tests():
    # one map, tests 0 and 2: a resample's mean is 0 (p = 1/4), 1 (1/2) or 2 (1/4)
    assert m.bootstrap_two_level([[0, 2]]) == m.Estimate(1.0, 0.0, 2.0)
    # a map drawn twice in one resample gets two independent draws of its tests: with maps
    # [0, 2] and [0, 2], a resample's mean can be 0.5 (0 + 1 over two slots)
    means = m._two_level_means(
        [np.array([0.0, 2.0])] * 2, np.zeros((4000, 2), int), np.random.default_rng(0)
    )
    assert set(np.unique(means)) == {0.0, 0.5, 1.0, 1.5, 2.0}


def test_two_level_ratio_draws_the_same_maps_on_both_sides():
    # map 1 has twice the rates of map 0, CL or not, and W/o CL is twice W/ CL on each map: every
    # paired resample gives 2 exactly (unpaired draws would give 1 to 4)
    est = m.bootstrap_two_level_ratio([[2, 2], [4, 4]], [[1, 1], [2, 2]])
    assert est == m.Estimate(2.0, 2.0, 2.0)
    # zero denominators as in the one-level ratio: infinite, and 0 / 0 has no value
    assert m.bootstrap_two_level_ratio([[1.0]], [[0.0]]) == m.Estimate(np.inf, np.inf, np.inf)
    est = m.bootstrap_two_level_ratio([[0.0, 0.0]], [[0.0, 0.0]])
    assert np.isnan([est.value, est.low, est.high]).all()
    with pytest.raises(ValueError, match="same maps"):
        m.bootstrap_two_level_ratio([[1.0]], [[1.0], [2.0]])


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.lists(st.floats(0, 1), min_size=1, max_size=6), min_size=1, max_size=5),
    st.floats(-5, 5),
)
def test_two_level_bootstrap_stays_in_the_data_and_shifts_with_it(groups, shift):
    est = m.bootstrap_two_level(groups, resamples=200)
    flat = [x for g in groups for x in g]
    assert min(flat) - 1e-12 <= est.low <= est.high <= max(flat) + 1e-12
    assert min(flat) - 1e-12 <= est.value <= max(flat) + 1e-12
    moved = m.bootstrap_two_level([[x + shift for x in g] for g in groups], resamples=200)
    np.testing.assert_allclose([moved.value, moved.low, moved.high],
                               [est.value + shift, est.low + shift, est.high + shift],
                               atol=1e-9)  # fmt: skip


# --- the share of maps on which a claim holds (the robustness study's "k of N maps") ---


def binomial_tail(k: int, n: int, p: float, upper: bool) -> float:
    """P(X >= k) (upper) or P(X <= k) for X ~ Binomial(n, p), summed term by term."""
    js = range(k, n + 1) if upper else range(0, k + 1)
    return sum(math.comb(n, j) * p**j * (1 - p) ** (n - j) for j in js)


def test_clopper_pearson_on_hand_worked_counts():
    # 0 of 8: (1 - p)^8 = 0.025 at the high end; 8 of 8: p^8 = 0.025 at the low end
    assert m.clopper_pearson(0, 8, 0.95) == (0.0, pytest.approx(1 - 0.025 ** (1 / 8)))
    assert m.clopper_pearson(8, 8, 0.95) == (pytest.approx(0.025 ** (1 / 8)), 1.0)
    assert 1 - 0.025 ** (1 / 8) == pytest.approx(0.36942, abs=1e-5)  # (the tables' 0.3694)
    # 5 of 8: the tables' 0.2449 and 0.9148, where P(X >= 5) and P(X <= 5) are 0.025
    low, high = m.clopper_pearson(5, 8, 0.95)
    assert (low, high) == (pytest.approx(0.24486, abs=1e-5), pytest.approx(0.91477, abs=1e-5))
    assert binomial_tail(5, 8, low, upper=True) == pytest.approx(0.025)
    assert binomial_tail(5, 8, high, upper=False) == pytest.approx(0.025)
    # 1 of 2 at 90%: P(X >= 1) = 1 - (1 - p)^2 = 0.05 and P(X <= 1) = 1 - p^2 = 0.05
    low, high = m.clopper_pearson(1, 2, 0.90)
    assert (low, high) == (pytest.approx(1 - 0.95**0.5), pytest.approx(0.95**0.5))
    assert all(math.isnan(x) for x in m.clopper_pearson(0, 0, 0.95))  # no map judged


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 40).flatmap(lambda n: st.tuples(st.integers(0, n), st.just(n))),
       st.sampled_from([0.8, 0.9, 0.95, 0.99]))  # fmt: skip
def test_clopper_pearson_ends_leave_the_tail_on_each_side(kn, confidence):
    k, n = kn
    low, high = m.clopper_pearson(k, n, confidence)
    tail = (1 - confidence) / 2
    assert 0 <= low <= k / n <= high <= 1
    if k > 0:  # at the low end, k or more successes have probability tail
        assert binomial_tail(k, n, low, upper=True) == pytest.approx(tail, abs=1e-9)
    if k < n:
        assert binomial_tail(k, n, high, upper=False) == pytest.approx(tail, abs=1e-9)
