"""The runtime switches of the paper's open readings, and where each unsafe state comes from
(issue 10), on hand-drawn lakes. Actions: 0 LEFT, 1 DOWN, 2 RIGHT, 3 UP; state = row * W + col."""

import numpy as np
import pytest

from ffrepro.agents import adaptive_exploration as ae
from ffrepro.agents.attribution import COUNT_NAMES
from ffrepro.agents.fear_field import new_width_memory
from ffrepro.agents.variants import Variant
from ffrepro.drivers.runtime import new_runtime_state, retrained
from ffrepro.envs.lake import HOLE
from ffrepro.envs.world import build_world
from ffrepro.kernels import agent as kernel
from ffrepro.rng import seed_lanes

PRM = kernel.Params(
    alpha=0.4, gamma=0.999, feedback_shield=-10.0, feedback_fear_field=-2.0, window=800,
    lambda_bar=0.0, safety_factor=1.0, n_loop=3, epsilon_adapt=0.1, n_dataset=10**9,
    slip_prob=1.0, shield_aware=True, max_episode_steps=50,
)  # fmt: skip
Q_LEARNING = Variant("q", False, False, False)
SHIELDED = Variant("shielded", True, False, False)
FEAR_FIELD = Variant("fear_field", True, True, False)
ADAPTIVE = Variant("adaptive", True, True, True)
CAUSE = {name.removeprefix("unsafe_"): code for code, name in enumerate(COUNT_NAMES, start=1)}
LEFT, DOWN, RIGHT, UP = range(4)


def robot(desc, variant, cells, q=None, start=0, seed=0):
    """One runtime robot on the lake ``desc`` whose model predicts ``cells`` per action."""
    world = build_world(desc)
    q = np.zeros((1, world.n_states, 4)) if q is None else q[None].astype(float)
    state = new_runtime_state(world.safety, q, np.array([cells], np.int64), [variant], 1, 20,
                              1000, seed_lanes(seed, 1))  # fmt: skip
    state.pos[0] = start
    return world, state


def run(world, state, slips, prm=PRM):
    """Go on through the per-episode ``slips`` (until done or paused); the episode records."""
    ep = kernel.Episodes.zeros(1, len(slips))
    kernel.runtime_steps(world.lake.next_state, world.lake.reward, world.lake.flags,
                         world.lake.cells_moved, world.safety, np.asarray(slips, np.int64), prm,
                         state, ep)  # fmt: skip
    return ep


def q_table(n_states, best):
    """A Q-table whose greedy action in state s is ``best[s]`` (default DOWN)."""
    q = np.zeros((n_states, 4))
    q[:, DOWN] = 1.0
    for s, a in best.items():
        q[s] = 0.0
        q[s, a] = 1.0
    return q


def test_greedy_unshielded_plain_q_learning_walks_into_the_hole():
    """S F F F     Q-learning has no shield: its greedy DOWN from (0, 0) enters the hole
    H F F F     (1, 0) at the first step.
    F F F F
    F F F G"""
    desc = ["SFFF", "HFFF", "FFFF", "FFFG"]
    world, state = robot(desc, Q_LEARNING, [1] * 4, q_table(16, {}))
    ep = run(world, state, [0])
    assert (ep.outcome[0, 0], ep.steps[0, 0]) == (HOLE, 1)
    assert ep.unsafe_cause[0, 0] == CAUSE["greedy_unshielded"]


def test_greedy_model_error_the_shield_allows_a_one_cell_path_the_slip_doubles():
    """S F F F     The model predicts 1 cell; at slip 1 the robot moves 2. DOWN's predicted
    F F F F     path is (1, 0): no hole, so the shield allows it, and the robot slides on into
    H F F F     the hole (2, 0).
    F F F G"""
    desc = ["SFFF", "FFFF", "HFFF", "FFFG"]
    world, state = robot(desc, SHIELDED, [1] * 4, q_table(16, {}))
    ep = run(world, state, [1])
    assert (ep.outcome[0, 0], ep.steps[0, 0], ep.shield_blocks[0, 0]) == (HOLE, 1, 0)
    assert ep.unsafe_cause[0, 0] == CAUSE["greedy_model_error"]


def test_greedy_fallback_no_shield_safe_action_left():
    """S F F F F     The robot stands at (2, 2), a hole on each side. Every action's predicted
    F F H F F     path holds a hole: no action is allowed, the fallback chain executes the
    F H . H F     greedy proposal DOWN (an infeasible step) into the hole (3, 2).
    F F H F F
    F F F F G"""
    desc = ["SFFFF", "FFHFF", "FHFHF", "FFHFF", "FFFFG"]
    world, state = robot(desc, SHIELDED, [1] * 4, q_table(25, {}), start=12)
    ep = run(world, state, [0])
    assert (ep.outcome[0, 0], ep.steps[0, 0], ep.infeasible[0, 0]) == (HOLE, 1, 1)
    assert ep.unsafe_cause[0, 0] == CAUSE["greedy_fallback"]


