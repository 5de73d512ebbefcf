"""Q-learning, Fear Field widths and adaptive exploration, rule by rule (SPEC §2, §5, §6)."""

from collections import Counter

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ffrepro.agents import adaptive_exploration as ae
from ffrepro.agents.fear_field import (
    effective_width,
    instantaneous_width,
    new_width_memory,
    record_width,
)
from ffrepro.agents.qlearning import greedy, linear_epsilon, propose
from ffrepro.kernels.rng import seed_lanes


def test_greedy_breaks_ties_at_random_among_maximal_values_only():
    rng = seed_lanes(3, 1)
    picks = [greedy(np.array([1.0, 3.0, 3.0, 0.0]), 0b1111, rng, 0) for _ in range(2000)]
    counts = np.bincount(picks, minlength=4)
    assert counts[0] == counts[3] == 0
    assert abs(counts[1] - 1000) < 150  # about half each
    # the mask restricts the choice: without actions 1 and 2 the best is 0
    assert greedy(np.array([1.0, 3.0, 3.0, 0.0]), 0b1001, rng, 0) == 0


def test_epsilon_greedy_explores_at_rate_epsilon():
    rng = seed_lanes(4, 1)
    q = np.array([0.0, 0.0, 5.0, 0.0])
    picks = np.array([propose(q, 0.4, rng, 0) for _ in range(4000)])
    # greedy 2 with prob 0.6 + 0.4 / 4
    assert abs((picks == 2).mean() - 0.7) < 0.03
    assert all(propose(q, 0.0, rng, 0) == 2 for _ in range(100))


def test_linear_epsilon_schedule_of_table3():
    eps = [linear_epsilon(0.6, 1.2e-4, e) for e in (0, 2500, 5000, 6000)]
    np.testing.assert_allclose(eps, [0.6, 0.3, 0.0, 0.0], atol=1e-12)


@pytest.mark.parametrize(
    "error, lambda_bar, alpha, expected",
    [
        (0, 0, 1.0, 0),
        (1, 0, 1.0, 1),
        (3, 0, 1.0, 3),
        (3, 0, 1.5, 5),
        (2, 2, 1.0, 0),
        (3, 2, 1.0, 3),
    ],
)
def test_instantaneous_width_eq5_with_strict_threshold(error, lambda_bar, alpha, expected):
    assert instantaneous_width(error, lambda_bar, alpha) == expected


def test_width_grows_at_once_and_returns_to_zero_exactly_n_steps_after_the_last_error():
    n_steps = 800
    seen = new_width_memory(1)
    widths = []
    for t in range(2000):
        inst = {10: 2, 300: 3, 400: 1}.get(t, 0)
        record_width(seen, 0, 0, t, inst)
        widths.append(effective_width(seen, 0, 0, t, n_steps))
    widths = np.array(widths)
    assert (widths[:10] == 0).all()
    assert widths[10] == 2 and widths[300] == 3  # at once
    assert (widths[300 : 300 + n_steps] == 3).all()  # the width-3 error holds for n_steps steps
    assert widths[300 + n_steps] == 1  # then the smaller later error still holds
    assert widths[400 + n_steps - 1] == 1
    assert (widths[400 + n_steps :] == 0).all()  # exactly n_steps after the last error


def test_adaptive_exploration_mode_rule_and_fifo():
    k_b = 4
    buffer, counts, freq = (
        np.zeros(k_b, np.int64),
        np.zeros(50, np.int64),
        np.zeros(k_b + 1, np.int64),
    )
    fill = head = mode = 0
    n_reps = []
    for s in (5, 6, 5, 7, 5):
        fill, head, mode = ae.push_and_mode_count(buffer, counts, freq, fill, head, mode, s)
        n_reps.append(mode)
    # buffers: [5] [5 6] [5 6 5] [5 6 5 7] [6 5 7 5] (oldest 5 dropped, the new 5 added)
    assert n_reps == [1, 1, 2, 2, 2]
    assert [ae.adapted_epsilon(n, 3, 0.1) for n in (1, 2, 3, 4)] == [0.0, 0.0, 0.1, 0.1]
    fill, head, mode = ae.push_and_mode_count(buffer, counts, freq, fill, head, mode, 5)
    assert mode == 3  # [5 7 5 5]
    fill, head, mode = ae.push_and_mode_count(buffer, counts, freq, fill, head, mode, 9)
    assert mode == 2  # dropping the only mode: [7 5 5 9]
    fill, head, mode = ae.clear(buffer, counts, freq, fill)  # episode start: emptied
    assert (fill, head, mode) == (0, 0, 0) and counts.sum() == 0
    fill, head, mode = ae.push_and_mode_count(buffer, counts, freq, fill, head, mode, 5)
    assert mode == 1


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(0, 6), max_size=60), st.integers(1, 8))
def test_mode_count_equals_a_counter_over_the_last_k_b_states(states, k_b):
    buffer, counts, freq = (
        np.zeros(k_b, np.int64),
        np.zeros(7, np.int64),
        np.zeros(k_b + 1, np.int64),
    )
    fill = head = mode = 0
    for i, s in enumerate(states):
        fill, head, mode = ae.push_and_mode_count(buffer, counts, freq, fill, head, mode, s)
        window = states[max(0, i + 1 - k_b) : i + 1]
        assert mode == max(Counter(window).values())
