"""Compiled per-lane loops of the agents: pretraining (§8.1) and runtime adaptation (§8.2).

A *lane* is one Q-table with its robots: in pretraining one test with ``num_envs`` instances, in
runtime one ``(test, variant)`` robot. Lanes never interact and each has its own RNG, so results do
not depend on how lanes are grouped. Every agent rule called here lives in :mod:`ffrepro.agents`
(those written in line, the model check and the retraining trigger among them, are listed in
:mod:`ffrepro.kernels`); the lake's step and slip draw are in :mod:`ffrepro.kernels.lake`.

The runtime loop pauses a lane when its model is due for retraining (method §3) and returns;
:mod:`ffrepro.drivers.runtime` trains all paused lanes together (and, with
``fear_field.reset_on_retrain``, zeroes their Fear Field widths) and calls the loop again. An
episode that ends in a hole records, at that step only, where the unsafe state came from
(:mod:`ffrepro.agents.attribution`).
"""

from __future__ import annotations

from typing import NamedTuple

import numba as nb
import numpy as np

from ffrepro.agents import adaptive_exploration as ae
from ffrepro.agents.attribution import unsafe_cause
from ffrepro.agents.curriculum import task_of_episode
from ffrepro.agents.fear_field import WIDTH_RULES, update_widths
from ffrepro.agents.qlearning import (
    greedy,
    linear_epsilon,
    max_over,
    propose,
    propose_explored,
    td_target,
)
from ffrepro.agents.shield import (
    ALL_ACTIONS,
    SHIELD_CHECKS,
    action_masks,
    allowed_mask,
    choose,
    shield_masks,
)
from ffrepro.envs.lake import ACTION_DELTAS, FLAG_GOAL, FLAG_HOLE, GOAL, HOLE, TIMEOUT
from ffrepro.kernels.borrow import borrow
from ffrepro.kernels.lake import cells_to_move
from ffrepro.rng import integer

#: The readings of ``model.retrain_rule`` and ``qlearning.shared_updates``, the method's first.
RETRAIN_RULES = ("since_mismatch", "timer")
SHARED_UPDATES = ("summed", "averaged")


class Params(NamedTuple):
    """Scalars of Table 3 and the switches the loops need (see conf/config.yaml for their
    meaning). Those with a default default to the method's readings (docs/deviations.md); a
    switch with named levels is held as the index of its level."""

    alpha: float
    gamma: float
    feedback_shield: float
    feedback_fear_field: float
    window: int  # the Fear Field's window of Eq. 8, in steps (fear_field.n_steps)
    lambda_bar: float
    safety_factor: float
    n_loop: int
    epsilon_adapt: float
    n_dataset: int
    slip_prob: float
    shield_aware: bool
    max_episode_steps: int
    runtime_epsilon: float = 0.0  # epsilon of the non-adaptive variants at runtime (method §9)
    explore_check: int = ae.CHECK_BOTH  # what checks a random proposal (ae.CHECKED_BY, method §6)
    reset_on_retrain: bool = False  # both widths drop to 0 at a retraining (drivers.runtime)
    width_rule: int = 0  # the Fear Field's effective width (fear_field.WIDTH_RULES, method §5)
    runtime_buffer: bool = False  # adaptive exploration's FIFO kept across episodes (method §6)
    path_check: bool = True  # shield.check=path; False: next_state, the predicted cell only
    retrain_timer: bool = False  # model.retrain_rule=timer: n_dataset steps, not samples
    keep_cut_short: bool = False  # model.keep_cut_short: a cut-short motion gives a sample too
    averaged_updates: bool = False  # qlearning.shared_updates=averaged (pretraining)

    @classmethod
    def from_config(cls, cfg) -> Params:
        """From the composed Hydra config (conf/config.yaml)."""
        return cls(
            alpha=float(cfg.qlearning.alpha),
            gamma=float(cfg.qlearning.gamma),
            feedback_shield=float(cfg.shield.feedback_shield),
            feedback_fear_field=float(cfg.shield.feedback_fear_field),
            window=int(cfg.fear_field.n_steps),
            lambda_bar=float(cfg.fear_field.lambda_bar),
            safety_factor=float(cfg.fear_field.safety_factor),
            n_loop=int(cfg.exploration.n_loop),
            epsilon_adapt=float(cfg.exploration.epsilon_adapt),
            n_dataset=int(cfg.model.n_dataset),
            slip_prob=float(cfg.env.slip_prob),
            shield_aware=bool(cfg.qlearning.shield_aware_bootstrap),
            max_episode_steps=int(cfg.env.max_episode_steps),
            runtime_epsilon=float(cfg.curriculum.runtime_epsilon),
            explore_check=ae.CHECKED_BY.index(cfg.exploration.checked_by),
            reset_on_retrain=bool(cfg.fear_field.reset_on_retrain),
            width_rule=WIDTH_RULES.index(cfg.fear_field.width_rule),
            runtime_buffer=cfg.exploration.buffer == "runtime",
            path_check=cfg.shield.check == SHIELD_CHECKS[0],
            retrain_timer=cfg.model.retrain_rule == RETRAIN_RULES[1],
            keep_cut_short=bool(cfg.model.keep_cut_short),
            averaged_updates=cfg.qlearning.shared_updates == SHARED_UPDATES[1],
        )


