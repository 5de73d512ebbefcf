"""Adaptive exploration (paper §5.2, Algorithm 2; method §6).

A FIFO of the last ``k_b`` reached states, emptied at each episode start (``exploration.buffer``:
``episode``; ``runtime`` keeps it, and the epsilon it gives, for the whole runtime, Algorithm 2's
"while runtime"). After each step, ``n_rep`` = count of the buffer's mode; ``epsilon =
epsilon_adapt`` when ``n_rep >= n_loop``, else 0, whatever the runtime epsilon
(``curriculum.runtime_epsilon``, method §9) the other variants use.
Random actions are still proposals: the shield and the Fear Field check them
(``exploration.checked_by``, :data:`CHECKED_BY`: ``shield`` skips the Fear Field, ``none`` runs
them unchecked, see :mod:`ffrepro.agents.attribution`); this applies to every random proposal,
the runtime epsilon's too.

The loops never need ``n_rep`` itself, only whether it reaches ``n_loop``: that holds exactly when
some state occurs at least ``n_loop`` times, so they keep ``looping``, the number of such states,
which every step updates in O(1).
"""

from __future__ import annotations

import numba as nb

#: ``exploration.checked_by``'s levels, by their code in the loops (docs/deviations.md).
CHECKED_BY = ("shield_and_fear_field", "shield", "none")
CHECK_BOTH, CHECK_SHIELD, CHECK_NONE = 0, 1, 2
#: ``exploration.buffer``'s levels: the visited-states FIFO emptied each episode, or kept.
BUFFERS = ("episode", "runtime")


@nb.njit(cache=True, inline="always")
def clear(buffer, counts, fill):
    """Empty a buffer of ``fill`` states (episode start); returns ``(fill, head, looping)``."""
    for i in range(fill):
        counts[buffer[i]] = 0
    return 0, 0, 0


@nb.njit(cache=True, inline="always")
def push(buffer, counts, fill, head, looping, state, n_loop):
    """Add the reached ``state``; return ``(fill, head, looping)``, ``looping`` being how many
    states occur at least ``n_loop`` times in the buffer (``n_rep >= n_loop`` iff it is > 0).

    ``buffer`` (k_b,) ring of states, ``counts`` (S,) occurrences of each state; ``n_loop >= 1``
    (a state's count moves by one, so it reaches ``n_loop`` only by passing through it).
    """
    k_b = buffer.shape[0]
    if fill == k_b:  # drop the oldest
        dropped = buffer[head]
        c = counts[dropped]
        counts[dropped] = c - 1
        looping -= c == n_loop
    else:
        fill += 1
    buffer[head] = state
    c = counts[state] + 1
    counts[state] = c
    looping += c == n_loop
    head = head + 1 if head + 1 < k_b else 0  # (no modulo: a division costs a step's worth)
    return fill, head, looping


@nb.njit(cache=True, inline="always")
def adapted_epsilon(looping, epsilon_adapt):
    """Algorithm 2: explore while the robot loops (some state ``n_loop`` times in the buffer)."""
    return epsilon_adapt if looping > 0 else 0.0
