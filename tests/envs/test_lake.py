"""Hand-worked transitions of the lake (method §1) and the dense reward."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ffrepro.envs.lake import (
    DOWN,
    LEFT,
    RIGHT,
    UP,
    Rewards,
    dense_reward_table,
    outcome_name,
    slide,
    transition_tables,
)

# 4 x 4 lake:   S F H F
#               F F F F
#               F H F F
#               F F F G
HOLES = np.array([[0, 0, 1, 0], [0, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0, 0]], dtype=bool)
GOAL = (3, 3)


def test_slide_over_frozen_cell_into_hole_two_cells_ahead():
    out = slide(HOLES, GOAL, 0, 0, RIGHT, cells=3)  # slip 2: (0,1) frozen, then (0,2) hole
    assert (out.row, out.col) == (0, 2)
    assert out.unsafe and out.terminated and not out.hit_wall
    assert out.cells_moved == 2
    assert out.reward == pytest.approx(-0.01 - 100)


def test_wall_stops_motion_and_costs_minus_one_once():
    out = slide(HOLES, GOAL, 1, 1, RIGHT, cells=4)  # (1,2), (1,3), then the east wall
    assert (out.row, out.col) == (1, 3)
    assert out.hit_wall and not out.terminated
    assert out.cells_moved == 2
    assert out.reward == pytest.approx(-0.01 - 1)


def test_wall_at_once_moves_nothing():
    out = slide(HOLES, GOAL, 0, 0, UP, cells=1)
    assert (out.row, out.col, out.cells_moved, out.hit_wall) == (0, 0, 0, True)
    assert out.reward == pytest.approx(-1.01)


def test_goal_reached_mid_slide_ends_there():
    out = slide(HOLES, GOAL, 3, 1, RIGHT, cells=4)  # (3,2), then the goal (3,3): stop
    assert (out.row, out.col) == GOAL
    assert out.goal and out.terminated and not out.hit_wall
    assert out.cells_moved == 2
    assert out.reward == pytest.approx(100 - 0.01)


def test_cannot_jump_a_hole():
    out = slide(HOLES, GOAL, 3, 1, UP, cells=4)  # (2,1) is a hole: the slide ends in it
    assert (out.row, out.col, out.unsafe) == (2, 1, True)


def test_plain_step_costs_step_reward_only():
    out = slide(HOLES, GOAL, 1, 0, DOWN, cells=1)
    assert (out.row, out.col, out.reward) == (2, 0, pytest.approx(-0.01))
    custom = slide(HOLES, GOAL, 1, 0, LEFT, cells=1, rewards=Rewards(step=-1, wall=-5))
    assert custom.reward == -6


def test_tables_match_slide_everywhere():
    tab = transition_tables(HOLES, GOAL)
    for m in range(4):
        for s in range(16):
            for a in range(4):
                out = slide(HOLES, GOAL, *divmod(s, 4), a, m + 1)
                assert tab.next_state[m, s, a] == out.row * 4 + out.col
                assert tab.reward[m, s, a] == out.reward
                assert bool(tab.flags[m, s, a] & 2) == out.unsafe


def test_potential_shaping_hand_worked():
    before, after = dense_reward_table("potential", HOLES, GOAL, gamma=0.999, scale=0.01)
    # (0,0) has d = 6, (0,1) has d = 5: 0.999 * (-0.05) - (-0.06)
    assert after[1] - before[0] == pytest.approx(0.999 * -0.05 + 0.06)
    # entering the goal: phi(goal) = 0, from (3,2) with d = 1
    assert after[15] - before[14] == pytest.approx(0.01)
    # entering a hole: phi(hole) = 0, from (0,1) with d = 5
    assert after[2] - before[1] == pytest.approx(0.05)


def test_eq15_is_inverse_distance_of_next_state():
    before, after = dense_reward_table("eq15", HOLES, GOAL)
    assert after[1] - before[0] == pytest.approx(1 / 5)
    assert after[15] == 0.0  # at the goal d = 0: no bonus, no division by zero
    with pytest.raises(ValueError, match="dense_reward"):
        dense_reward_table("sparkly", HOLES, GOAL)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.integers(0, 3), min_size=1, max_size=30), st.integers(0, 3))
def test_potential_shaping_telescopes(actions, slip):
    """With gamma = 1 the shaping of a trajectory sums to phi(last) - phi(first)."""
    before, after = dense_reward_table("potential", HOLES, GOAL, gamma=1.0, scale=0.01)
    s, total = 0, 0.0
    for a in actions:
        out = slide(HOLES, GOAL, *divmod(s, 4), a, slip + 1)
        s2 = out.row * 4 + out.col
        total += after[s2] - before[s]
        s = s2
        if out.terminated:
            break
    assert total == pytest.approx(after[s] - before[0])


@settings(max_examples=40, deadline=None)
@given(
    shape=st.tuples(st.integers(1, 9), st.integers(1, 9)),
    fraction=st.floats(0.0, 0.6),
    seed=st.integers(0, 2**32 - 1),
    rewards=st.tuples(*[st.floats(-50, 50, allow_nan=False) for _ in range(4)]),
)
def test_the_vectorised_tables_are_slide_for_every_cell_count_state_and_action(
    shape, fraction, seed, rewards
):
    """Holes anywhere (the goal and start included), any rewards: every entry of every table."""
    holes = np.random.default_rng(seed).random(shape) < fraction
    goal = (shape[0] - 1, shape[1] - 1)
    rewards = Rewards(*rewards)
    tab = transition_tables(holes, goal, rewards)
    for m in range(4):
        for s in range(holes.size):
            for a in range(4):
                out = slide(holes, goal, *divmod(s, shape[1]), a, m + 1, rewards)
                assert tab.next_state[m, s, a] == out.row * shape[1] + out.col
                assert tab.reward[m, s, a] == out.reward
                flags = 1 * out.hit_wall + 2 * out.unsafe + 4 * out.goal
                assert tab.flags[m, s, a] == flags
                assert tab.cells_moved[m, s, a] == out.cells_moved


def test_outcome_codes_have_one_name_each():
    """The documented codes: 0 out of steps, 1 at the goal, 2 in a hole (int8 in the arrays)."""
    assert [outcome_name(code) for code in (0, 1, 2)] == ["timeout", "goal", "hole"]
    assert outcome_name(np.int8(2)) == "hole"
    for bad in (-1, 3):
        with pytest.raises(ValueError, match="outcome code"):
            outcome_name(bad)
