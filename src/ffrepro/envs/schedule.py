"""Time variance: a schedule of slip periods (paper §7, Fig. 7; method §1).

A schedule is a list of periods ``(slip level, episodes)``; the paper's default alternates the
non-slippery level with the three slippery ones: ``0, 1, 0, 2, 0, 3, 0``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ffrepro.envs.lake import MAX_SLIP

FIG9_SLIPS = (0, 1, 0, 2, 0, 3)  # the periods of Fig. 9's trace run (docs/deviations.md)
MOST_EPISODES = 10**7  # a period's episodes (issue 24: a bound, far above any use)
SLIP_NAMES = ("non-slippery", "slightly slippery", "slippery", "severely slippery")


def _whole(value) -> bool:
    """An integer, or a float equal to one (not a bool, a string or a non-finite number)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return False
    return isinstance(value, int) or value.is_integer()


class Schedule:
    """Validated periods; ``slips()`` gives the slip level of every episode."""

    def __init__(self, periods: Sequence[Sequence[int]]):
        if isinstance(periods, str) or not isinstance(periods, Sequence):
            raise ValueError(
                f"schedule.periods={periods!r}: expected a list of [slip, episodes] pairs"
            )
        if not periods:
            raise ValueError("schedule.periods is empty: give a list of [slip, episodes] pairs")
        for i, p in enumerate(periods):
            if isinstance(p, str) or not isinstance(p, Sequence) or len(p) != 2:
                shown = list(p) if isinstance(p, Sequence) and not isinstance(p, str) else p
                raise ValueError(f"schedule.periods[{i}] = {shown!r}: expected [slip, episodes]")
            slip, episodes = p
            if not _whole(slip) or not 0 <= slip <= MAX_SLIP:
                raise ValueError(
                    f"schedule.periods[{i}]: slip {slip!r} is not allowed (0..{MAX_SLIP})"
                )
            if not _whole(episodes) or episodes < 1:
                raise ValueError(f"schedule.periods[{i}]: episodes {episodes!r} must be >= 1")
            if episodes > MOST_EPISODES:
                raise ValueError(
                    f"schedule.periods[{i}]: episodes {episodes!r} must be at most {MOST_EPISODES}"
                )
        periods = [tuple(p) for p in periods]
        self.periods: list[tuple[int, int]] = [(int(s), int(e)) for s, e in periods]

    @property
    def episodes(self) -> int:
        return sum(e for _, e in self.periods)

    def slips(self) -> np.ndarray:
        """Slip level of each episode, int8 array of length :attr:`episodes`."""
        return np.concatenate([np.full(e, s, np.int8) for s, e in self.periods])

    def period_of_episode(self) -> np.ndarray:
        """Period index of each episode."""
        return np.concatenate([np.full(e, i, np.int32) for i, (_, e) in enumerate(self.periods)])

    def __repr__(self) -> str:
        return f"Schedule({[list(p) for p in self.periods]})"
