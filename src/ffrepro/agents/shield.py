"""Shield with a learned dynamics model (paper §3.4, Fig. 1; method §3-4).

An action is *shield-unsafe* when its predicted path, every cell from ``s`` (excluded) to the
predicted next state (included) along the action's direction, contains a hole; with
``shield.check=next_state`` only when the predicted next state is a hole (Eq. 9's
``s_pred in S_unsafe``). The safe policy
executes the allowed action of highest Q (:func:`ffrepro.agents.qlearning.greedy`); the fallback
chain is :func:`choose`, which also says who blocked the proposal; the loops then apply the
feedback rewards of the blocked proposal (-10 shield, -2 Fear Field only, Table 3).

Everything here reads the per-map :class:`~ffrepro.envs.geometry.SafetyTables`, so the compiled
loops and the readable API (:mod:`ffrepro.safety`) use the same numbers.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from ffrepro.agents.fear_field import fear_field_blocked
from ffrepro.agents.qlearning import greedy
from ffrepro.envs.geometry import box_has_hole
from ffrepro.envs.lake import ACTION_DELTAS

ALL_ACTIONS = 0b1111
#: The readings of ``shield.check``, the method's first: the predicted path, or its last cell.
SHIELD_CHECKS = ("path", "next_state")


def predicted_cells(displacement: np.ndarray) -> np.ndarray:
    """Cells each action is predicted to move along its own direction, from a model's table.

    ``displacement`` is ``(2, 3)``: rounded predicted displacement per dimension (row, col) for
    the intended inputs ``-1, 0, 1``. A prediction against the action's direction counts as 0.
    The other dimension's prediction (for input 0) is not used: see docs/deviations.md.
    """
    cells = np.empty(4, np.int64)
    for a, (dr, dc) in enumerate(ACTION_DELTAS):
        j, u = (0, dr) if dr else (1, dc)
        cells[a] = max(int(displacement[j, u + 1]) * u, 0)
    return cells


@nb.njit(cache=True, inline="always")
def predicted_next(room_ahead, width, s, a, cells):
    """``clip(s + cells * direction, grid)`` as a state index."""
    k = min(cells, room_ahead[s, a])
    if a == 0:
        return s - k
    if a == 1:
        return s + k * width
    if a == 2:
        return s + k
    return s - k * width


@nb.njit(cache=True)
def action_masks(tabs, s, cells, use_shield, use_ff, d_row, d_col, path_check=True):
    """Bit masks over actions (bit a set = allowed): ``(shield_ok, fear_field_ok)``. The shield
    checks the predicted path, or with ``path_check`` false the predicted next state only."""
    shield_ok = ALL_ACTIONS
    ff_ok = ALL_ACTIONS
    for a in range(4):
        p = predicted_next(tabs.room_ahead, tabs.width, s, a, cells[a])
        if use_shield and (
            tabs.hole_ahead[s, a] <= cells[a] if path_check
            else box_has_hole(tabs.holes_sat, tabs.row[p], tabs.col[p], 0, 0, tabs.height,
                              tabs.width)
        ):  # fmt: skip
            shield_ok &= ~(1 << a)
        if use_ff:
            if fear_field_blocked(tabs, p, s, a, d_row, d_col):
                ff_ok &= ~(1 << a)
    return shield_ok, ff_ok


@nb.njit(cache=True, inline="always")
def allowed_mask(shield_ok, ff_ok):
    """The fallback chain's allowed set: shield and Fear Field, else the shield alone, else all."""
    both = shield_ok & ff_ok
    if both:
        return both
    if shield_ok:
        return shield_ok
    return ALL_ACTIONS


@nb.njit(cache=True, inline="always")
def choose(q, s, proposal, shield_ok, ff_ok, rng, lane):
    """Execute the proposal if allowed, else the allowed action of highest Q (§3.4, method §4).

    Returns ``(action, blocked_by, infeasible)``: ``blocked_by`` is 0 (not blocked or executed
    anyway), 1 (shield) or 2 (Fear Field only). ``infeasible`` when no action is shield-safe and
    the proposal is executed.
    """
    if (shield_ok & ff_ok) >> proposal & 1:
        return proposal, 0, False
    if shield_ok == 0:
        return proposal, 0, True
    action = greedy(q, s, allowed_mask(shield_ok, ff_ok), rng, lane)
    if action == proposal:  # allowed once the Fear Field condition was dropped
        return action, 0, False
    blocked_by = 1 if not (shield_ok >> proposal & 1) else 2
    return action, blocked_by, False


@nb.njit(cache=True)
def shield_masks(tabs, cells, out, path_check=True):
    """``out[s]`` = the shield-ok bits of every state for one model's predicted ``cells``."""
    for s in range(out.shape[0]):
        out[s] = action_masks(tabs, s, cells, True, False, 0, 0, path_check)[0]

