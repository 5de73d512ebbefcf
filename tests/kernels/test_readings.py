"""The readings of issue 20, each on a hand-worked run where its levels differ, in the compiled
loop and in the plain-Python reference: the Fear Field's width rule, what checks a random
proposal, adaptive exploration's buffer, and adaptive exploration's epsilon against the runtime
epsilon. Actions: 0 LEFT, 1 DOWN, 2 RIGHT, 3 UP; state = row * W + col."""

import numpy as np
import pytest

from ffrepro import reference
from ffrepro.agents import adaptive_exploration as ae
from ffrepro.agents.attribution import COUNT_NAMES
from ffrepro.agents.fear_field import WIDTH_RULES
from ffrepro.agents.variants import Variant
from ffrepro.drivers.runtime import new_runtime_state
from ffrepro.envs.lake import HOLE, TIMEOUT
from ffrepro.envs.world import build_world
from ffrepro.kernels import agent as kernel
from ffrepro.rng import seed_lanes

PRM = kernel.Params(
    alpha=0.4, gamma=0.999, feedback_shield=-10.0, feedback_fear_field=-2.0, window=800,
    lambda_bar=0.0, safety_factor=1.0, n_loop=3, epsilon_adapt=1.0, n_dataset=10**9,
    slip_prob=1.0, shield_aware=True, max_episode_steps=50,
)  # fmt: skip
FEAR_FIELD = Variant("fear_field", True, True, False)
ADAPTIVE = Variant("adaptive", True, True, True)
CAUSE = {name.removeprefix("unsafe_"): code for code, name in enumerate(COUNT_NAMES, start=1)}
LEFT, DOWN, RIGHT, UP = range(4)
OPEN = ["S" + "F" * 9] + ["F" * 10] * 8 + ["F" * 9 + "G"]  # 10 x 10, no holes


def q_table(n_states, best, default=DOWN):
    """A Q-table whose greedy action in state s is ``best[s]`` (else ``default``), by far."""
    q = np.zeros((n_states, 4))
    q[:, default] = 1e6
    for s, a in best.items():
        q[s] = 0.0
        q[s, a] = 1e6
    return q


def both_loops(desc, variant, q, slips, prm):
    """The same robot (model: 1 cell per action, seed 0) through ``slips`` in the compiled loop
    and in the reference; returns the loop's records and trace, the reference's records and
    trace (rows ``(episode, state, proposal, action, blocked_by, d_row, d_col)`` for both)."""
    world = build_world(desc)
    n_steps = len(slips) * prm.max_episode_steps
    state = new_runtime_state(world.safety, q[None].copy(), np.ones((1, 4), np.int64), [variant],
                              1, 20, 1000, seed_lanes(0, 1), n_steps)  # fmt: skip
    ep = kernel.Episodes.zeros(1, len(slips))
    kernel.runtime_steps(world.lake.next_state, world.lake.reward, world.lake.flags,
                         world.lake.cells_moved, world.safety, np.asarray(slips, np.int64), prm,
                         state, ep)  # fmt: skip
    rows: list[tuple] = []
    rec = reference.run_robot(world.holes, q.copy(), [1] * 4, variant, slips, prm,
                              int(seed_lanes(0, 1)[0]), trace=rows)  # fmt: skip
    width = world.holes.shape[1]
    ref_trace = np.array([(e, r * width + c, *rest) for e, r, c, *rest in rows], np.int64)
    return ep, state.trace[0, : state.trace_fill[0]], rec, ref_trace


@pytest.mark.parametrize(
    "rule, widths",
    [
        ("window_max", [0, 2, 2, 2, 1, 0]),
        ("last_mismatch", [0, 2, 1, 1, 1, 0]),
        ("current", [0, 2, 1, 0, 0, 0]),
    ],
)
def test_the_width_rules_on_a_large_error_then_a_small_one(rule, widths):
    """Open lake, the model predicts 1 cell, greedy DOWN, one step per episode from (0, 0),
    window n_steps = 3. Slips 2, 1, 0, 0, 0, 0: row errors 2, 1, 0, 0, 0, 0 at steps t = 0..5.
    The width of a step is the one after the step before (no column error, so column 0).
    window_max, the largest of steps t-2..t: 2, 2 (t = 1), 2 (t = 2), 1 (t = 3), 0.
    last_mismatch, the latest error while 3 steps have not agreed since: 2, 1, 1, 1, 0 (t = 4:
    steps 2, 3, 4 agreed). current, the step's own error: 2, 1, 0, 0, 0."""
    prm = PRM._replace(window=3, max_episode_steps=1, width_rule=WIDTH_RULES.index(rule))
    ep, trace, rec, ref_trace = both_loops(OPEN, FEAR_FIELD, q_table(100, {}), [2, 1, 0, 0, 0, 0],
                                           prm)  # fmt: skip
    assert ep.width_sum[0, :, 0].tolist() == widths
    assert ep.width_sum[0, :, 1].tolist() == [0] * 6
    assert [w for w, _ in rec["width_sum"]] == widths
    np.testing.assert_array_equal(trace, ref_trace)


LAKE = ["SFFFHF", "FFHFFF", "FFFFFF", "FFFFFF", "FFFFFF", "FFFFFG"]


