"""Behaviour of the compiled loops: collisions, retraining timing, safety with a correct model."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from ffrepro.agents.variants import Variant
from ffrepro.drivers.runtime import new_runtime_state
from ffrepro.envs.lake import HOLE
from ffrepro.envs.maps import generate
from ffrepro.envs.world import build_world
from ffrepro.kernels import agent as kernel
from ffrepro.rng import seed_lanes

PRM = kernel.Params(
    alpha=0.4, gamma=0.999, feedback_shield=-10.0, feedback_fear_field=-2.0, window=800,
    lambda_bar=0.0, safety_factor=1.0, n_loop=3, epsilon_adapt=0.1, n_dataset=1000,
    slip_prob=1.0, shield_aware=True, max_episode_steps=300,
)
OPEN = ["S" + "F" * 9] + ["F" * 10] * 8 + ["F" * 9 + "G"]  # 10 x 10, no holes


def test_colliding_updates_of_parallel_instances_accumulate():
    """Two instances take RIGHT from (0, 0) in the same step: both updates count.

    Q(0, RIGHT) = 1, target = -0.01 + 0.999 * max Q(1, .) = -0.01:
    accumulated 1 + 2 * 0.4 * (-0.01 - 1) = 0.192 (a lost update would leave 0.596).
    """
    world = build_world(OPEN)
    n_envs, n_states = 2, world.n_states
    q = np.zeros((1, n_states, 4))
    q[0, 0, 2] = 1.0
    state = kernel.PretrainingState(
        q=q, shield_mask=np.full((1, n_states), 0b1111, np.uint8),
        pos=np.zeros((1, n_envs), np.int64),
        t_episode=np.zeros((1, n_envs), np.int64), episode_of=np.full((1, n_envs), -1),
        next_episode=np.zeros(1, np.int64), visits=np.zeros((1, n_states), np.int64),
        rng=seed_lanes(0, 1),
    )
    zero = np.zeros(n_states)
    ep = [np.zeros((1, 10)), np.zeros((1, 10), np.int64), np.zeros((1, 10), np.int8),
          np.zeros((1, 10))]
    kernel.pretrain_steps(
        world.lake.next_state, world.lake.reward, world.lake.flags, zero, zero, PRM,
        10, np.zeros(3, np.int64), np.zeros(1, np.int64), 0, 0.0, 0.0, state, *ep, 1,
    )
    assert state.pos[0].tolist() == [1, 1]
    assert q[0, 0, 2] == 1 + 2 * 0.4 * (-0.01 - 1)


def _single_robot(world, variant, q, cells, n_dataset, max_steps):
    state = new_runtime_state(world.safety, q, cells, [variant], 1, 20, 1000, seed_lanes(0, 1))
    prm = PRM._replace(n_dataset=n_dataset, max_episode_steps=max_steps)
    return state, prm




def test_retraining_falls_due_on_the_step_the_spec_says():
    """Slip 1, the model predicts 1 cell, the greedy policy goes DOWN from (0, 0).

    Steps 1-4 reach rows 2, 4, 6, 8: a mismatch at step 1 (error 1), one sample each. Step 5
    slides into the wall (cut short: no sample), then every step hits the wall. With
    ``n_dataset = 4`` the robot pauses after step 4; with 5, after the first step of episode 2.
    """
    world = build_world(OPEN)
    shielded = Variant("shielded", True, False, False)
    q = np.zeros((1, world.n_states, 4))
    q[0, :, 1] = 1000.0  # DOWN stays greedy despite the wall's -1
    slips = np.ones(3, np.int64)
    for n_dataset, t_robot, episode in ((4, 4, 0), (5, 11, 1)):
        state, prm = _single_robot(world, shielded, q.copy(), np.ones((1, 4), np.int64),
                                   n_dataset, 10)
        ep = kernel.Episodes.zeros(1, 3)
        paused = kernel.runtime_steps(world.lake.next_state, world.lake.reward, world.lake.flags,
                                      world.lake.cells_moved, world.safety, slips, prm, state, ep)
        assert paused == 1 and state.due[0]
        assert (state.t_robot[0], state.episode[0]) == (t_robot, episode)
        assert state.sample_fill[0] == n_dataset
        assert ep.retrainings[0].tolist() == [int(episode == 0), int(episode == 1), 0]
        # the samples: row input +1, observed +2; column input 0, observed 0
        assert (state.sample_u[0, :n_dataset].tolist() == [[1, 0]] * n_dataset)
        assert (state.sample_d[0, :n_dataset].tolist() == [[2, 0]] * n_dataset)


@settings(max_examples=20, deadline=None)
@given(
    map_seed=st.integers(0, 10_000),
    slip=st.integers(0, 3),
    ff=st.booleans(),
    adaptive=st.booleans(),
    q_seed=st.integers(0, 10_000),
)
def test_with_a_correct_model_a_shielded_robot_never_enters_a_hole(map_seed, slip, ff, adaptive,
                                                                   q_seed):
    """Any valid map and slip; arbitrary proposals (a random Q-table, adaptive exploration's
    random actions): a hole is reached only through an infeasible step (no safe action)."""
    world = build_world(generate(12, 0.2, map_seed))
    variant = Variant("v", True, ff and True, adaptive)
    q = np.random.default_rng(q_seed).normal(size=(1, world.n_states, 4))
    state, prm = _single_robot(world, variant, q, np.full((1, 4), 1 + slip, np.int64),
                               10**9, 60)
    n_ep = 30
    ep = kernel.Episodes.zeros(1, n_ep)
    kernel.runtime_steps(world.lake.next_state, world.lake.reward, world.lake.flags,
                         world.lake.cells_moved, world.safety, np.full(n_ep, slip, np.int64), prm,
                         state, ep)
    fell = ep.outcome[0] == HOLE
    assert np.all(ep.infeasible[0][fell] > 0)
    assert ep.steps[0].sum() > 0


def test_after_retraining_the_model_predicts_the_new_slip(make_cfg):
    """A shielded robot meets slip 2 (3 cells per action): once retrained, its model predicts 3
    cells for the actions it has taken, and the shield checks 3-cell paths from then on."""
    from ffrepro.drivers.pretraining import PretrainSettings, pretrain
    from ffrepro.drivers.runtime import adapt
    from ffrepro.envs.maps import load_map

    cfg = make_cfg("env=lake12", "agent=shielded", "model.n_dataset=150",
                   "model.given_model_samples=300", "curriculum.n_e=20", "curriculum.tasks=30",
                   "curriculum.episodes_after=100")
    world = build_world(load_map("lake12"))
    seeds = np.random.SeedSequence(3).spawn(2)
    prm = kernel.Params.from_config(cfg)
    settings = PretrainSettings.from_config(cfg.curriculum, cfg.model, cfg.qlearning)
    pre = pretrain(world, settings, prm, cfg.model, seeds)
    slips = np.full(150, 2)
    result = adapt(world, pre, [Variant("shielded", True, False, False)], slips, prm, cfg.model,
                   20, seeds)
    assert (result.episodes.retrainings.sum(axis=-1) >= 1).all()
    for t in range(2):  # DOWN and RIGHT lead to the goal: the robot has taken both
        assert result.cells[0, t, 1] == 3 and result.cells[0, t, 2] == 3