class Runtime(NamedTuple):
    """State of the runtime robots, one row per lane; it survives pauses and episode ends."""

    q: np.ndarray  # (L, S, 4) float64
    cells: np.ndarray  # (L, 4) int64, predicted cells per action from the lane's model
    shield_mask: np.ndarray  # (L, S) uint8, shield-ok actions for the lane's model
    ff_mask: np.ndarray  # (L, S) uint8, Fear-Field-ok actions, valid where ff_stamp == ff_version
    ff_stamp: np.ndarray  # (L, S) int64, the ff_version each ff_mask entry was computed for
    ff_version: np.ndarray  # (L,) int64, bumped whenever the model or the widths change
    use_shield: np.ndarray  # (L,) bool
    use_ff: np.ndarray  # (L,) bool
    use_adaptive: np.ndarray  # (L,) bool
    pos: np.ndarray  # (L,) int64 current state
    t_episode: np.ndarray  # (L,) int64 steps into the current episode
    episode: np.ndarray  # (L,) int64 current episode
    t_robot: np.ndarray  # (L,) int64 steps since runtime start (the Fear Field's clock)
    epsilon: np.ndarray  # (L,) float64 adaptive exploration's current epsilon (0 or epsilon_adapt)
    widths_seen: np.ndarray  # (L, 2, MAX_WIDTH + 1) int64, see fear_field.record_width
    widths: np.ndarray  # (L, 2) int64 current effective widths (row, col)
    sample_u: np.ndarray  # (L, B, 2) int8 FIFO of model inputs
    sample_d: np.ndarray  # (L, B, 2) int16 FIFO of observed displacements
    sample_fill: np.ndarray  # (L,) int64
    sample_head: np.ndarray  # (L,) int64
    armed: np.ndarray  # (L,) bool: a mismatch since the last retraining (timer: at this step)
    since_mismatch: np.ndarray  # (L,) int64 samples since it (timer: steps since the retraining)
    due: np.ndarray  # (L,) bool: paused for retraining
    visit_buffer: np.ndarray  # (L, k_b) int64 adaptive exploration's FIFO
    visit_fill: np.ndarray  # (L,) int64
    visit_head: np.ndarray  # (L,) int64
    visit_counts: np.ndarray  # (L, S) int32
    visit_looping: np.ndarray  # (L,) int64 states seen >= n_loop times in the buffer (ae.push)
    rng: np.ndarray  # (L,) uint64
    trace: np.ndarray  # (L, cap, 7) int64: with cap > 0, every step's TRACE_FIELDS (Fig. 9)
    trace_fill: np.ndarray  # (L,) int64 steps recorded in trace


#: A recorded step (``Runtime.trace``): the state, what was proposed, what ran, which check blocked
#: the proposal (0 none, 1 shield, 2 Fear Field) and the widths the checks used.
TRACE_FIELDS = ("episode", "state", "proposal", "action", "blocked_by", "d_row", "d_col")


