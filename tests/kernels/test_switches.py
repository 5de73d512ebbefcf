"""The runtime switches of the paper's open readings, and where each unsafe state comes from
(issue 10), on hand-drawn lakes. Actions: 0 LEFT, 1 DOWN, 2 RIGHT, 3 UP; state = row * W + col."""

import numpy as np
import pytest

from ffrepro.agents import adaptive_exploration as ae
from ffrepro.agents.attribution import COUNT_NAMES
from ffrepro.agents.fear_field import new_width_memory
from ffrepro.agents.shield import predicted_cells
from ffrepro.agents.variants import Variant
from ffrepro.drivers.runtime import new_runtime_state, retrained
from ffrepro.envs.lake import HOLE, TIMEOUT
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


def robot(desc, variant, cells, q=None, start=0, seed=0, path_check=True):
    """One runtime robot on the lake ``desc`` whose model predicts ``cells`` per action."""
    world = build_world(desc)
    q = np.zeros((1, world.n_states, 4)) if q is None else q[None].astype(float)
    state = new_runtime_state(world.safety, q, np.array([cells], np.int64), [variant], 1, 20,
                              1000, seed_lanes(seed, 1), path_check=path_check)  # fmt: skip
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


# --- issue 20: the shield's check, the retraining rule, cut-short samples, shared updates ---


@pytest.mark.parametrize("check", ["path", "next_state"])
def test_the_next_state_check_lets_a_predicted_jump_over_a_hole_through(check):
    """S F F F     The model predicts 2 cells; slip 1 moves 2. DOWN's predicted path from (0, 0)
    H F F F     is (1, 0), (2, 0): the path check blocks it (one shield block). Its predicted
    F F F F     next state (2, 0) is frozen: Eq. 9's next-state check allows it, and the robot
    F F F G     falls into (1, 0) on the way (a greedy action the shield let through on a wrong
    prediction). One step; the reference agrees."""
    from ffrepro.reference import run_robot

    desc = ["SFFF", "HFFF", "FFFF", "FFFG"]
    q = q_table(16, {})
    prm = PRM._replace(max_episode_steps=1, path_check=check == "path")
    world, state = robot(desc, SHIELDED, [2] * 4, q, path_check=prm.path_check)
    ep = run(world, state, [1], prm)
    got = (ep.outcome[0, 0], ep.shield_blocks[0, 0], ep.unsafe_cause[0, 0])
    assert got == ((TIMEOUT, 1, 0) if check == "path" else (HOLE, 0, CAUSE["greedy_model_error"]))
    rec = run_robot(world.holes, q.copy(), [2] * 4, SHIELDED, [1], prm, int(seed_lanes(0, 1)[0]))
    assert (rec["outcome"][0], rec["shield_blocks"][0], rec["unsafe_cause"][0]) == got


def reference_robot(desc, variant, q, slips, prm):
    """The reference's records of the same robot, whose model predicts 1 cell and keeps doing so
    when it is retrained (fitted on slip-0 moves, then retrained for 0 epochs)."""
    from ffrepro.agents.dynamics_model import DynamicsModels
    from ffrepro.drivers.model_training import fit
    from ffrepro.reference import run_robot

    model = DynamicsModels(1, [0])
    u = np.random.default_rng(0).integers(-1, 2, size=(1, 300, 2))
    fit(model, np.array([0]), u, u, np.array([300]))
    assert predicted_cells(model.displacement_table(np.array([0]))[0]).tolist() == [1] * 4
    model.epochs = 0
    return run_robot(build_world(desc).holes, q.copy(), [1] * 4, variant, slips, prm,
                     int(seed_lanes(0, 1)[0]), model=model)  # fmt: skip


@pytest.mark.parametrize("rule", ["since_mismatch", "timer"])
def test_the_timer_retrains_on_the_first_mismatch_n_dataset_steps_after_the_last(rule):
    """Open 10 x 10 lake, greedy DOWN, episodes of 2 steps, n_dataset = 3, the model predicts 1
    cell (and still does after a retraining). Episodes 0 and 1 at slip 0: steps 1-4 as
    predicted, no mismatch (the timer's 4 >= 3 steps do not retrain without one). Episodes 2 and
    3 at slip 1: steps 5-8 move 2 cells, each a mismatch. The timer (Algorithm 1, line 6: a
    mismatch with t >= t_LastTrain + n_Dataset, t_LastTrain = 0 at the start) is due after step
    5, then after step 8 (3 steps later); since_mismatch counts the samples since the first
    mismatch, steps 5, 6, 7: due after step 7, and step 8 starts a new count. The reference
    retrains in the same episodes."""
    prm = PRM._replace(n_dataset=3, max_episode_steps=2, retrain_timer=rule == "timer")
    q = q_table(100, {})
    slips = [0, 0, 1, 1]
    world, state = robot(OPEN, FEAR_FIELD, [1] * 4, q)
    ep = run(world, state, slips, prm)
    paused_at = []  # the robot's steps when it paused for a retraining
    while state.due[0]:
        paused_at.append(int(state.t_robot[0]))
        retrained(world.safety, state, np.array([0]), np.array([[1] * 4]), False)
        ep = ep._replace(retrainings=ep.retrainings + run(world, state, slips, prm).retrainings)
    assert state.episode[0] == 4
    assert paused_at == ([5, 8] if rule == "timer" else [7])
    expected = [0, 0, 1, 1] if rule == "timer" else [0, 0, 0, 1]
    assert ep.retrainings[0].tolist() == expected
    assert reference_robot(OPEN, FEAR_FIELD, q, slips, prm)["retrainings"] == expected


