"""Everything precomputed once per map: the lake's transition tables and the shield's look-ups."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ffrepro.envs.geometry import SafetyTables, safety_tables
from ffrepro.envs.lake import Rewards, TransitionTables, transition_tables
from ffrepro.envs.maps import holes_of


@dataclass(frozen=True)
class World:
    desc: list[str]
    holes: np.ndarray  # (H, W) bool
    lake: TransitionTables
    safety: SafetyTables

    @property
    def n_states(self) -> int:
        return self.holes.size

    @property
    def goal(self) -> tuple[int, int]:
        return self.holes.shape[0] - 1, self.holes.shape[1] - 1


def build_world(desc: list[str], rewards: Rewards | None = None) -> World:
    holes = holes_of(desc)
    goal = (holes.shape[0] - 1, holes.shape[1] - 1)
    lake = transition_tables(holes, goal, rewards or Rewards())
    return World(desc, holes, lake, safety_tables(holes))
