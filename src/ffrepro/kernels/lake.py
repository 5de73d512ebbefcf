"""The fast face of the lake (method §1): one step is three table look-ups.

:func:`ffrepro.envs.lake.transition_tables` tabulates the readable rule; these loops only index it.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from ffrepro.envs.lake import FLAG_GOAL, FLAG_HOLE
from ffrepro.rng import integer, uniform


@nb.njit(cache=True, inline="always")
def cells_to_move(rng, lane, slip, slip_prob):
    """``1 + slip`` cells, each extra cell kept with probability ``slip_prob`` (method §1)."""
    if slip_prob >= 1.0:
        return 1 + slip
    m = 1
    for _ in range(slip):
        if uniform(rng, lane) < slip_prob:
            m += 1
    return m


@nb.njit(cache=True, inline="always")
def lake_step(next_state, reward, flags, s, a, cells):
    """``(s', r, flags)`` of action ``a`` in state ``s`` moving ``cells`` cells."""
    i = cells - 1
    return next_state[i, s, a], reward[i, s, a], flags[i, s, a]


@nb.njit(cache=True)
def run_lanes(
    next_state,
    reward,
    flags,
    shaping_before,
    shaping_after,
    slips,
    slip_prob,
    actions,
    max_episode_steps,
    rng,
):
    """Step every lane through its own action sequence; episodes restart at state 0.

    ``slips`` (L,) slip level per lane; ``actions`` (L, T). Returns per step arrays (L, T): the next
    state, reward (with shaping), terminated and truncated flags. This is the loop the Gymnasium env
    is checked against.
    """
    n_lanes, n_steps = actions.shape
    states = np.empty((n_lanes, n_steps), np.int32)
    rewards = np.empty((n_lanes, n_steps), np.float64)
    terminated = np.zeros((n_lanes, n_steps), np.bool_)
    truncated = np.zeros((n_lanes, n_steps), np.bool_)
    for lane in range(n_lanes):
        s, t = 0, 0
        for k in range(n_steps):
            m = cells_to_move(rng, lane, slips[lane], slip_prob)
            s2, r, f = lake_step(next_state, reward, flags, s, actions[lane, k], m)
            states[lane, k] = s2
            rewards[lane, k] = r + shaping_after[s2] - shaping_before[s]
            t += 1
            if f & (FLAG_HOLE | FLAG_GOAL):
                terminated[lane, k] = True
            elif t >= max_episode_steps:
                truncated[lane, k] = True
            if terminated[lane, k] or truncated[lane, k]:
                s, t = 0, 0
            else:
                s = s2
    return states, rewards, terminated, truncated


@nb.njit(cache=True)
def random_walk(next_state, flags, slips, slip_prob, n_steps, max_episode_steps, rng):
    """Uniform random actions in every lane for ``n_steps``; returns episodes ended per lane.

    The throughput benchmark of the simulation core (lane-steps/s) times this loop.
    """
    n_lanes = slips.shape[0]
    ended = np.zeros(n_lanes, np.int64)
    for lane in range(n_lanes):
        s, t = 0, 0
        for _ in range(n_steps):
            m = cells_to_move(rng, lane, slips[lane], slip_prob)
            a = integer(rng, lane, 4)
            i = m - 1
            s2 = next_state[i, s, a]
            t += 1
            if flags[i, s, a] & (FLAG_HOLE | FLAG_GOAL) or t >= max_episode_steps:
                ended[lane] += 1
                s, t = 0, 0
            else:
                s = s2
    return ended
