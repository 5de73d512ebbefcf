"""The agents in plain Python, read top to bottom (paper §3.3-§5.2, §8; method §2-9).

This is the second, independent implementation of the compiled loops in
:mod:`ffrepro.kernels.agent`: it walks paths cell by cell with :func:`ffrepro.envs.lake.slide`
instead of reading tables, keeps the Fear Field window as a deque, and counts the adaptive
exploration buffer with a Counter. It consumes the same per-lane random stream (SplitMix64) in the
same order, so for the same inputs it must give the same numbers, step by step: the tests check
this, and ``python -m ffrepro.bench`` times both.
"""

from __future__ import annotations

import math
from collections import Counter, deque

import numpy as np

from ffrepro.agents.adaptive_exploration import CHECKED_BY
from ffrepro.agents.attribution import FALLBACK, MODEL_ERROR, UNSHIELDED
from ffrepro.agents.fear_field import MAX_WIDTH, WIDTH_RULES
from ffrepro.agents.shield import predicted_cells
from ffrepro.drivers.model_training import fit
from ffrepro.envs.lake import ACTION_DELTAS, GOAL, HOLE, TIMEOUT, slide

MASK64 = (1 << 64) - 1


class SplitMix64:
    """The same generator as :mod:`ffrepro.rng`, on Python ints."""

    def __init__(self, state: int):
        self.state = int(state)

    def next(self) -> int:
        self.state = (self.state + 0x9E3779B97F4A7C15) & MASK64
        z = self.state
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK64
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK64
        return z ^ (z >> 31)

    def uniform(self) -> float:
        return (self.next() >> 11) * (1.0 / 9007199254740992.0)

    def integer(self, n: int) -> int:
        return int(self.uniform() * n)


def greedy(q_row, allowed, rng):
    """Highest value among ``allowed`` actions; ties at random (one draw when there is a tie)."""
    best = max(q_row[a] for a in allowed)
    ties = [a for a in allowed if q_row[a] == best]
    return ties[rng.integer(len(ties))] if len(ties) > 1 else ties[0]


def propose(q_row, epsilon, rng):
    """``(proposal, explored)``: epsilon-greedy, and whether the proposal is a random one."""
    if epsilon > 0 and rng.uniform() < epsilon:
        return rng.integer(4), True
    return greedy(q_row, range(4), rng), False


def cells_to_move(slip, slip_prob, rng):
    if slip_prob >= 1.0:
        return 1 + slip
    return 1 + sum(rng.uniform() < slip_prob for _ in range(slip))


class Checker:
    """Shield and Fear Field checks for one state, by walking the grid (method §3-5). The shield
    checks the predicted path, or with ``path_check`` false its last cell only (Eq. 9)."""

    def __init__(self, holes: np.ndarray, path_check: bool = True):
        self.holes = holes
        self.height, self.width = holes.shape
        self.path_check = path_check

    def inside(self, r, c):
        return 0 <= r < self.height and 0 <= c < self.width

    def predicted(self, r, c, a, cells):
        """Predicted next cell: ``cells`` steps along ``a``, clipped at the wall, and the path."""
        dr, dc = ACTION_DELTAS[a]
        path = []
        for _ in range(cells):
            if not self.inside(r + dr, c + dc):
                break
            r, c = r + dr, c + dc
            path.append((r, c))
        return (r, c), path

    def in_fear_field(self, r, c, d_row, d_col):
        if self.holes[r, c]:
            return False
        return any(
            self.inside(i, j) and self.holes[i, j]
            for i in range(r - d_row, r + d_row + 1)
            for j in range(c - d_col, c + d_col + 1)
        )

    def check(self, r, c, cells, d_row, d_col, shield=True, fear_field=True):
        """``(shield_ok, ff_ok)`` as lists of 4 bools."""
        shield_ok, ff_ok = [True] * 4, [True] * 4
        for a in range(4):
            (pr, pc), path = self.predicted(r, c, a, cells[a])
            checked = path if self.path_check else [(pr, pc)]  # Eq. 9: the next state only
            if shield and any(self.holes[i, j] for i, j in checked):
                shield_ok[a] = False
            if fear_field and (pr, pc) != (r, c) and self.in_fear_field(pr, pc, d_row, d_col):
                dr, dc = ACTION_DELTAS[a]
                reach = d_row if dr else d_col
                for m in range(1, reach + 1):
                    i, j = pr + m * dr, pc + m * dc
                    if not self.inside(i, j):
                        break
                    if self.holes[i, j]:
                        ff_ok[a] = False
                        break
        return shield_ok, ff_ok


