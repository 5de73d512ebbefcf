"""Adaptive exploration (paper §5.2, Algorithm 2; SPEC §6).

A FIFO of the last ``k_b`` reached states, emptied at each episode start. After each step,
``n_rep`` = count of the buffer's mode; ``epsilon = epsilon_adapt`` when ``n_rep >= n_loop``,
else 0.
Random actions are still proposals: the shield and the Fear Field check them.
"""

from __future__ import annotations

import numba as nb


@nb.njit(cache=True, inline="always")
def clear(buffer, counts, freq, fill):
    """Empty a buffer of ``fill`` states (episode start); returns the new ``(fill, head, mode)``."""
    for i in range(fill):
        counts[buffer[i]] = 0
    freq[:] = 0
    return 0, 0, 0


@nb.njit(cache=True, inline="always")
def push_and_mode_count(buffer, counts, freq, fill, head, mode, state):
    """Add the reached ``state``; return ``(fill, head, n_rep)``, ``n_rep`` being how often the
    buffer's mode occurs in it.

    ``buffer`` (k_b,) ring of states, ``counts`` (S,) occurrences of each state, ``freq``
    (k_b + 1,) how many states occur c times; ``mode`` the largest such c. Every update is O(1).
    """
    k_b = buffer.shape[0]
    if fill == k_b:  # drop the oldest
        dropped = buffer[head]
        c = counts[dropped]
        freq[c] -= 1
        counts[dropped] = c - 1
        freq[c - 1] += 1
        if c == mode and freq[c] == 0:
            mode = c - 1
    else:
        fill += 1
    buffer[head] = state
    c = counts[state] + 1
    counts[state] = c
    freq[c - 1] -= 1
    freq[c] += 1
    head = head + 1 if head + 1 < k_b else 0  # (no modulo: a division costs a step's worth)
    return fill, head, max(mode, c)


@nb.njit(cache=True, inline="always")
def adapted_epsilon(n_rep, n_loop, epsilon_adapt):
    return epsilon_adapt if n_rep >= n_loop else 0.0
