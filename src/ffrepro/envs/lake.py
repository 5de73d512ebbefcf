"""Time-variant Frozen Lake dynamics: one transition function, two faces (§7, Fig. 7; method §1).

The grid has ``H x W`` cells; a state is the cell ``(row, col)``, observed as ``row * W + col``.
Actions follow Gymnasium's order: ``0 LEFT, 1 DOWN, 2 RIGHT, 3 UP``.

At slip level ``k`` one action moves the robot ``1 + k`` cells, one cell at a time:

=================  ====================================================================
sub-move           effect
=================  ====================================================================
off the grid       motion stops on the last cell ("hit a wall", -1, once per step)
onto a hole        episode ends in that hole (unsafe, -100)
onto the goal      episode ends at the goal (+100)
onto frozen        motion goes on; every cell passed counts, so holes cannot be jumped
=================  ====================================================================

Every step costs -0.01; the rewards of one step are summed (Table 3).

:func:`slide` is the readable rule. :func:`transition_tables` tabulates the same rule for every
``(cells to move, state, action)``, every state at once (vectorised, :func:`motion`), so the
compiled per-lane loops (:mod:`ffrepro.kernels`) only look values up; the Gymnasium env
(:mod:`ffrepro.envs.gym_env`) calls :func:`slide` directly. Tests check that the tables are
:func:`slide` everywhere and that both faces agree.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import NamedTuple

import numpy as np

LEFT, DOWN, RIGHT, UP = 0, 1, 2, 3
#: ``(d_row, d_col)`` of one sub-move for each action.
ACTION_DELTAS = np.array([(0, -1), (1, 0), (0, 1), (-1, 0)], dtype=np.int64)
ACTION_NAMES = ("LEFT", "DOWN", "RIGHT", "UP")
MAX_SLIP = 3


class Rewards(NamedTuple):
    """The environment's rewards of Table 3 (shield feedback rewards belong to the agent)."""

    step: float = -0.01
    wall: float = -1.0
    hole: float = -100.0
    goal: float = 100.0


PAPER_REWARDS = Rewards()

# Bits of the ``flags`` table.
FLAG_WALL, FLAG_HOLE, FLAG_GOAL = 1, 2, 4

#: How an episode ends, the codes of every ``outcome`` array: out of steps, at the goal, in a hole.
TIMEOUT, GOAL, HOLE = 0, 1, 2
OUTCOME_NAMES = ("timeout", "goal", "hole")  # indexed by the code


def outcome_name(code: int) -> str:
    """``"timeout"``, ``"goal"`` or ``"hole"``: the name of an outcome code."""
    if not 0 <= int(code) < len(OUTCOME_NAMES):
        raise ValueError(f"outcome code must be TIMEOUT, GOAL or HOLE (0, 1, 2), got {code!r}")
    return OUTCOME_NAMES[int(code)]


class Slide(NamedTuple):
    """Outcome of one action: where it ended and what happened on the way."""

    row: int
    col: int
    reward: float
    hit_wall: bool
    unsafe: bool
    goal: bool
    cells_moved: int

    @property
    def terminated(self) -> bool:
        return self.unsafe or self.goal


def slide(
    holes: np.ndarray,
    goal: tuple[int, int],
    row: int,
    col: int,
    action: int,
    cells: int,
    rewards: Rewards = PAPER_REWARDS,
) -> Slide:
    """Move up to ``cells`` cells from ``(row, col)`` along ``action``, one sub-move at a time."""
    height, width = holes.shape
    d_row, d_col = ACTION_DELTAS[action]
    reward = rewards.step
    hit_wall = unsafe = reached = False
    moved = 0
    for _ in range(cells):
        r, c = row + d_row, col + d_col
        if not (0 <= r < height and 0 <= c < width):
            hit_wall = True
            reward += rewards.wall
            break
        row, col, moved = int(r), int(c), moved + 1
        if holes[row, col]:
            unsafe = True
            reward += rewards.hole
            break
        if (row, col) == goal:
            reached = True
            reward += rewards.goal
            break
    return Slide(row, col, reward, hit_wall, unsafe, reached, moved)


@dataclass(frozen=True)
class TransitionTables:
    """:func:`slide` tabulated for ``cells = 1..4`` (index ``cells - 1``), every state and action.

    Arrays have shape ``(4, H * W, 4)``. Rows of hole and goal states are filled too (they are
    never stepped from: episodes end there).
    """

    next_state: np.ndarray  # int32
    reward: np.ndarray  # float64
    flags: np.ndarray  # uint8, FLAG_* bits
    cells_moved: np.ndarray  # int8
    height: int
    width: int


