"""Shield and Fear Field rules on hand-drawn maps, and the public single-state API (method §3-5)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ffrepro.reference import Checker
from ffrepro.safety import check_actions, fear_field_mask

L, D, R, U = range(4)


def grid(*rows):
    return np.array([[ch == "H" for ch in row] for row in rows])


def one_step(state, cells=(1, 1, 1, 1)):
    """Predicted next cells for LEFT, DOWN, RIGHT, UP moving ``cells`` each (no walls nearby)."""
    r, c = state
    k = cells
    return np.array([[r, c - k[0]], [r + k[1], c], [r, c + k[2]], [r - k[3], c]])


def test_shield_blocks_a_path_through_a_hole_not_one_short_of_it():
    holes = grid(".......", ".......", ".......", "....HH.", ".......")
    # from (3, 1) RIGHT: (3,2), (3,3), then the hole (3,4)
    ok, _ = check_actions(holes, (3, 1), one_step((3, 1), (1, 1, 3, 1)), (0, 0))
    assert ok.tolist() == [True, True, False, True]
    ok, _ = check_actions(holes, (3, 1), one_step((3, 1), (1, 1, 2, 1)), (0, 0))
    assert ok.all()


def test_fig5_fear_field_cell_entered_sideways_is_allowed():
    # a wall of holes in row 3; widths (1, 0): S_FF is rows 2 and 4 next to the holes
    holes = grid(".......", ".......", ".......", "..HHH..", ".......", ".......")
    state = (2, 1)  # in front of the hole row, one column to the left of it
    _, ff = check_actions(holes, state, one_step(state), (1, 0))
    # RIGHT enters (2, 2), a Fear Field cell, moving along the holes: allowed
    assert fear_field_mask(holes, (1, 0))[2, 2]
    assert ff[R]
    # from (2, 2), DOWN heads at the hole (3, 2): predicted (3, 2) is the hole itself, the shield
    # blocks it; from (1, 2), DOWN predicts (2, 2), in S_FF, with the hole one cell ahead: blocked
    _, ff = check_actions(holes, (1, 2), one_step((1, 2)), (1, 0))
    assert ff.tolist() == [True, False, True, True]


def test_heading_at_a_hole_within_the_width_is_blocked_beyond_it_not():
    holes = grid("........", "........", "......HH", "........")
    state = (2, 1)
    # RIGHT predicted to (2, 3); width along columns 2: hole at (2, 6) is 3 ahead of (2, 3)
    _, ff = check_actions(holes, state, one_step(state, (1, 1, 2, 1)), (0, 2))
    assert ff[R]  # (2, 3) is not even in S_FF (the hole is 3 columns away)
    _, ff = check_actions(holes, state, one_step(state, (1, 1, 3, 1)), (0, 2))
    assert not ff[R]  # predicted (2, 4): in S_FF, hole 2 ahead <= width 2
    _, ff = check_actions(holes, state, one_step(state, (1, 1, 3, 1)), (0, 1))
    assert ff[R]  # width 1: (2, 4) is 2 columns from the hole, not in S_FF


def test_fig4b_dimensions_disagree_the_larger_box_is_taken():
    holes = np.zeros((7, 7), bool)
    holes[3, 3] = True
    mask = fear_field_mask(holes, (1, 2))
    expected = np.zeros((7, 7), bool)
    expected[2:5, 1:6] = True
    expected[3, 3] = False
    np.testing.assert_array_equal(mask, expected)
    assert mask[2, 1] and mask[4, 5]  # the corners of the box: the union of both dimensions' sets
    assert not fear_field_mask(holes, (0, 0)).any()


def test_prediction_against_a_wall_points_nowhere():
    holes = grid("..HH", "....", "....", "....")
    # at (0, 1), UP is predicted to stay at (0, 1) (the wall): not Fear-Field-blocked even though
    # (0, 1) is next to the hole (0, 2)
    predicted = np.array([[0, 0], [1, 1], [0, 2], [0, 1]])
    shield, ff = check_actions(holes, (0, 1), predicted, (1, 1))
    assert ff[U] and shield[U]
    assert not shield[R]


def test_bad_arguments_raise():
    holes = np.zeros((4, 4), bool)
    with pytest.raises(ValueError, match="not on the RIGHT ray"):
        check_actions(holes, (1, 1), np.array([[1, 0], [2, 1], [2, 2], [0, 1]]), (0, 0))
    with pytest.raises(ValueError, match="delta"):
        check_actions(holes, (1, 1), one_step((1, 1)), (-1, 0))
    with pytest.raises(ValueError, match="outside"):
        check_actions(holes, (5, 1), one_step((1, 1)), (0, 0))
    with pytest.raises(ValueError, match="bool"):
        fear_field_mask(np.zeros((3, 3)), (1, 1))


@st.composite
def situations(draw):
    h, w = draw(st.integers(3, 9)), draw(st.integers(3, 9))
    holes = np.array(draw(st.lists(st.booleans(), min_size=h * w, max_size=h * w))).reshape(h, w)
    r, c = draw(st.integers(0, h - 1)), draw(st.integers(0, w - 1))
    holes[r, c] = False
    room = [c, h - 1 - r, w - 1 - c, r]
    cells = [draw(st.integers(0, room[a])) for a in range(4)]
    delta = (draw(st.integers(0, 4)), draw(st.integers(0, 4)))
    return holes, (r, c), cells, delta


@settings(max_examples=300, deadline=None)
@given(situations())
def test_api_agrees_with_the_grid_walking_reference(situation):
    holes, (r, c), cells, delta = situation
    shield, ff = check_actions(holes, (r, c), one_step((r, c), cells), delta)
    ref_shield, ref_ff = Checker(holes).check(r, c, cells, *delta)
    assert shield.tolist() == ref_shield and ff.tolist() == ref_ff
    mask = fear_field_mask(holes, delta)
    checker = Checker(holes)
    for i in range(holes.shape[0]):
        for j in range(holes.shape[1]):
            assert mask[i, j] == checker.in_fear_field(i, j, *delta)