class Episodes(NamedTuple):
    """Per-episode records ``(L, n_episodes)`` (method §10)."""

    reward: np.ndarray  # float64, environment reward only (no shield feedback)
    steps: np.ndarray  # int64
    outcome: np.ndarray  # int8: TIMEOUT, GOAL, HOLE
    shield_blocks: np.ndarray  # int64
    ff_blocks: np.ndarray  # int64
    infeasible: np.ndarray  # int64
    width_sum: np.ndarray  # (L, n_episodes, 2) int64, sum over steps of the effective widths
    retrainings: np.ndarray  # int64
    explorations: np.ndarray  # int64, random proposals
    unsafe_cause: np.ndarray  # int8, the hole's cause (ffrepro.agents.attribution), else 0

    @classmethod
    def zeros(cls, n_lanes: int, n_episodes: int) -> Episodes:
        """Empty records of ``n_lanes`` lanes for ``n_episodes`` episodes."""
        shape = (n_lanes, n_episodes)
        return cls(
            reward=np.zeros(shape),
            steps=np.zeros(shape, np.int64),
            outcome=np.zeros(shape, np.int8),
            shield_blocks=np.zeros(shape, np.int64),
            ff_blocks=np.zeros(shape, np.int64),
            infeasible=np.zeros(shape, np.int64),
            width_sum=np.zeros((*shape, 2), np.int64),
            retrainings=np.zeros(shape, np.int64),
            explorations=np.zeros(shape, np.int64),
            unsafe_cause=np.zeros(shape, np.int8),
        )


@nb.njit(cache=True)
def refresh_masks(tabs, rt, lane, path_check):
    """After a (re)training: tabulate the shield's checks (``Params.path_check``), invalidate the
    Fear Field's."""
    shield_masks(tabs, rt.cells[lane], rt.shield_mask[lane], path_check)
    rt.ff_version[lane] += 1


@nb.njit(cache=True)
def _ff_compute(tabs, cells, widths, ff_mask, ff_stamp, version, s):
    """Tabulate the Fear-Field-ok bits at ``s`` for the current model and widths ``version``."""
    ff_mask[s] = action_masks(tabs, s, cells, False, True, widths[0], widths[1])[1]
    ff_stamp[s] = version
    return ff_mask[s]


#: The switches that the runtime loop reads (docs/deviations.md). At their defaults (the method's
#: readings, no runtime epsilon) :func:`runtime_steps` runs a loop compiled with them as constants.
LOOP_SWITCHES = ("runtime_epsilon", "explore_check", "width_rule", "runtime_buffer",
                 "retrain_timer", "keep_cut_short")  # fmt: skip


def _named(function, switched: bool):
    """``function`` named for its readings: Numba files its cache by a function's name and line,
    and two loops filed together share one index, which two processes compiling them at once
    (the warm-up's parts) could each rewrite, leaving one loop's key on the other's code."""
    function.__qualname__ += "_switched" if switched else "_defaults"
    return function