@pytest.mark.parametrize("keep", [False, True])
def test_keep_cut_short_stores_the_samples_of_motions_a_wall_stopped(keep):
    """Open 10 x 10 lake, slip 1, the model predicts 1 cell, n_dataset = 2. Step 1: RIGHT from
    (0, 0) to (0, 2), a mismatch and a sample (0, 2). Steps 2 and 3: UP at (0, 2) into the wall:
    predicted and moved 0 cells, no error. By default they give no sample: one sample, nothing
    due. With keep_cut_short step 2 stores the sample ((-1, 0), (0, 0)), the second since the
    mismatch: due after step 2. The reference retrains in the same episode."""
    prm = PRM._replace(n_dataset=2, max_episode_steps=3, keep_cut_short=keep)
    q = q_table(100, {0: RIGHT, 2: UP})
    world, state = robot(OPEN, FEAR_FIELD, [1] * 4, q)
    ep = run(world, state, [1], prm)
    assert state.sample_fill[0] == (2 if keep else 1)
    assert state.sample_d[0, 0].tolist() == [0, 2]
    if keep:
        assert state.due[0] and state.t_robot[0] == 2
        assert state.sample_u[0, 1].tolist() == [-1, 0] and state.sample_d[0, 1].tolist() == [0, 0]
    else:
        assert not state.due[0] and state.t_robot[0] == 3
    assert ep.retrainings[0, 0] == keep
    assert reference_robot(OPEN, FEAR_FIELD, q, [1], prm)["retrainings"] == [int(keep)]


@pytest.mark.parametrize("updates", ["summed", "averaged"])
def test_three_instances_updating_one_pair_in_one_step(updates):
    """S F F     Pretraining, 3 instances from (0, 0), epsilon 0, episodes of one step, no holes
    F F F     (every action allowed). Q(0, RIGHT) = 1 is greedy, Q(1, RIGHT) = 5: all three move
    F F G     RIGHT to 1 with the same target -0.01 + 0.999 * 5 = 4.985, a gap of 3.985 to the
    old 1. Summed (method §2): 1 + 3 * 0.4 * 3.985 = 5.782. Averaged: 1 + 0.4 * 3.985 = 2.594.
    The reference (its q_init is the table) gives the same."""
    from ffrepro.agents.curriculum import task_starts
    from ffrepro.reference import pretrain_lane

    desc = ["SFF", "FFF", "FFG"]
    world = build_world(desc)
    q = np.zeros((9, 4))
    q[0, RIGHT], q[1, RIGHT] = 1.0, 5.0
    prm = PRM._replace(max_episode_steps=1, averaged_updates=updates == "averaged")
    expected = 5.782 if updates == "summed" else 2.594
    tasks = task_starts(world.holes, world.lake, 1)
    pt = kernel.PretrainingState(
        q=q[None].copy(), shield_mask=np.full((1, 9), 0b1111, np.uint8),
        pos=np.zeros((1, 3), np.int64), t_episode=np.zeros((1, 3), np.int64),
        episode_of=np.full((1, 3), -1, np.int64), next_episode=np.zeros(1, np.int64),
        visits=np.zeros((1, 9), np.int64), rng=seed_lanes(0, 1),
    )  # fmt: skip
    zeros = np.zeros(9)
    records = np.zeros((1, 3)), np.zeros((1, 3), np.int64), np.zeros((1, 3), np.int8)
    unfinished = kernel.pretrain_steps(
        world.lake.next_state, world.lake.reward, world.lake.flags, zeros, zeros, prm, 3, *tasks,
        0, 0.0, 0.0, pt, *records, np.zeros((1, 3)), 10,
    )  # fmt: skip
    assert unfinished == 0 and pt.visits[0, 1] == 3 and records[1].tolist() == [[1, 1, 1]]
    assert pt.q[0, 0, RIGHT] == pytest.approx(expected, abs=1e-12)
    ref_q = pretrain_lane(world.holes, [1] * 4, prm, 3, 3, q, tasks, 0, 0.0, 0.0, (zeros, zeros),
                          int(seed_lanes(0, 1)[0]))[0]  # fmt: skip
    assert ref_q[0, RIGHT] == pytest.approx(expected, abs=1e-12)
    np.testing.assert_array_equal(np.delete(ref_q.ravel(), RIGHT), np.delete(q.ravel(), RIGHT))


@pytest.mark.parametrize("updates", ["summed", "averaged"])
def test_sixteen_instances_with_curriculum_diverge_only_when_summed(make_cfg, updates):
    """lake12, CL's first 4 tasks (400 episodes), 16 instances: they start on the few cells near
    the goal and update the same pairs together. Summed, k * alpha > 2 on a pair overshoots more
    than it corrects and the values blow up (method §2). Averaged, each update is a convex
    combination of the old value and targets, which never exceed the goal's 100."""
    from ffrepro.drivers.pretraining import PretrainSettings, pretrain
    from ffrepro.envs.maps import load_map

    cfg = make_cfg("env=lake12", "curriculum=on", "curriculum.n_e=100", "curriculum.tasks=4",
                   "curriculum.episodes_after=0", "qlearning.num_envs=16", "model.epochs=5",
                   f"qlearning.shared_updates={updates}", "model.given_model_samples=100")
    settings = PretrainSettings.from_config(cfg.curriculum, cfg.model, cfg.qlearning)
    pre = pretrain(build_world(load_map("lake12")), settings, kernel.Params.from_config(cfg),
                   cfg.model, np.random.SeedSequence(0).spawn(2))  # fmt: skip
    with np.errstate(invalid="ignore"):
        top = np.nanmax(np.abs(pre.q), axis=(1, 2))
    if updates == "summed":
        assert (top > 1e6).all()
    else:
        assert np.isfinite(pre.q).all() and pre.q.max() <= 100 and (top > 90).all()