@pytest.mark.parametrize("checked_by", ae.CHECKED_BY)
def test_what_checks_a_random_proposal(checked_by):
    """S F F F H F     Slip 1 (2 cells), the model predicts 1. Greedy: RIGHT from (0, 0) to
    F F H F F F     (0, 2), a column error of 1: widths (0, 1); UP into the wall twice: (0, 2)
    F F F F F F     three times in adaptive exploration's buffer, so step 4 is random
    F F F F F F     (epsilon_adapt 1), the episode's last. At (0, 2) with widths (0, 1): DOWN's
    F F F F F F     path holds the hole (1, 2): the shield blocks it; RIGHT's predicted (0, 3)
    F F F F F G     heads at the hole (0, 4) one cell on: only the Fear Field blocks it.
    Checked by both, a random DOWN or RIGHT is replaced by the greedy UP; by the shield alone,
    RIGHT runs and slip 1 carries it into (0, 4) (a model error of an exploration); unchecked,
    DOWN and RIGHT run into their holes. (alpha 0: the table stays as it is, so every episode's
    greedy steps are the same.)"""
    check = ae.CHECKED_BY.index(checked_by)
    expected = {  # step 4's proposal -> (action, blocked_by, falls by)
        "shield_and_fear_field": {DOWN: (UP, 1, None), RIGHT: (UP, 2, None)},
        "shield": {DOWN: (UP, 1, None), RIGHT: (RIGHT, 0, "exploration_model_error")},
        "none": {DOWN: (DOWN, 0, "exploration_unshielded"),
                 RIGHT: (RIGHT, 0, "exploration_unshielded")},
    }[checked_by]  # fmt: skip
    expected |= {LEFT: (LEFT, 0, None), UP: (UP, 0, None)}
    q = q_table(36, {0: RIGHT, 2: UP})
    prm = PRM._replace(alpha=0.0, max_episode_steps=4, explore_check=check)
    ep, trace, rec, ref_trace = both_loops(LAKE, ADAPTIVE, q, [1] * 30, prm)
    np.testing.assert_array_equal(trace, ref_trace)
    assert (trace[:, 1:4].reshape(30, 4, 3)[:, :3] == [[0, RIGHT, RIGHT], [2, UP, UP],
                                                         [2, UP, UP]]).all()  # fmt: skip
    last = trace[3::4]
    assert (last[:, 1] == 2).all() and (last[:, 5:] == [0, 1]).all()  # at (0, 2), widths (0, 1)
    assert set(last[:, 2].tolist()) == {LEFT, DOWN, RIGHT, UP}  # every proposal occurs
    assert (ep.explorations[0] == 1).all()
    for e, (_, _, proposal, action, blocked_by, _, _) in enumerate(last):
        want_action, want_blocked, falls = expected[proposal]
        assert (action, blocked_by) == (want_action, want_blocked), (e, proposal)
        outcome = HOLE if falls else TIMEOUT
        assert (ep.outcome[0, e], rec["outcome"][e]) == (outcome, outcome), (e, proposal)
        cause = CAUSE[falls] if falls else 0
        assert (ep.unsafe_cause[0, e], rec["unsafe_cause"][e]) == (cause, cause), (e, proposal)


@pytest.mark.parametrize("buffer, explorations", [("episode", [0, 0]), ("runtime", [0, 11])])
def test_the_visited_states_buffer_emptied_each_episode_or_kept(buffer, explorations):
    """Open lake, greedy DOWN, slip 0, episodes of 11 steps, epsilon_adapt 1. Episode 0: rows
    1..9 down the first column, then twice into the bottom wall: (9, 0) three times in the
    buffer after the last step, and no random proposal before it. Emptied, episode 1 is the same
    greedy walk; kept, (9, 0) stays three times in the buffer of 20 for 17 more steps: every
    proposal of episode 1 is random."""
    prm = PRM._replace(max_episode_steps=11, runtime_buffer=buffer == "runtime")
    ep, trace, rec, ref_trace = both_loops(OPEN, ADAPTIVE, q_table(100, {}), [0, 0], prm)
    assert ep.explorations[0].tolist() == rec["explorations"] == explorations
    np.testing.assert_array_equal(trace, ref_trace)


@pytest.mark.parametrize(
    "variant, explorations",
    [(FEAR_FIELD, 12), (ADAPTIVE, 1)],
)
def test_adaptive_exploration_overrides_the_runtime_epsilon(variant, explorations):
    """Open lake, greedy DOWN, slip 0, runtime epsilon 1, one episode of 12 steps. Without
    adaptive exploration every proposal is random. With it (Algorithm 2: epsilon_adapt while the
    robot loops, "else epsilon = 0"), steps 1-11 are greedy: rows 1..9 down the first column,
    then twice into the bottom wall, (9, 0) a third time; only step 12 explores (the larger of
    the two epsilons would make all 12 random)."""
    prm = PRM._replace(max_episode_steps=12, runtime_epsilon=1.0)
    ep, trace, rec, ref_trace = both_loops(OPEN, variant, q_table(100, {}), [0], prm)
    assert ep.explorations[0, 0] == rec["explorations"][0] == explorations
    if variant is ADAPTIVE:
        assert trace[:11, 2].tolist() == [DOWN] * 11  # the greedy proposals
    np.testing.assert_array_equal(trace, ref_trace)
