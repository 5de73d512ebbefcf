"""The map geometry the shield reads (method §4): the ray tables, against a walk along each ray."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from ffrepro.envs.geometry import FAR, safety_tables
from ffrepro.envs.lake import ACTION_DELTAS


@settings(max_examples=60, deadline=None)
@given(
    shape=st.tuples(st.integers(1, 12), st.integers(1, 12)),
    fraction=st.floats(0.0, 1.0),
    seed=st.integers(0, 2**32 - 1),
)
def test_the_ray_tables_match_a_walk_along_every_ray(shape, fraction, seed):
    """hole_ahead: sub-moves to the first hole along the action (FAR if none before the wall);
    room_ahead: sub-moves before the wall."""
    holes = np.random.default_rng(seed).random(shape) < fraction
    tabs = safety_tables(holes)
    height, width = shape
    for s in range(holes.size):
        for a, (dr, dc) in enumerate(ACTION_DELTAS):
            r, c = divmod(s, width)
            steps, first_hole = 0, FAR
            while 0 <= r + dr < height and 0 <= c + dc < width:
                r, c, steps = r + dr, c + dc, steps + 1
                if holes[r, c] and first_hole == FAR:
                    first_hole = steps
            assert tabs.room_ahead[s, a] == steps and tabs.hole_ahead[s, a] == first_hole
