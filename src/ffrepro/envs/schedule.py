"""Time variance: a schedule of slip periods (paper §7, Fig. 7; SPEC §1).

A schedule is a list of periods ``(slip level, episodes)``; the paper's default alternates the
non-slippery level with the three slippery ones: ``0, 1, 0, 2, 0, 3, 0``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ffrepro.envs.lake import MAX_SLIP

SLIP_NAMES = ("non-slippery", "slightly slippery", "slippery", "severely slippery")


class Schedule:
    """Validated periods; ``slips()`` gives the slip level of every episode."""

    def __init__(self, periods: Sequence[Sequence[int]]):
        periods = [tuple(p) for p in periods]
        if not periods:
            raise ValueError("schedule.periods is empty: give a list of [slip, episodes] pairs")
        for i, p in enumerate(periods):
            if len(p) != 2:
                raise ValueError(f"schedule.periods[{i}] = {list(p)}: expected [slip, episodes]")
            slip, episodes = p
            if isinstance(slip, bool) or int(slip) != slip or not 0 <= slip <= MAX_SLIP:
                raise ValueError(
                    f"schedule.periods[{i}]: slip {slip!r} is not allowed (0..{MAX_SLIP})"
                )
            if isinstance(episodes, bool) or int(episodes) != episodes or episodes < 1:
                raise ValueError(f"schedule.periods[{i}]: episodes {episodes!r} must be >= 1")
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
