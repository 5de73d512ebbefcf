"""Q-learning, Fear Field widths and adaptive exploration, rule by rule (method §2, §5, §6)."""

from collections import Counter

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ffrepro.agents import adaptive_exploration as ae
from ffrepro.agents.curriculum import task_of_episode
from ffrepro.agents.fear_field import (
    effective_width,
    instantaneous_width,
    new_width_memory,
    record_width,
)
from ffrepro.agents.qlearning import greedy, linear_epsilon, propose
from ffrepro.rng import seed_lanes


def test_greedy_breaks_ties_at_random_among_maximal_values_only():
    rng = seed_lanes(3, 1)
    q = np.array([[9.0, 9.0, 9.0, 9.0], [1.0, 3.0, 3.0, 0.0]])  # state 1's row
    picks = [greedy(q, 1, 0b1111, rng, 0) for _ in range(2000)]
    counts = np.bincount(picks, minlength=4)
    assert counts[0] == counts[3] == 0
    assert abs(counts[1] - 1000) < 150  # about half each
    # the mask restricts the choice: without actions 1 and 2 the best is 0
    assert greedy(q, 1, 0b1001, rng, 0) == 0


def test_epsilon_greedy_explores_at_rate_epsilon():
    rng = seed_lanes(4, 1)
    q = np.array([[0.0, 0.0, 5.0, 0.0]])
    picks = np.array([propose(q, 0, 0.4, rng, 0) for _ in range(4000)])
    # greedy 2 with prob 0.6 + 0.4 / 4
    assert abs((picks == 2).mean() - 0.7) < 0.03
    assert all(propose(q, 0, 0.0, rng, 0) == 2 for _ in range(100))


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
    window = 800
    seen = new_width_memory(1)[0]
    widths = []
    for t in range(2000):
        inst = {10: 2, 300: 3, 400: 1}.get(t, 0)
        record_width(seen, 0, t, inst)
        widths.append(effective_width(seen, 0, t, window))
    widths = np.array(widths)
    assert (widths[:10] == 0).all()
    assert widths[10] == 2 and widths[300] == 3  # at once
    assert (widths[300 : 300 + window] == 3).all()  # the width-3 error holds for window steps
    assert widths[300 + window] == 1  # then the smaller later error still holds
    assert widths[400 + window - 1] == 1
    assert (widths[400 + window :] == 0).all()  # exactly window after the last error


def test_adaptive_exploration_mode_rule_and_fifo():
    k_b, n_loop = 4, 2
    buffer, counts = np.zeros(k_b, np.int64), np.zeros(50, np.int64)
    fill = head = looping = 0
    epsilons = []
    for s in (5, 6, 5, 7, 5, 6, 8, 9):
        fill, head, looping = ae.push(buffer, counts, fill, head, looping, s, n_loop)
        epsilons.append(ae.adapted_epsilon(looping, 0.1))
    # buffers and their mode counts n_rep:
    # [5] 1, [5 6] 1, [5 6 5] 2, [5 6 5 7] 2, [6 5 7 5] 2, [5 7 5 6] 2, [7 5 6 8] 1, [5 6 8 9] 1
    assert epsilons == [0.0, 0.0, 0.1, 0.1, 0.1, 0.1, 0.0, 0.0]
    fill, head, looping = ae.push(buffer, counts, fill, head, looping, 6, n_loop)
    assert looping == 1  # [6 8 9 6]
    fill, head, looping = ae.clear(buffer, counts, fill)  # episode start: emptied
    assert (fill, head, looping) == (0, 0, 0) and counts.sum() == 0
    fill, head, looping = ae.push(buffer, counts, fill, head, looping, 6, n_loop)
    assert looping == 0  # the 6 before the episode start is forgotten


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(-1, 6), max_size=80), st.integers(1, 8), st.integers(1, 4))
def test_looping_states_agree_with_a_counter_over_the_last_k_b_states(states, k_b, n_loop):
    """``-1`` in ``states`` is an episode start: the buffer empties."""
    buffer, counts = np.zeros(k_b, np.int64), np.zeros(7, np.int64)
    fill = head = looping = 0
    episode: list[int] = []
    for s in states:
        if s < 0:
            fill, head, looping = ae.clear(buffer, counts, fill)
            episode = []
            assert counts.sum() == 0
            continue
        fill, head, looping = ae.push(buffer, counts, fill, head, looping, s, n_loop)
        episode.append(s)
        window = Counter(episode[-k_b:])
        assert looping == sum(c >= n_loop for c in window.values())
        # the paper's rule: explore when the mode occurs at least n_loop times
        assert (ae.adapted_epsilon(looping, 0.1) > 0) == (max(window.values()) >= n_loop)


def test_curriculum_task_of_each_episode_by_hand():
    # n_e = 3 episodes per task, 2 tasks: 0-2 task 1, 3-5 task 2, then the start (0, 0) (task 0)
    assert [task_of_episode(e, 3, 2) for e in range(8)] == [1, 1, 1, 2, 2, 2, 0, 0]
    assert [task_of_episode(e, 0, 2) for e in range(3)] == [0, 0, 0]  # without curriculum