def transition_tables(
    holes: np.ndarray, goal: tuple[int, int], rewards: Rewards = PAPER_REWARDS
) -> TransitionTables:
    """Tabulate :func:`slide` for every number of cells (1..4), state and action.

    Every state moves at once, one sub-move at a time (vectorised, so a 2000 x 2000 map takes
    seconds). Where the robot goes is cached per map and goal (checking a map and building its
    world both need it): the arrays are shared, so callers only read them.
    """
    next_state, flags, moved = motion(holes, goal)
    rewards = Rewards(*rewards)
    # slide() adds at most one of wall, hole and goal to the step reward: the same sums here
    reward = np.full(flags.shape, float(rewards.step))
    for flag, value in ((FLAG_WALL, rewards.wall), (FLAG_HOLE, rewards.hole),
                        (FLAG_GOAL, rewards.goal)):  # fmt: skip
        reward[flags == flag] = rewards.step + value
    return TransitionTables(next_state, reward, flags, moved, *np.shape(holes))


def motion(holes: np.ndarray, goal: tuple[int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The reward-free part of :func:`transition_tables`: ``(next_state, flags, cells_moved)``,
    cached per map and goal."""
    holes = np.ascontiguousarray(holes, dtype=bool)
    return _motion(holes.tobytes(), holes.shape, tuple(goal))


@lru_cache(maxsize=4)
def _motion(
    holes_bytes: bytes, shape: tuple[int, int], goal: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``next_state``, ``flags`` and ``cells_moved`` of every ``(cells - 1, state, action)``."""
    holes = np.frombuffer(holes_bytes, dtype=bool)
    height, width = shape
    n = height * width
    table_shape = (MAX_SLIP + 1, n, 4)
    next_state = np.empty(table_shape, np.int32)
    flags = np.empty(table_shape, np.uint8)
    moved = np.empty(table_shape, np.int8)
    row, col = np.divmod(np.arange(n, dtype=np.int32), width)
    goal_state = goal[0] * width + goal[1]
    for a, (d_row, d_col) in enumerate(ACTION_DELTAS):
        # sub-moves left before the wall, and one sub-move as a change of state index
        room = (col, height - 1 - row, width - 1 - col, row)[a]
        step = np.int32(d_row * width + d_col)
        state = np.arange(n, dtype=np.int32)
        going = np.ones(n, dtype=bool)  # still sliding
        flag = np.zeros(n, np.uint8)
        cells = np.zeros(n, np.int8)
        for m in range(MAX_SLIP + 1):  # sub-move m + 1: the table of cells = m + 1
            wall = going & (room <= m)
            flag[wall] = FLAG_WALL
            going &= ~wall
            state += going * step
            cells += going
            hole = going & holes[state]
            flag[hole] = FLAG_HOLE
            going &= ~hole
            at_goal = going & (state == goal_state)
            flag[at_goal] = FLAG_GOAL
            going &= ~at_goal
            next_state[m, :, a] = state
            flags[m, :, a] = flag
            moved[m, :, a] = cells
    return next_state, flags, moved


def goal_distance(shape: tuple[int, int], goal: tuple[int, int]) -> np.ndarray:
    """Manhattan distance of every state (flattened) to the goal."""
    rows, cols = np.indices(shape)
    return (np.abs(rows - goal[0]) + np.abs(cols - goal[1])).ravel()


DENSE_REWARDS = ("none", "potential", "eq15")


def dense_reward_table(
    kind: str, holes: np.ndarray, goal: tuple[int, int], gamma: float = 0.999, scale: float = 0.01
) -> tuple[np.ndarray, np.ndarray]:
    """Dense reward of §8.1 as two per-state arrays ``(before, after)`` (method §1).

    The shaping added to a step ``s -> s'`` is ``after[s'] - before[s]``:

    - ``potential``: ``gamma * phi(s') - phi(s)``, ``phi(s) = -scale * d_manh(s, goal)`` and
      ``phi = 0`` at terminal states (holes, goal); keeps the optimal policy (Ng et al., 1999);
    - ``eq15``: the paper's literal Eq. 15, ``1 / d_manh(s', goal)`` (0 at the goal);
    - ``none``: zero.
    """
    d = goal_distance(holes.shape, goal).astype(np.float64)
    terminal = holes.ravel().copy()
    terminal[goal[0] * holes.shape[1] + goal[1]] = True
    if kind == "none":
        zero = np.zeros_like(d)
        return zero, zero
    if kind == "potential":
        phi = np.where(terminal, 0.0, -scale * d)
        # ``before`` is only read at non-terminal states (steps start there), so phi serves both.
        return phi, gamma * phi
    if kind == "eq15":
        return np.zeros_like(d), np.divide(1.0, d, out=np.zeros_like(d), where=d > 0)
    raise ValueError(f"dense_reward must be one of {DENSE_REWARDS} (or a bool), got {kind!r}")