def _compile_runtime_lane(switched: bool):
    """The loop of one runtime lane, for any readings of :data:`LOOP_SWITCHES` (``switched``) or
    for their defaults only. Numba takes ``switched`` as a constant and drops the branch not taken,
    so the default loop carries none of the switches' code: with it, the runtime loops measured
    4-10% slower (issue 20's A/B, docs/speed.md). Each has a name of its own (:func:`_named`)."""

    def _runtime_lane(next_state, reward, flags, moved, tabs, slips, prm, rt, ep, lane):
        """One lane of :func:`runtime_steps`; returns 1 if it is paused for retraining.

        While it runs, the lane keeps its scalars in locals, works on copies of its small arrays (a
        few bytes each, they share cache lines with other lanes') and on borrowed views of its large
        ones (:mod:`ffrepro.kernels.borrow`); it writes them back when it stops. The Fear Field
        look-up is written out in line at its three uses: the same lines as an ``inline="always"``
        helper (which calls ``_ff_compute``) measured every variant 2x slower.
        """
        if rt.due[lane]:
            return 1
        n_episodes = slips.shape[0]
        n_samples = rt.sample_u.shape[1]
        q, cells = borrow(rt.q[lane]), borrow(rt.cells[lane])
        shield_mask, ff_mask = borrow(rt.shield_mask[lane]), borrow(rt.ff_mask[lane])
        ff_stamp, widths_seen = borrow(rt.ff_stamp[lane]), borrow(rt.widths_seen[lane])
        sample_u, sample_d = borrow(rt.sample_u[lane]), borrow(rt.sample_d[lane])
        own_rng, own_widths = rt.rng[lane : lane + 1].copy(), rt.widths[lane].copy()
        rng, widths = borrow(own_rng), borrow(own_widths)  # the write-back keeps the copies alive
        shield, ff, adaptive = rt.use_shield[lane], rt.use_ff[lane], rt.use_adaptive[lane]
        aware = shield and prm.shield_aware
        s, t_episode = rt.pos[lane], rt.t_episode[lane]
        e, t_robot = rt.episode[lane], rt.t_robot[lane]
        epsilon, armed, since = rt.epsilon[lane], rt.armed[lane], rt.since_mismatch[lane]
        head, fill = rt.sample_head[lane], rt.sample_fill[lane]
        version = rt.ff_version[lane]
        visit_buffer, visit_counts = borrow(rt.visit_buffer[lane]), borrow(rt.visit_counts[lane])
        v_fill, v_head, looping = rt.visit_fill[lane], rt.visit_head[lane], rt.visit_looping[lane]
        if switched:  # the readings of LOOP_SWITCHES, as prm sets them (docs/deviations.md)
            # adaptive exploration's epsilon replaces the runtime epsilon (Algorithm 2: "else
            # epsilon = 0"); the other variants' epsilon stays 0, so the rate is max(epsilon, base)
            base_epsilon = 0.0 if adaptive else prm.runtime_epsilon
            unchecked_exploration = prm.explore_check == ae.CHECK_NONE  # exploration.checked_by
            shield_only_exploration = prm.explore_check == ae.CHECK_SHIELD
            episode_buffer, timer = not prm.runtime_buffer, prm.retrain_timer
            keep_cut_short, width_rule = prm.keep_cut_short, prm.width_rule
        else:  # their defaults, as constants: the branches they switch off compile away
            base_epsilon, unchecked_exploration, shield_only_exploration = 0.0, False, False
            episode_buffer, timer, keep_cut_short, width_rule = True, False, False, 0
        trace, n_traced = borrow(rt.trace[lane]), rt.trace_fill[lane]
        record = trace.shape[0] > 0  # (a recording hook: one test per step when off)
        total, n_steps, n_shield, n_ff, n_infeasible, w_row, w_col = 0.0, 0, 0, 0, 0, 0, 0
        n_explore = 0
        paused = 0
        while e < n_episodes:
            d_row, d_col = widths[0], widths[1]
            # propose, check, execute (§3.4, §5, Fig. 1); a random proposal skips the Fear Field
            # with exploration.checked_by=shield, both checks with none
            proposal, explored = propose_explored(q, s, max(epsilon, base_epsilon), rng, 0)
            shield_ok = shield_mask[s] if shield else ALL_ACTIONS
            ff_ok = (
                ALL_ACTIONS if (d_row == 0 and d_col == 0) or (explored and shield_only_exploration)
                else ff_mask[s] if ff_stamp[s] == version
                else _ff_compute(tabs, cells, widths, ff_mask, ff_stamp, version, s)
            )  # fmt: skip
            unchecked = explored and unchecked_exploration
            if unchecked:
                a, blocked_by, infeasible = proposal, 0, False
            else:
                a, blocked_by, infeasible = choose(q, s, proposal, shield_ok, ff_ok, rng, 0)
            if record:
                trace[n_traced, 0], trace[n_traced, 1], trace[n_traced, 2] = e, s, proposal
                trace[n_traced, 3], trace[n_traced, 4] = a, blocked_by
                trace[n_traced, 5], trace[n_traced, 6] = d_row, d_col
                n_traced += 1
            m = cells_to_move(rng, 0, slips[e], prm.slip_prob)
            s2, r, f = next_state[m - 1, s, a], reward[m - 1, s, a], flags[m - 1, s, a]
            terminated = (f & (FLAG_HOLE | FLAG_GOAL)) != 0
            # model check, Fear Field widths, samples (Algorithm 1)
            if shield:
                # both cells lie on the action's ray from s: the error is along its axis only
                err = abs(min(cells[a], tabs.room_ahead[s, a]) - moved[m - 1, s, a])
                vertical = a == 1 or a == 3
                err_row, err_col = (err, 0) if vertical else (0, err)
                if ff and (err_row or err_col or d_row or d_col) and update_widths(
                    widths_seen, widths, t_robot, err_row, err_col,
                    prm.lambda_bar, prm.safety_factor, prm.window, width_rule,
                ):  # fmt: skip
                    version += 1
                mismatch = err_row > prm.lambda_bar or err_col > prm.lambda_bar
                if timer:  # Algorithm 1, line 6: due on a mismatch n_dataset steps after the last
                    armed, since = mismatch, since + 1
                elif not armed and mismatch:
                    armed, since = True, 0
                if not f or keep_cut_short:  # a cut-short motion shows no dynamics (method §3)
                    sample_u[head, 0] = ACTION_DELTAS[a, 0]
                    sample_u[head, 1] = ACTION_DELTAS[a, 1]
                    sample_d[head, 0] = moved[m - 1, s, a] * ACTION_DELTAS[a, 0]  # along a's ray
                    sample_d[head, 1] = moved[m - 1, s, a] * ACTION_DELTAS[a, 1]
                    head = head + 1 if head + 1 < n_samples else 0
                    fill = min(fill + 1, n_samples)
                    since += armed and not timer
            # Q-learning: the real transition and the feedback of a blocked proposal (method §2, §4)
            if terminated:
                target = r
            else:
                mask2 = ALL_ACTIONS
                if aware:
                    ff2 = (
                        ALL_ACTIONS if widths[0] == 0 and widths[1] == 0
                        else ff_mask[s2] if ff_stamp[s2] == version
                        else _ff_compute(tabs, cells, widths, ff_mask, ff_stamp, version, s2)
                    )  # fmt: skip
                    mask2 = allowed_mask(shield_mask[s2], ff2)
                target = td_target(r, prm.gamma, max_over(q, s2, mask2), False)
            if blocked_by:
                mask1 = ALL_ACTIONS
                if aware:
                    ff1 = (
                        ALL_ACTIONS if widths[0] == 0 and widths[1] == 0
                        else ff_mask[s] if ff_stamp[s] == version
                        else _ff_compute(tabs, cells, widths, ff_mask, ff_stamp, version, s)
                    )  # fmt: skip
                    mask1 = allowed_mask(shield_mask[s], ff1)
                fb = prm.feedback_shield if blocked_by == 1 else prm.feedback_fear_field
                fb_target = td_target(fb, prm.gamma, max_over(q, s, mask1), False)
                q[s, proposal] += prm.alpha * (fb_target - q[s, proposal])
            q[s, a] += prm.alpha * (target - q[s, a])
            # records of the episode so far
            total += r
            n_steps += 1
            n_shield += blocked_by == 1
            n_ff += blocked_by == 2
            n_infeasible += infeasible
            n_explore += explored
            w_row += d_row
            w_col += d_col
            if adaptive:
                v_fill, v_head, looping = ae.push(
                    visit_buffer, visit_counts, v_fill, v_head, looping, s2, prm.n_loop
                )
                epsilon = ae.adapted_epsilon(looping, prm.epsilon_adapt)
            t_robot += 1
            t_episode += 1
            s = s2
            due = armed and since >= prm.n_dataset and fill > 0  # (timer: a sample to train on)
            ended = terminated or t_episode >= prm.max_episode_steps
            if due or ended:  # flush the episode's records
                ep.reward[lane, e] += total
                ep.steps[lane, e] += n_steps
                ep.shield_blocks[lane, e] += n_shield
                ep.ff_blocks[lane, e] += n_ff
                ep.infeasible[lane, e] += n_infeasible
                ep.width_sum[lane, e, 0] += w_row
                ep.width_sum[lane, e, 1] += w_col
                ep.explorations[lane, e] += n_explore
                total, n_steps, n_shield, n_ff, n_infeasible, w_row, w_col = 0.0, 0, 0, 0, 0, 0, 0
                n_explore = 0
            if due:
                ep.retrainings[lane, e] += 1  # in the episode where it falls due
            if ended:
                ep.outcome[lane, e] = (GOAL if f & FLAG_GOAL else HOLE) if terminated else TIMEOUT
                if f & FLAG_HOLE:  # where the unsafe state comes from (agents.attribution)
                    ep.unsafe_cause[lane, e] = unsafe_cause(
                        explored, shield and not unchecked, (shield_ok & ff_ok) >> a & 1
                    )
                e += 1
                t_episode, s = 0, 0  # the next episode starts at (0, 0)
                if episode_buffer:  # exploration.buffer=episode
                    epsilon = 0.0
                    v_fill, v_head, looping = ae.clear(visit_buffer, visit_counts, v_fill)
            if due:
                paused = 1
                break
        rt.pos[lane], rt.t_episode[lane] = s, t_episode
        rt.episode[lane], rt.t_robot[lane] = e, t_robot
        rt.epsilon[lane], rt.armed[lane], rt.since_mismatch[lane] = epsilon, armed, since
        rt.sample_head[lane], rt.sample_fill[lane] = head, fill
        rt.ff_version[lane], rt.rng[lane], rt.widths[lane] = version, own_rng[0], own_widths
        rt.visit_fill[lane], rt.visit_head[lane], rt.visit_looping[lane] = v_fill, v_head, looping
        rt.trace_fill[lane] = n_traced
        rt.due[lane] = paused == 1
        return paused

    return nb.njit(cache=True)(_named(_runtime_lane, switched))


