"""Tabular Q-learning (paper §3.3, Table 3; method §2).

``Q(s,a) += alpha * (r + gamma * max_a' Q(s',a') * (1 - terminated) - Q(s,a))``,
``alpha = 0.4``, ``gamma = 0.999``; truncation is not termination. With a shield the ``max`` runs
over the actions the shield would allow in ``s'`` (shield-aware bootstrap). Proposals are
epsilon-greedy; ties among maximal values are broken at random with the lane's own RNG. The
``num_envs`` instances of a test share one table; their updates of one step are summed
(collisions accumulate) or, with ``qlearning.shared_updates=averaged``, averaged per ``(s, a)``
(the loops apply them: :mod:`ffrepro.kernels.agent`).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from ffrepro.rng import integer, uniform


@nb.njit(cache=True, inline="always")
def greedy(q, s, mask, rng, lane):
    """Action of highest ``q[s, a]`` among the bits of ``mask``; ties at random.

    The rules take the table and the state rather than the row ``q[s]``: a row view would cost
    a reference count every step (see :mod:`ffrepro.kernels.borrow`).
    """
    best = -np.inf
    n_best = 0
    for a in range(4):
        if mask >> a & 1:
            if q[s, a] > best:
                best = q[s, a]
                n_best = 1
            elif q[s, a] == best:
                n_best += 1
    pick = integer(rng, lane, n_best) if n_best > 1 else 0
    for a in range(4):
        if mask >> a & 1 and q[s, a] == best:
            if pick == 0:
                return a
            pick -= 1
    return -1  # empty mask: never asked for


@nb.njit(cache=True, inline="always")
def propose_explored(q, s, epsilon, rng, lane):
    """Epsilon-greedy proposal over all four actions (no random draw when ``epsilon == 0``), and
    whether it is a random one (an exploration)."""
    if epsilon > 0.0 and uniform(rng, lane) < epsilon:
        return integer(rng, lane, 4), True
    return greedy(q, s, 0b1111, rng, lane), False


@nb.njit(cache=True, inline="always")
def propose(q, s, epsilon, rng, lane):
    """The proposal of :func:`propose_explored` alone."""
    return propose_explored(q, s, epsilon, rng, lane)[0]


@nb.njit(cache=True, inline="always")
def max_over(q, s, mask):
    """``max`` of ``q[s]`` over the bits of ``mask`` (the bootstrap of the target)."""
    best = -np.inf
    for a in range(4):
        if mask >> a & 1 and q[s, a] > best:
            best = q[s, a]
    return best


@nb.njit(cache=True, inline="always")
def td_target(reward, gamma, bootstrap, terminated):
    return reward if terminated else reward + gamma * bootstrap


@nb.njit(cache=True)
def linear_epsilon(start, decay, episode):
    """Table 3's schedule for the episode: ``max(0, start - decay * episode)``."""
    return max(0.0, start - decay * episode)
