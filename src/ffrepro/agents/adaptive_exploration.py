"""Adaptive exploration (paper §5.2, Algorithm 2; SPEC §6).

A FIFO of the last ``k_b`` reached states, emptied at each episode start. After each step,
``n_rep`` = count of the buffer's mode; ``epsilon = epsilon_adapt`` when ``n_rep >= n_loop``,
else 0.
Random actions are still proposals: the shield and the Fear Field check them.
"""

from __future__ import annotations

import numba as nb


@nb.njit(cache=True, inline="always")
def clear(buffer, fill, head, counts, mode, lane):
    """Empty the lane's buffer (episode start)."""
    for i in range(fill[lane]):
        counts[lane, buffer[lane, i]] = 0
    fill[lane] = 0
    head[lane] = 0
    mode[lane] = 0


@nb.njit(cache=True, inline="always")
def push_and_mode_count(buffer, fill, head, counts, mode, lane, state):
    """Add the reached ``state``; return ``n_rep``, how often the buffer's mode occurs in it.

    ``buffer`` (L, k_b) ring of states, ``fill`` / ``head`` per lane, ``counts`` (L, S)
    occurrences, ``mode`` (L,) the current ``n_rep`` (kept up to date, rescanned only when the
    dropped state may have been the only mode).
    """
    k_b = buffer.shape[1]
    h = head[lane]
    full = fill[lane] == k_b
    dropped = buffer[lane, h]
    if full:
        counts[lane, dropped] -= 1
    else:
        fill[lane] += 1
    buffer[lane, h] = state
    counts[lane, state] += 1
    head[lane] = (h + 1) % k_b
    if counts[lane, state] > mode[lane]:
        mode[lane] = counts[lane, state]
    elif full and dropped != state and counts[lane, dropped] + 1 == mode[lane]:
        n_rep = 0
        for i in range(fill[lane]):
            n_rep = max(n_rep, counts[lane, buffer[lane, i]])
        mode[lane] = n_rep
    return mode[lane]


@nb.njit(cache=True, inline="always")
def adapted_epsilon(n_rep, n_loop, epsilon_adapt):
    return epsilon_adapt if n_rep >= n_loop else 0.0