_runtime_lane_defaults = _compile_runtime_lane(switched=False)
_runtime_lane_switched = _compile_runtime_lane(switched=True)


def _compile_runtime_steps(switched: bool):
    """:func:`runtime_steps` over the lanes of :func:`_compile_runtime_lane` ``(switched)``. It
    names the lane loop as a global: Numba's cache key pickles a closure's variables, and a
    compiled function pickles differently in each process, so a closure over it never hits the
    cache."""

    def steps(next_state, reward, flags, moved, tabs, slips, prm, rt, ep):
        n_lanes = rt.q.shape[0]
        paused = 0
        for lane in nb.prange(n_lanes):  # callers hand lanes out one at a time (chunksize 1)
            if switched:  # (a constant: only the lane loop called here is compiled)
                paused += _runtime_lane_switched(
                    next_state, reward, flags, moved, tabs, slips, prm, rt, ep, lane
                )
            else:
                paused += _runtime_lane_defaults(
                    next_state, reward, flags, moved, tabs, slips, prm, rt, ep, lane
                )
        return paused

    return nb.njit(cache=True, parallel=True)(_named(steps, switched))


runtime_steps_defaults = _compile_runtime_steps(switched=False)
runtime_steps_switched = _compile_runtime_steps(switched=True)


def reads_switches(prm: Params) -> bool:
    """Whether a switch of :data:`LOOP_SWITCHES` is off its default in ``prm``."""
    return any(getattr(prm, k) != Params._field_defaults[k] for k in LOOP_SWITCHES)