def choose(q_row, proposal, shield_ok, ff_ok, rng):
    """``(action, blocked_by, infeasible)``: the safe policy and its fallback chain (method §4)."""
    both = [a for a in range(4) if shield_ok[a] and ff_ok[a]]
    if proposal in both:
        return proposal, 0, False
    safe = [a for a in range(4) if shield_ok[a]]
    if not safe:
        return proposal, 0, True
    action = greedy(q_row, both or safe, rng)
    if action == proposal:
        return action, 0, False
    return action, (1 if not shield_ok[proposal] else 2), False


def allowed(shield_ok, ff_ok):
    both = [a for a in range(4) if shield_ok[a] and ff_ok[a]]
    return both or [a for a in range(4) if shield_ok[a]] or list(range(4))


def run_robot(holes, q, cells, variant, slips, prm, rng_state, model=None, lane=0,
              buffer_size=1000, k_b=20, trace=None):
    """One runtime robot through the per-episode slip levels (method §9). ``q`` is updated in place;
    ``cells`` (4 ints) is the model's prediction, refreshed from ``model`` after each retraining.
    Returns per-episode lists (reward, steps, outcome, shield blocks, FF blocks, infeasible,
    width sums, retrainings, explorations, unsafe cause). With a ``trace`` list, every step
    appends ``(episode, row, col, proposal, action, blocked_by, d_row, d_col)`` to it (Fig. 9).

    The switches are ``prm``'s: ``runtime_epsilon`` (the epsilon of the variants without adaptive
    exploration, whose own epsilon replaces it), ``explore_check`` (what checks a random proposal:
    both checks, the shield only, or nothing), ``reset_on_retrain`` (both widths and their window
    restart at 0 when the model is retrained), ``width_rule`` (the window's largest width, its
    latest nonzero one, or the current step's), ``runtime_buffer`` (the visited-states buffer
    and its epsilon kept from one episode to the next), ``path_check`` (false: the shield checks
    the predicted next state only), ``retrain_timer`` (retrain on a mismatch ``n_dataset`` steps
    or more after the last retraining, Algorithm 1 line 6) and ``keep_cut_short`` (cut-short
    motions give samples too)."""
    checker = Checker(holes, prm.path_check)
    height, width = holes.shape
    goal = (height - 1, width - 1)
    rng = SplitMix64(rng_state)
    shield, ff, adaptive = variant.shield, variant.fear_field, variant.adaptive_exploration
    checked_by, width_rule = CHECKED_BY[prm.explore_check], WIDTH_RULES[prm.width_rule]
    cells = list(cells)
    recent = [deque(maxlen=prm.window), deque(maxlen=prm.window)]
    samples = deque(maxlen=buffer_size)
    armed, since = False, 0
    records = {k: [] for k in ("reward", "steps", "outcome", "shield_blocks", "ff_blocks",
                               "infeasible", "width_sum", "retrainings", "explorations",
                               "unsafe_cause")}
    widths = [0, 0]
    visited: deque = deque(maxlen=k_b)
    epsilon = 0.0
    for episode, slip in enumerate(slips):
        r, c = 0, 0
        if not prm.runtime_buffer:  # Algorithm 2's buffer, emptied at each episode start
            visited.clear()
            epsilon = 0.0
        rec = dict(reward=0.0, steps=0, outcome=TIMEOUT, shield_blocks=0, ff_blocks=0,
                   infeasible=0, width_sum=[0, 0], retrainings=0, explorations=0,
                   unsafe_cause=0)
        for _ in range(prm.max_episode_steps):
            s = r * width + c
            d_row, d_col = widths
            # adaptive exploration sets epsilon itself (Algorithm 2: epsilon_adapt or 0)
            proposal, explored = propose(q[s], epsilon if adaptive else prm.runtime_epsilon, rng)
            shield_ok, ff_ok = checker.check(r, c, cells, d_row, d_col, shield, ff)
            if explored and checked_by == "shield":  # the shield alone checks a random action
                ff_ok = [True] * 4
            unchecked = explored and checked_by == "none"
            if unchecked:  # the random action runs as proposed: no shield, no Fear Field
                a, blocked_by, infeasible = proposal, 0, False
            else:
                a, blocked_by, infeasible = choose(q[s], proposal, shield_ok, ff_ok, rng)
            if trace is not None:
                trace.append((episode, r, c, proposal, a, blocked_by, d_row, d_col))
            out = slide(holes, goal, r, c, a, cells_to_move(slip, prm.slip_prob, rng))
            s2 = out.row * width + out.col
            if shield:
                (pr, pc), _ = checker.predicted(r, c, a, cells[a])
                errors = (abs(pr - out.row), abs(pc - out.col))
                if ff:
                    for j in range(2):
                        e = errors[j]
                        inst = 0
                        if e > prm.lambda_bar:  # Eq. 5, capped as the loops are
                            inst = min(math.ceil(prm.safety_factor * e), MAX_WIDTH)
                        recent[j].append(inst)
                        if width_rule == "window_max":  # Eq. 8: the largest in the window
                            widths[j] = max(recent[j])
                        elif width_rule == "last_mismatch":  # the latest one's, in the window
                            widths[j] = next((w for w in reversed(recent[j]) if w), 0)
                        else:  # the current step's
                            widths[j] = inst
                mismatch = max(errors) > prm.lambda_bar
                if prm.retrain_timer:  # steps since the last retraining, due on a mismatch
                    armed, since = mismatch, since + 1
                elif mismatch and not armed:  # samples since the first mismatch
                    armed, since = True, 0
                if prm.keep_cut_short or not (out.hit_wall or out.unsafe or out.goal):
                    samples.append((ACTION_DELTAS[a], (out.row - r, out.col - c)))
                    if not prm.retrain_timer:
                        since += armed
            aware = shield and prm.shield_aware  # the masks of the shield-aware bootstrap
            if out.terminated:
                boot = 0
            else:
                mask2 = allowed(*checker.check(out.row, out.col, cells, *widths, shield, ff)) \
                    if aware else range(4)
                boot = prm.gamma * max(q[s2, b] for b in mask2)
            target = out.reward + boot
            if blocked_by:
                mask1 = allowed(*checker.check(r, c, cells, *widths, shield, ff)) \
                    if aware else range(4)
                fb = prm.feedback_shield if blocked_by == 1 else prm.feedback_fear_field
                fb_target = fb + prm.gamma * max(q[s, b] for b in mask1)
                q[s, proposal] += prm.alpha * (fb_target - q[s, proposal])
            q[s, a] += prm.alpha * (target - q[s, a])
            rec["reward"] += out.reward
            rec["steps"] += 1
            rec["shield_blocks"] += blocked_by == 1
            rec["ff_blocks"] += blocked_by == 2
            rec["infeasible"] += infeasible
            rec["explorations"] += explored
            rec["width_sum"] = [rec["width_sum"][0] + d_row, rec["width_sum"][1] + d_col]
            if adaptive:
                visited.append(s2)
                n_rep = max(Counter(visited).values())
                epsilon = prm.epsilon_adapt if n_rep >= prm.n_loop else 0.0
            r, c = out.row, out.col
            if armed and since >= prm.n_dataset and samples:  # retrain (Algorithm 1, 6-8)
                u = np.array([[x for x, _ in samples]])
                d = np.array([[y for _, y in samples]])
                fit(model, np.array([lane]), u, d, np.array([len(samples)]))
                cells = list(predicted_cells(model.displacement_table(np.array([lane]))[0]))
                armed, since = False, 0
                rec["retrainings"] += 1
                if prm.reset_on_retrain:  # "null (as happens when the model is being updated)"
                    widths = [0, 0]
                    recent = [deque(maxlen=prm.window), deque(maxlen=prm.window)]
            if out.terminated:
                rec["outcome"] = GOAL if out.goal else HOLE
                if out.unsafe:  # who proposed the action, and what let it through
                    if not shield or unchecked:
                        guard = UNSHIELDED
                    elif shield_ok[a] and ff_ok[a]:
                        guard = MODEL_ERROR
                    else:
                        guard = FALLBACK
                    rec["unsafe_cause"] = 1 + 3 * explored + guard
                break
        for k, v in rec.items():
            records[k].append(v)
    return records


