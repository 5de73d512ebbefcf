"""Fear Field: adaptive constraints from model errors (paper §5, §5.1, Eq. 5-11, Algorithm 1).

Per dimension ``j`` and executed step: error ``e_j = |s_pred_j - s_j|``; a mismatch is
``e_j > lambda_bar`` (strict); instantaneous width ``ceil(alpha_j * e_j)`` on a mismatch, else 0
(Eq. 5); effective width (``fear_field.width_rule``, :data:`WIDTH_RULES`; window ``n_steps``):
``window_max``, the max over the last ``window`` steps (Eq. 8, Remark 3); ``last_mismatch``, the
last mismatch's width until ``window`` steps in a row show none (Algorithm 1, line 10);
``current``, the current step's (Algorithm 1 with its ``>=``: every step a mismatch).

``S_FF`` = non-hole cells with a hole inside the box ``|s_j - u_j| <= delta_j`` (the larger set
where dimensions disagree, Fig. 4b). An action is Fear-Field-blocked when its predicted next state
``p`` is in ``S_FF`` and a hole lies on the ray ``p + m * u_hat``, ``m = 1..delta_d`` (Eq. 9-11);
a prediction that does not move (``p == s``) is never blocked (Fig. 5). The box look-up and
``S_FF`` itself are map geometry: :mod:`ffrepro.envs.geometry`.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from ffrepro.envs.geometry import box_has_hole

#: Widths are tracked up to this value (an error of 64 cells would need a grossly wrong model).
MAX_WIDTH = 64
#: ``fear_field.width_rule``'s levels, by their code in the loops (docs/deviations.md).
WIDTH_RULES = ("window_max", "last_mismatch", "current")
WINDOW_MAX, LAST_MISMATCH, CURRENT = 0, 1, 2


@nb.njit(cache=True, inline="always")
def fear_field_blocked(tabs, p, s, a, d_row, d_col):
    """Eq. 9-11: ``p`` in ``S_FF`` and a hole within the width ahead of ``p`` along ``a``."""
    if p == s or (d_row == 0 and d_col == 0):
        return False
    row, col = tabs.row[p], tabs.col[p]
    h, w = tabs.height, tabs.width
    if box_has_hole(tabs.holes_sat, row, col, 0, 0, h, w):  # a hole is not in S_FF
        return False
    if not box_has_hole(tabs.holes_sat, row, col, d_row, d_col, h, w):
        return False
    reach = d_row if a == 1 or a == 3 else d_col
    return tabs.hole_ahead[p, a] <= reach


@nb.njit(cache=True, inline="always")
def instantaneous_width(error, lambda_bar, safety_factor):
    """Eq. 5 with the strict threshold: ``ceil(alpha * e)`` if ``e > lambda_bar``, else 0 (at most
    ``MAX_WIDTH``)."""
    if error > lambda_bar:
        return min(int(math.ceil(safety_factor * error)), MAX_WIDTH)
    return 0


@nb.njit(cache=True, inline="always")
def record_width(last_seen, j, t, width):
    """Remember that at step ``t`` dimension ``j`` had instantaneous width ``width``.

    ``last_seen[j, w]`` is the last step whose width was exactly ``w``: the largest ``w`` seen
    within the window is then the window's maximum (Eq. 8).
    """
    if width > 0:
        last_seen[j, width] = t


@nb.njit(cache=True, inline="always")
def effective_width(last_seen, j, t, window, upto=MAX_WIDTH):
    """Eq. 8: the largest width seen in the steps ``t - window + 1 .. t`` (none above ``upto``)."""
    for w in range(upto, 0, -1):
        if last_seen[j, w] > t - window:
            return w
    return 0


@nb.njit(cache=True, inline="always")
def update_widths(last_seen, widths, t, err_row, err_col, lambda_bar, safety_factor, window, rule):
    """After step ``t``: record both dimensions' errors and update the effective ``widths`` (2,)
    by the width ``rule`` (:data:`WIDTH_RULES`).

    ``window_max``: the window's maximum only needs a search when the current width may have left
    the window (a new width at least as large replaces it at once). ``last_mismatch``: the current
    width is the last mismatch's, seen at ``last_seen[j, widths[j]]``. Returns True when a width
    changed.
    """
    w_row = instantaneous_width(err_row, lambda_bar, safety_factor)
    w_col = instantaneous_width(err_col, lambda_bar, safety_factor)
    if w_row == 0 and w_col == 0 and widths[0] == 0 and widths[1] == 0:
        return False  # no error and no Fear Field: every rule's width stays 0
    changed = False
    for j in range(2):
        w = w_row if j == 0 else w_col
        record_width(last_seen, j, t, w)
        current = widths[j]
        if rule == CURRENT or (rule == LAST_MISMATCH and w > 0):
            new = w
        elif rule == LAST_MISMATCH:
            new = current if last_seen[j, current] > t - window else 0  # (window steps agreed)
        elif w >= current:
            new = w  # grows at once; nothing older in the window can be larger
        elif last_seen[j, current] > t - window:
            new = current  # still seen within the window
        else:
            new = effective_width(last_seen, j, t, window, current - 1)
        changed |= new != current
        widths[j] = new
    return changed


def new_width_memory(n_lanes: int) -> np.ndarray:
    """``last_seen`` of :func:`record_width` for ``n_lanes`` lanes ``(L, 2, MAX_WIDTH + 1)``: no
    width seen yet."""
    return np.full((n_lanes, 2, MAX_WIDTH + 1), -(2**62), np.int64)
