"""The shield and Fear Field checks for one state: the readable public API (method §3-5).

>>> import numpy as np
>>> holes = np.zeros((5, 5), bool); holes[2, 4] = True
>>> predicted = np.array([[2, 1], [3, 2], [2, 3], [1, 2]])   # one cell per action from (2, 2)
>>> shield_ok, ff_ok = check_actions(holes, (2, 2), predicted, (0, 1))
>>> shield_ok.tolist(), ff_ok.tolist()
([True, True, True, True], [True, True, False, True])

:func:`check_actions` calls the simulation loops' own compiled rule
(:func:`ffrepro.agents.shield.action_masks`) on the same per-map tables; :func:`fear_field_mask`
makes ``S_FF`` with the same box look-up (:func:`ffrepro.envs.geometry.box_has_hole`).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from ffrepro.agents.shield import action_masks
from ffrepro.envs.geometry import SafetyTables, fear_field_set, safety_tables
from ffrepro.envs.lake import ACTION_DELTAS

__all__ = ["check_actions", "fear_field_mask"]


@lru_cache(maxsize=8)
def _tables(key: bytes, shape: tuple[int, int]) -> SafetyTables:
    return safety_tables(np.frombuffer(key, dtype=bool).reshape(shape))


def _holes(holes) -> np.ndarray:
    holes = np.asarray(holes)
    if holes.ndim != 2 or holes.dtype != bool:
        raise ValueError(f"holes must be a 2-D bool array, got {holes.dtype} {holes.shape}")
    return holes


def _delta(delta) -> tuple[int, int]:
    d = tuple(int(x) for x in delta)
    if len(d) != 2 or min(d) < 0 or any(int(x) != x for x in delta):
        raise ValueError(f"delta must be two non-negative ints (d_row, d_col), got {delta!r}")
    return d


def check_actions(holes, state, predicted, delta) -> tuple[np.ndarray, np.ndarray]:
    """``(shield_ok, fear_field_ok)``, bool arrays ``(4,)`` over LEFT, DOWN, RIGHT, UP.

    ``holes`` bool ``(H, W)``; ``state`` ``(row, col)``; ``predicted`` int ``(4, 2)``: the
    predicted next cell of each action, on that action's ray from ``state`` (else ``ValueError``);
    ``delta`` ``(d_row, d_col)``: the Fear Field widths. ``shield_ok[a]`` is False when the
    predicted path of ``a`` contains a hole; ``fear_field_ok[a]`` is False when the Fear Field
    blocks ``a``.
    """
    holes = _holes(holes)
    height, width = holes.shape
    row, col = (int(x) for x in state)
    if not (0 <= row < height and 0 <= col < width):
        raise ValueError(f"state {state!r} is outside the {height} x {width} grid")
    predicted = np.asarray(predicted)
    if predicted.shape != (4, 2):
        raise ValueError(f"predicted must have shape (4, 2), got {predicted.shape}")
    cells = np.zeros(4, np.int64)
    for a, ((dr, dc), (pr, pc)) in enumerate(zip(ACTION_DELTAS, predicted, strict=True)):
        k = (pr - row) * dr + (pc - col) * dc  # signed distance along the ray
        on_ray = (pr, pc) == (row + k * dr, col + k * dc) and k >= 0
        if not on_ray or not (0 <= pr < height and 0 <= pc < width):
            raise ValueError(
                f"predicted[{a}] = ({pr}, {pc}) is not on the {('LEFT', 'DOWN', 'RIGHT', 'UP')[a]}"
                f" ray from {(row, col)} inside the grid"
            )
        cells[a] = k
    d_row, d_col = _delta(delta)
    tabs = _tables(holes.tobytes(), holes.shape)
    shield_mask, ff_mask = action_masks(tabs, row * width + col, cells, True, True, d_row, d_col)
    bits = 1 << np.arange(4)
    return (shield_mask & bits) > 0, (ff_mask & bits) > 0


def fear_field_mask(holes, delta) -> np.ndarray:
    """``S_FF`` as a bool array ``(H, W)``: non-hole cells with a hole in the box of ``delta``."""
    return fear_field_set(_holes(holes), *_delta(delta))
