"""Map geometry the shield and the Fear Field read (method §4-5): rays and boxes of holes.

Per map, once: along each action's ray from each state, the sub-moves to the first hole and to
the wall (:func:`safety_tables`); the summed-area table of the holes, which answers "is there a
hole in this box?" in four look-ups (:func:`box_has_hole`); and ``S_FF``, the non-hole cells with a
hole in the box of the Fear Field's widths (:func:`fear_field_set`). Nothing here depends on an
agent: the rules in :mod:`ffrepro.agents` read these tables.
"""

from __future__ import annotations

from typing import NamedTuple

import numba as nb
import numpy as np

from ffrepro.envs.lake import ACTION_DELTAS

FAR = np.int16(10_000)  # "no hole ahead before the wall"


class SafetyTables(NamedTuple):
    """Per-map look-ups shared by the shield and the Fear Field (state index ``row * W + col``)."""

    hole_ahead: np.ndarray  # (S, 4) int16: sub-moves from s along a to the first hole, else FAR
    room_ahead: np.ndarray  # (S, 4) int16: sub-moves from s along a before the wall
    holes_sat: np.ndarray  # (H + 1, W + 1) int32: summed-area table of the holes
    row: np.ndarray  # (S,) int64 row of each state
    col: np.ndarray  # (S,) int64 column of each state
    height: int
    width: int


@nb.njit(cache=True)
def _rays(holes, deltas):
    """Per state and action: sub-moves to the first hole ahead (FAR if none) and to the wall.

    One pass per action, walking each line against the action's direction and carrying the
    distance to the nearest hole seen: O(states), so a 2000 x 2000 map takes a blink."""
    height, width = holes.shape
    hole_ahead = np.full((height * width, 4), FAR, np.int16)
    room_ahead = np.zeros((height * width, 4), np.int16)
    for a in range(4):
        d_row, d_col = deltas[a, 0], deltas[a, 1]
        lines, length = (height, width) if d_row == 0 else (width, height)
        for line in range(lines):
            nearest = -1  # sub-moves from the previous cell to its first hole ahead
            for i in range(length):  # i: cells from the wall ahead
                k = length - 1 - i if d_row + d_col > 0 else i
                r, c = (line, k) if d_row == 0 else (k, line)
                s = r * width + c
                room_ahead[s, a] = i
                if nearest >= 0:
                    hole_ahead[s, a] = nearest
                # for the next cell (one further from the wall): this one is 1 sub-move ahead
                if holes[r, c]:
                    nearest = 1
                elif nearest >= 0:
                    nearest += 1
    return hole_ahead, room_ahead


def safety_tables(holes: np.ndarray) -> SafetyTables:
    """Build :class:`SafetyTables` for a hole array ``(H, W)``."""
    height, width = holes.shape
    hole_ahead, room_ahead = _rays(holes, ACTION_DELTAS)
    rows, cols = np.divmod(np.arange(height * width, dtype=np.int64), width)
    return SafetyTables(hole_ahead, room_ahead, holes_summed_area(holes), rows, cols, height, width)


@nb.njit(cache=True, inline="always")
def box_has_hole(holes_sat, row, col, d_row, d_col, height, width):
    """Any hole in the box of half-widths ``(d_row, d_col)`` around ``(row, col)``?"""
    r0, r1 = max(row - d_row, 0), min(row + d_row, height - 1) + 1
    c0, c1 = max(col - d_col, 0), min(col + d_col, width - 1) + 1
    return holes_sat[r1, c1] - holes_sat[r0, c1] - holes_sat[r1, c0] + holes_sat[r0, c0] > 0


def holes_summed_area(holes: np.ndarray) -> np.ndarray:
    """``(H + 1, W + 1)`` int32 summed-area table of the holes, for :func:`box_has_hole`."""
    sat = np.zeros((holes.shape[0] + 1, holes.shape[1] + 1), np.int32)
    sat[1:, 1:] = holes.astype(np.int32).cumsum(0).cumsum(1)
    return sat


def fear_field_set(holes: np.ndarray, d_row: int, d_col: int) -> np.ndarray:
    """``S_FF`` as a bool array ``(H, W)`` (box dilation of the holes, holes excluded)."""
    height, width = holes.shape
    sat = holes_summed_area(holes)
    mask = np.zeros_like(holes)
    for r in range(height):
        for c in range(width):
            mask[r, c] = not holes[r, c] and box_has_hole(sat, r, c, d_row, d_col, height, width)
    return mask