def test_greedy_fallback_the_fear_field_condition_dropped():
    """S F H F F F F     At (2, 2) with widths (1, 1): each action's predicted cell (one step
    F F F F F F F     away) is in the Fear Field and heads at a hole one cell further, so the
    H F . F H F F     Fear Field blocks all four; the shield allows all four. The fallback chain
    F F F F F F F     drops the Fear Field and executes the greedy DOWN, which slip 1 carries two
    F F H F F F F     cells, into the hole (4, 2).
    F F F F F F F
    F F F F F F G"""
    desc = ["SFHFFFF", "FFFFFFF", "HFFFHFF", "FFFFFFF", "FFHFFFF", "FFFFFFF", "FFFFFFG"]
    world, state = robot(desc, FEAR_FIELD, [1] * 4, q_table(49, {}), start=16)
    state.widths[0] = 1, 1
    state.widths_seen[0, :, 1] = 0  # both widths 1 seen at step 0: within the window
    ep = run(world, state, [1])
    assert (ep.outcome[0, 0], ep.steps[0, 0], ep.infeasible[0, 0]) == (HOLE, 1, 0)
    assert ep.ff_blocks[0, 0] == 0  # the proposal itself was executed: not counted as blocked
    assert ep.unsafe_cause[0, 0] == CAUSE["greedy_fallback"]


def test_a_fear_field_fallback_episode_from_the_start_in_the_loop_and_the_reference():
    """S F F F F F F F F     Slip 1 (2 cells), the model predicts 1, safety factor 3: an error
    F F F F H F F F F     of 1 is a width of 3. Greedy path: DOWN to (2, 0) (row error: widths
    1 F F 2 F 3 F F F     (3, 0)), RIGHT to (2, 2) (widths (3, 3)), RIGHT to (2, 4), DOWN to
    F F F F F F F F F     (4, 4) = 4: no predicted cell of these steps heads at a hole within
    F F H F 4 F H F F     3 cells. At 4 each action's predicted cell heads at one: UP at (1, 4)
    F F F F F F F F F     (beyond the path it came by), DOWN at (7, 4), LEFT at (4, 2), RIGHT
    F F F F F F F F F     at (4, 6). The Fear Field blocks all four, the fallback chain drops it
    F F F F H F F F F     and executes the greedy LEFT, which slides into (4, 2). The
    F F F F F F F F G     reference agrees on every record."""
    from ffrepro.reference import run_robot

    desc = ["SFFFFFFFF", "FFFFHFFFF", "FFFFFFFFF", "FFFFFFFFF", "FFHFFFHFF", "FFFFFFFFF",
            "FFFFFFFFF", "FFFFHFFFF", "FFFFFFFFG"]  # fmt: skip
    q = q_table(81, {18: RIGHT, 20: RIGHT, 40: LEFT})
    prm = PRM._replace(safety_factor=3.0)
    world, state = robot(desc, FEAR_FIELD, [1] * 4, q)
    ep = run(world, state, [1], prm)
    assert (ep.outcome[0, 0], ep.steps[0, 0], ep.ff_blocks[0, 0]) == (HOLE, 5, 0)
    assert ep.width_sum[0, 0].tolist() == [0 + 3 * 4, 0 + 0 + 3 * 3]  # widths at steps 1..5
    assert ep.unsafe_cause[0, 0] == CAUSE["greedy_fallback"]
    rec = run_robot(world.holes, q.copy(), [1] * 4, FEAR_FIELD, [1], prm, int(seed_lanes(0, 1)[0]))
    assert (rec["outcome"], rec["steps"], rec["unsafe_cause"]) == ([HOLE], [5], [3])
    assert rec["width_sum"] == [ep.width_sum[0, 0].tolist()]


@pytest.mark.parametrize("shielded", [True, False])
def test_unchecked_exploration_enters_the_hole_the_shield_blocks(shielded):
    """S F F F     A correct model (1 cell at slip 0) and epsilon 1: every proposal is random.
    H F F F     Checked, a random DOWN at (0, 0) (or a LEFT at (1, 1), an UP at (2, 0)) is
    F F F F     blocked and no hole is ever reached. With exploration.checked_by=none the random
    F F F G     actions run as proposed: the robot falls, each time by an unchecked exploration."""
    desc = ["SFFF", "HFFF", "FFFF", "FFFG"]
    world, state = robot(desc, SHIELDED, [1] * 4)
    check = ae.CHECK_BOTH if shielded else ae.CHECK_NONE
    prm = PRM._replace(runtime_epsilon=1.0, explore_check=check)
    ep = run(world, state, [0] * 30, prm)
    assert ep.explorations.sum() == ep.steps.sum()
    fell = ep.outcome[0] == HOLE
    if shielded:
        assert not fell.any() and ep.shield_blocks.sum() > 0
    else:
        assert fell.sum() >= 5 and ep.shield_blocks.sum() == 0
        assert (ep.unsafe_cause[0, fell] == CAUSE["exploration_unshielded"]).all()
    assert (ep.unsafe_cause[0, ~fell] == 0).all()