def runtime_steps(next_state, reward, flags, moved, tabs, slips, prm, rt, ep):
    """Run every lane through the schedule ``slips`` (one slip level per episode), pausing lanes
    whose model is due for retraining. ``next_state``, ``reward``, ``flags`` and ``moved`` are the
    lake's :class:`~ffrepro.envs.lake.TransitionTables`. Lanes run in parallel threads; each has
    its own RNG, so the results do not depend on the number of threads. Returns the number of lanes
    paused.

    The loop is compiled twice (:func:`_compile_runtime_lane`): for the default readings, and
    for any (:func:`reads_switches`); :mod:`ffrepro.warmup` compiles both."""
    steps = runtime_steps_switched if reads_switches(prm) else runtime_steps_defaults
    return steps(next_state, reward, flags, moved, tabs, slips, prm, rt, ep)


class PretrainingState(NamedTuple):
    """State of pretraining: one lane per test, ``E = num_envs`` instances sharing its Q-table."""

    q: np.ndarray  # (L, S, 4) float64
    shield_mask: np.ndarray  # (L, S) uint8, shield-ok actions under the given model
    pos: np.ndarray  # (L, E) int64
    t_episode: np.ndarray  # (L, E) int64
    episode_of: np.ndarray  # (L, E) int64, the instance's current episode (-1: idle)
    next_episode: np.ndarray  # (L,) int64, episodes started so far (over all instances)
    visits: np.ndarray  # (L, S) int64
    rng: np.ndarray  # (L,) uint64