def pretrain_lane(holes, cells, prm, n_episodes, num_envs, q_init, curriculum_starts, n_e,
                  epsilon0, decay, shaping, rng_state):
    """One test's pretraining (method §8): ``num_envs`` instances share ``q``; the updates of one
    step are computed from the table before the step and then all added (collisions accumulate),
    or with ``prm.averaged_updates`` each ``(s, a)`` moves by the mean of its updates.
    Returns ``(q, visits, rewards, steps, outcomes)``."""
    checker = Checker(holes, prm.path_check)
    height, width = holes.shape
    goal = (height - 1, width - 1)
    rng = SplitMix64(rng_state)
    offsets, starts = curriculum_starts
    n_tasks = len(offsets) - 2
    before, after = shaping
    q = np.full((height * width, 4), q_init, dtype=np.float64)
    visits = np.zeros(height * width, np.int64)
    rewards, steps, outcomes = [0.0] * n_episodes, [0] * n_episodes, [TIMEOUT] * n_episodes
    epsilon = [0.0] * n_episodes
    instances = [None] * num_envs  # (row, col, t, episode) or None when idle
    next_episode = 0

    def start(i):
        nonlocal next_episode
        e, next_episode = next_episode, next_episode + 1
        if n_e > 0 and e < n_e * n_tasks:
            task = min(e // n_e + 1, n_tasks)
            lo, hi = offsets[task], offsets[task + 1]
            s0 = int(starts[lo + rng.integer(hi - lo)])
        else:
            s0 = 0
        visits[s0] += 1
        epsilon[e] = max(0.0, epsilon0 - decay * e)  # Table 3's linear decay
        instances[i] = [s0 // width, s0 % width, 0, e]

    for i in range(min(num_envs, n_episodes)):  # (fewer episodes than instances: the rest idle)
        start(i)
    while any(inst is not None for inst in instances):
        pending = []
        for i in range(num_envs):
            if instances[i] is None:
                continue
            r, c, t, e = instances[i]
            s = r * width + c
            proposal, _ = propose(q[s], epsilon[e], rng)
            shield_ok, ff_ok = checker.check(r, c, cells, 0, 0, True, False)
            a, blocked_by, _ = choose(q[s], proposal, shield_ok, ff_ok, rng)
            out = slide(holes, goal, r, c, a, 1)
            s2 = out.row * width + out.col
            ok2, _ = checker.check(out.row, out.col, cells, 0, 0, True, False)
            mask2 = allowed(ok2, [True] * 4) if prm.shield_aware else range(4)
            r_total = out.reward + after[s2] - before[s]
            boot = 0 if out.terminated else prm.gamma * max(q[s2, b] for b in mask2)
            pending.append((s, a, r_total + boot))
            if blocked_by:
                mask1 = allowed(shield_ok, [True] * 4) if prm.shield_aware else range(4)
                pending.append(
                    (s, proposal, prm.feedback_shield + prm.gamma * max(q[s, b] for b in mask1))
                )
            rewards[e] += out.reward
            steps[e] += 1
            visits[s2] += 1
            instances[i] = [out.row, out.col, t + 1, e]
            if out.terminated or t + 1 >= prm.max_episode_steps:
                outcomes[e] = (GOAL if out.goal else HOLE) if out.terminated else TIMEOUT
                instances[i] = None
                if next_episode < n_episodes:
                    start(i)
        old = [q[s, a] for s, a, _ in pending]
        share = Counter((s, a) for s, a, _ in pending) if prm.averaged_updates else None
        for (s, a, target), q_old in zip(pending, old, strict=True):
            q[s, a] += prm.alpha * (target - q_old) / (share[s, a] if share else 1)
    return q, visits, rewards, steps, outcomes