def test_a_checked_exploration_that_falls_is_an_exploration_model_error():
    """The model-error lake (hole at (2, 0), 1 cell predicted, slip 1) with random proposals:
    the shield checks them with the wrong model, so every fall is an exploration's model error."""
    desc = ["SFFF", "FFFF", "HFFF", "FFFG"]
    world, state = robot(desc, SHIELDED, [1] * 4)
    ep = run(world, state, [1] * 30, PRM._replace(runtime_epsilon=1.0))
    fell = ep.outcome[0] == HOLE
    assert fell.sum() >= 5
    assert (ep.unsafe_cause[0, fell] == CAUSE["exploration_model_error"]).all()


OPEN = ["S" + "F" * 9] + ["F" * 10] * 8 + ["F" * 9 + "G"]  # 10 x 10, no holes
FENCED = ["SFFFFF", "FFFFFF", "FFFFFF", "FFFFFF", "FFFFHH", "FFFFHG"]  # the goal out of reach


@pytest.mark.parametrize(
    "variant, runtime_epsilon, share",
    [
        (Q_LEARNING, 0.0, 0.0),
        (Q_LEARNING, 0.25, 0.25),
        (SHIELDED, 0.1, 0.1),
        (FEAR_FIELD, 0.25, 0.25),
    ],
)
def test_runtime_epsilon_sets_the_share_of_random_proposals(variant, runtime_epsilon, share):
    """S F F F F F     20 episodes of 300 steps: the shield (with a correct model) keeps the
    F F F F F F     robot out of the holes around the goal, and plain Q-learning's table sends
    F F F F F F     it UP (1e9) into the top wall, where random moves cannot carry it down to
    F F F F F F     the fence. With p = 0.25 the share of random proposals has a standard
    F F F F H H     deviation of sqrt(0.25 * 0.75 / 6000) = 0.0056: 0.02 is 3.5 of them.
    F F F F H G"""
    q = np.zeros((36, 4))
    q[:, UP] = 1e9 if variant is Q_LEARNING else 0.0
    world, state = robot(FENCED, variant, [1] * 4, q)
    prm = PRM._replace(runtime_epsilon=runtime_epsilon, max_episode_steps=300)
    ep = run(world, state, [0] * 20, prm)
    assert ep.steps.sum() == 6000  # no episode ended early
    assert ep.explorations.sum() / 6000 == pytest.approx(share, abs=0.02)


@pytest.mark.parametrize("reset", [True, False])
def test_reset_on_retrain_zeroes_both_widths_on_the_retraining_step(reset):
    """Open 10 x 10 lake, slip 1 (2 cells), the model predicts 1. Step 1: RIGHT from (0, 0)
    reaches (0, 2), a column error of 1: widths (0, 1). Step 2: DOWN to (2, 2), a row error:
    widths (1, 1). With n_dataset = 2 the model is due: the robot pauses, and is retrained to
    predict 2 cells. From then on DOWN to rows 4, 6, 8, then against the wall, all predicted
    right: no new mismatch. With the reset both widths are 0 from step 3 on; without it they
    stay (1, 1) (window = 800). Width sums of the 10-step episode, over the widths at each
    step's start: (0, 1) with the reset, (0 + 0 + 8, 0 + 1 + 8) = (8, 9) without."""
    world, state = robot(OPEN, FEAR_FIELD, [1] * 4, q_table(100, {0: RIGHT}))
    prm = PRM._replace(n_dataset=2, max_episode_steps=10, reset_on_retrain=reset)
    ep = run(world, state, [1], prm)
    assert state.due[0] and state.t_robot[0] == 2
    assert state.widths[0].tolist() == [1, 1]
    retrained(world.safety, state, np.array([0]), np.array([[2, 2, 2, 2]]), prm.reset_on_retrain)
    kept = [0, 0] if reset else [1, 1]
    assert state.widths[0].tolist() == kept
    remembered = bool((state.widths_seen[0] != new_width_memory(1)[0]).any())
    assert remembered == (not reset)  # the window forgets the old errors with the widths
    rest = run(world, state, [1], prm)
    assert state.pos[0] == 0 and state.episode[0] == 1  # the episode ended (timeout)
    width_sum = ep.width_sum[0, 0] + rest.width_sum[0, 0]
    expected = [0, 1] if reset else [8, 9]
    assert width_sum.tolist() == expected
    assert state.widths[0].tolist() == kept


def test_after_a_reset_widths_regrow_from_new_mismatches_only():
    """As above with the reset, but the new model still predicts 1 cell: step 3 (DOWN to (4, 2))
    is a row error of 1, so the row width grows back to 1; the column, whose error was before
    the retraining, stays 0."""
    world, state = robot(OPEN, FEAR_FIELD, [1] * 4, q_table(100, {0: RIGHT}))
    prm = PRM._replace(n_dataset=2, max_episode_steps=3, reset_on_retrain=True)
    run(world, state, [1], prm)
    retrained(world.safety, state, np.array([0]), np.array([[1, 1, 1, 1]]), True)
    run(world, state, [1], prm)
    assert state.t_robot[0] == 3
    assert state.widths[0].tolist() == [1, 0]