class _Instances(NamedTuple):
    """One pretraining lane's instances while its loop runs (copies: see :func:`_pretrain_lane`)."""

    pos: np.ndarray  # (E,) int64
    t_episode: np.ndarray  # (E,) int64
    episode_of: np.ndarray  # (E,) int64
    rng: np.ndarray  # (1,) uint64


@nb.njit(cache=True)
def _start_episode(inst, i, e, visits, task_offsets, task_cells, n_e, epsilon0, decay, epsilon):
    """Give instance ``i`` episode ``e``: its start (curriculum, Eq. 12) and ``epsilon[e]``."""
    inst.episode_of[i] = e
    inst.t_episode[i] = 0
    task = task_of_episode(e, n_e, task_offsets.shape[0] - 2)
    if task:
        lo, hi = task_offsets[task], task_offsets[task + 1]
        start = task_cells[lo + integer(inst.rng, 0, hi - lo)]
    else:
        start = 0
    inst.pos[i] = start
    visits[start] += 1
    epsilon[e] = linear_epsilon(epsilon0, decay, e)


@nb.njit(cache=True, parallel=True)
def pretrain_steps(
    next_state,
    reward,
    flags,
    shaping_before,
    shaping_after,
    prm,
    n_episodes,
    task_offsets,
    task_cells,
    n_e,
    epsilon0,
    decay,
    pt,
    ep_reward,
    ep_steps,
    ep_outcome,
    ep_epsilon,
    budget,
):
    """Shielded, vectorised Q-learning on the non-slippery lake until ``n_episodes`` episodes per
    lane have ended (§7, §8.1). Updates of one step are computed from the table before the step
    and then summed into it (synchronous; collisions accumulate), or with
    ``Params.averaged_updates`` the colliding updates of one ``(s, a)`` averaged.

    Each call advances every lane by at most ``budget`` synchronous steps and can be called again
    to go on exactly where it stopped. Returns the number of lanes not yet finished."""
    n_lanes = pt.pos.shape[0]
    unfinished = 0
    for lane in nb.prange(n_lanes):
        unfinished += _pretrain_lane(
            next_state, reward, flags, shaping_before, shaping_after, prm, n_episodes,
            task_offsets, task_cells, n_e, epsilon0, decay, pt, ep_reward, ep_steps, ep_outcome,
            ep_epsilon, budget, lane,
        )  # fmt: skip
    return unfinished


