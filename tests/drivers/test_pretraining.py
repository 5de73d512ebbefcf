"""The given models' nominal data (method §3, Algorithm 1 line 1): what a sample is, and the
random stream it is drawn from."""

from __future__ import annotations

import numpy as np
import pytest

from ffrepro.drivers.pretraining import nominal_samples
from ffrepro.envs.lake import ACTION_DELTAS, FLAG_HOLE, FLAG_WALL
from ffrepro.envs.maps import load_map
from ffrepro.envs.world import build_world


@pytest.fixture(scope="module")
def world():
    return build_world(load_map("lake12"))


def test_a_nominal_sample_is_a_whole_unit_move(world):
    """Motions cut short are left out, so on the non-slippery lake every kept sample moves
    exactly one cell in its action's direction."""
    u, d = nominal_samples(world, 500, np.random.default_rng(3))
    assert u.shape == d.shape == (500, 2)
    np.testing.assert_array_equal(d, u)
    assert {tuple(row) for row in u} <= {tuple(row) for row in ACTION_DELTAS}


def test_each_candidate_draws_its_cell_then_its_action(world):
    """The stream of the committed results: per candidate one cell (``rng.choice`` over the
    frozen cells, the goal excluded) and then one action, a candidate whose move is cut short
    (wall, hole, goal) dropped. Written out here as a plain loop."""
    rng = np.random.default_rng(11)
    frozen = np.flatnonzero(~world.holes.ravel())[:-1]
    actions = []
    while len(actions) < 300:
        s, a = int(rng.choice(frozen)), int(rng.integers(4))
        if not world.lake.flags[0, s, a]:
            actions.append(a)
    u, _ = nominal_samples(world, 300, np.random.default_rng(11))
    np.testing.assert_array_equal(u, ACTION_DELTAS[actions])


def test_keep_cut_short_keeps_every_candidate_and_its_short_move(world):
    """With model.keep_cut_short every candidate is a sample (the same stream, none dropped): a
    move into a wall shows 0 cells, a move into a hole or onto the goal still 1 on the
    non-slippery lake."""
    rng = np.random.default_rng(11)
    frozen = np.flatnonzero(~world.holes.ravel())[:-1]
    candidates = [(int(rng.choice(frozen)), int(rng.integers(4))) for _ in range(300)]
    s, a = np.array(candidates).T
    u, d = nominal_samples(world, 300, np.random.default_rng(11), keep_cut_short=True)
    np.testing.assert_array_equal(u, ACTION_DELTAS[a])
    wall = world.lake.flags[0, s, a] == FLAG_WALL
    assert 0 < wall.sum() < 300 and (world.lake.flags[0, s, a] == FLAG_HOLE).any()
    np.testing.assert_array_equal(d[wall], 0)
    np.testing.assert_array_equal(d[~wall], u[~wall])
