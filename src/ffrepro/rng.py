"""Per-lane random numbers for the rules and the compiled loops: SplitMix64 (Steele et al., 2014).

Each lane owns one ``uint64`` state, so a lane's results do not depend on how many lanes run, in
which order, or on how many threads. :func:`seed_lanes` derives the states from NumPy's
``SeedSequence``. A primitive below every other part: it imports none of them.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from ffrepro import use_versioned_numba_cache

use_versioned_numba_cache()  # before any compiled function is defined

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
_TO_UNIT = 1.0 / 9007199254740992.0  # 2**-53


def seed_lanes(seed: int | np.random.SeedSequence, n_lanes: int) -> np.ndarray:
    """Independent ``uint64`` states for ``n_lanes`` lanes from one seed."""
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    return ss.generate_state(n_lanes, np.uint64)


def child(seed: np.random.SeedSequence, key: int) -> np.random.SeedSequence:
    """The ``key``-th child of ``seed``, the same however often or in which order it is asked for
    (unlike ``SeedSequence.spawn``, which counts its calls)."""
    return np.random.SeedSequence(seed.entropy, spawn_key=(*seed.spawn_key, key))


def lane_seed(seed: np.random.SeedSequence, stream: int) -> np.uint64:
    """One lane's state for the random stream ``stream`` of ``seed`` (see :func:`child`)."""
    return seed_lanes(child(seed, stream), 1)[0]


@nb.njit(cache=True, inline="always")
def next_u64(state, lane):
    z = state[lane] + _GOLDEN
    state[lane] = z
    z = (z ^ (z >> _S30)) * _MIX1
    z = (z ^ (z >> _S27)) * _MIX2
    return z ^ (z >> _S31)


@nb.njit(cache=True, inline="always")
def uniform(state, lane):
    """A float in [0, 1)."""
    return (next_u64(state, lane) >> _S11) * _TO_UNIT


@nb.njit(cache=True, inline="always")
def integer(state, lane, n):
    """An int in [0, n)."""
    return int(uniform(state, lane) * n)