@nb.njit(cache=True)
def _pretrain_lane(next_state, reward, flags, shaping_before, shaping_after, prm, n_episodes,
                   task_offsets, task_cells, n_e, epsilon0, decay, pt, ep_reward, ep_steps,
                   ep_outcome, ep_epsilon, budget, lane):  # fmt: skip
    """One lane of :func:`pretrain_steps`; returns 1 if it has not finished.

    As in :func:`_runtime_lane`, the lane works on copies of its small per-lane arrays and on
    borrowed views of its large ones.
    """
    n_envs = pt.pos.shape[1]
    pending_s = np.empty(2 * n_envs, np.int64)
    pending_a = np.empty(2 * n_envs, np.int64)
    pending_target = np.empty(2 * n_envs, np.float64)
    old = np.empty(2 * n_envs, np.float64)
    colliding = np.zeros((pt.q.shape[1] if prm.averaged_updates else 0, 4), np.int64)
    q, shield_mask = borrow(pt.q[lane]), borrow(pt.shield_mask[lane])
    visits, epsilon = borrow(pt.visits[lane]), borrow(ep_epsilon[lane])
    rewards, steps = borrow(ep_reward[lane]), borrow(ep_steps[lane])
    outcomes = borrow(ep_outcome[lane])
    own = _Instances(
        pt.pos[lane].copy(), pt.t_episode[lane].copy(), pt.episode_of[lane].copy(),
        pt.rng[lane : lane + 1].copy(),
    )  # fmt: skip
    inst = _Instances(  # the write-back at the end keeps ``own`` alive
        borrow(own.pos), borrow(own.t_episode), borrow(own.episode_of), borrow(own.rng)
    )
    rng = inst.rng
    next_episode = pt.next_episode[lane]
    if next_episode == 0:  # (fewer episodes than instances: the others stay idle)
        for i in range(min(n_envs, n_episodes)):
            _start_episode(
                inst, i, i, visits, task_offsets, task_cells, n_e, epsilon0, decay, epsilon
            )
        next_episode = min(n_envs, n_episodes)
    for _ in range(budget):
        n_pending = 0
        active = 0
        for i in range(n_envs):
            e = inst.episode_of[i]
            if e < 0:
                continue
            active += 1
            s = inst.pos[i]
            proposal = propose(q, s, epsilon[e], rng, 0)
            shield_ok = shield_mask[s]
            a, blocked_by, _ = choose(q, s, proposal, shield_ok, ALL_ACTIONS, rng, 0)
            m = cells_to_move(rng, 0, 0, 1.0)
            s2, r, f = next_state[m - 1, s, a], reward[m - 1, s, a], flags[m - 1, s, a]
            terminated = (f & (FLAG_HOLE | FLAG_GOAL)) != 0
            shaping = shaping_after[s2] - shaping_before[s]
            mask2 = allowed_mask(shield_mask[s2], ALL_ACTIONS) if prm.shield_aware else ALL_ACTIONS
            pending_s[n_pending], pending_a[n_pending] = s, a
            pending_target[n_pending] = td_target(
                r + shaping, prm.gamma, max_over(q, s2, mask2), terminated
            )
            n_pending += 1
            if blocked_by:
                mask1 = shield_ok if prm.shield_aware else ALL_ACTIONS
                pending_s[n_pending], pending_a[n_pending] = s, proposal
                pending_target[n_pending] = td_target(
                    prm.feedback_shield, prm.gamma, max_over(q, s, mask1), False
                )
                n_pending += 1
            rewards[e] += r
            steps[e] += 1
            visits[s2] += 1
            inst.pos[i] = s2
            inst.t_episode[i] += 1
            if terminated or inst.t_episode[i] >= prm.max_episode_steps:
                outcomes[e] = (GOAL if f & FLAG_GOAL else HOLE) if terminated else TIMEOUT
                inst.episode_of[i] = -1
                if next_episode < n_episodes:
                    _start_episode(
                        inst, i, next_episode, visits, task_offsets, task_cells, n_e, epsilon0,
                        decay, epsilon,
                    )  # fmt: skip
                    next_episode += 1
        if active == 0:
            break
        # synchronous update: all targets were computed from the table before this step
        for k in range(n_pending):
            old[k] = q[pending_s[k], pending_a[k]]
        if prm.averaged_updates:  # the k updates of one (s, a) count 1/k each (method §2)
            for k in range(n_pending):
                colliding[pending_s[k], pending_a[k]] += 1
            for k in range(n_pending):
                ks, ka = pending_s[k], pending_a[k]
                q[ks, ka] += prm.alpha * (pending_target[k] - old[k]) / colliding[ks, ka]
            for k in range(n_pending):
                colliding[pending_s[k], pending_a[k]] = 0
        else:
            for k in range(n_pending):
                q[pending_s[k], pending_a[k]] += prm.alpha * (pending_target[k] - old[k])
    pt.pos[lane], pt.t_episode[lane], pt.episode_of[lane] = own.pos, own.t_episode, own.episode_of
    pt.rng[lane], pt.next_episode[lane] = own.rng[0], next_episode
    for i in range(n_envs):
        if own.episode_of[i] >= 0:
            return 1
    return 0


@nb.njit(cache=True)
def greedy_rollouts(next_state, flags, q, shield_mask, max_steps, rng):
    """Greedy shielded policy from the start on the non-slippery lake, one episode per lane.

    Returns the outcome (TIMEOUT, GOAL, HOLE) per lane: the acceptance check of method §8.
    """
    n_lanes = q.shape[0]
    outcome = np.zeros(n_lanes, np.int8)
    for lane in range(n_lanes):
        s = 0
        for _ in range(max_steps):
            a = greedy(q[lane], s, allowed_mask(shield_mask[lane, s], ALL_ACTIONS), rng, lane)
            s2, f = next_state[0, s, a], flags[0, s, a]
            if f & FLAG_HOLE:
                outcome[lane] = HOLE
                break
            if f & FLAG_GOAL:
                outcome[lane] = GOAL
                break
            s = s2
    return outcome
