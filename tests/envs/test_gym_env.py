"""The Gymnasium face: registration, API, check_env, rendering, and agreement with the fast face."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from hypothesis import given, settings
from hypothesis import strategies as st

import ffrepro
from ffrepro.envs.gym_env import TimeVariantFrozenLakeEnv
from ffrepro.envs.lake import dense_reward_table, transition_tables
from ffrepro.envs.maps import generate
from ffrepro.kernels.lake import run_lanes
from ffrepro.kernels.rng import seed_lanes


def make(**kwargs):
    return TimeVariantFrozenLakeEnv(**kwargs)


def test_registered_on_import():
    env = gym.make(ffrepro.ENV_ID, map="lake12", slip=1)
    assert isinstance(env.unwrapped, TimeVariantFrozenLakeEnv) and env.unwrapped.slip == 1


def test_check_env_passes_without_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for kwargs in ({}, {"map": "lake12", "slip": 2, "slip_prob": 0.5, "dense_reward": True}):
            check_env(gym.make(ffrepro.ENV_ID, **kwargs).unwrapped)


def test_defaults_and_spaces():
    env = make()
    assert env.desc.shape == (100, 100) and env.desc[0, 0] == "S" and env.desc[-1, -1] == "G"
    assert env.observation_space.n == 10000 and env.action_space.n == 4
    assert (env.slip, env.slip_prob, env.max_episode_steps) == (0, 1.0, 300)
    assert env.reset(seed=0) == (0, {"slip": 0})


def test_step_info_and_set_slip():
    env = make(desc=["SFFFF", "FFFFF", "FFFFF", "FFFFF", "FFFFG"])
    env.reset(seed=0)
    env.set_slip(3)
    s, r, term, trunc, info = env.step(2)  # RIGHT 4 cells from (0,0): (0,4), no wall
    assert (s, r, term, trunc) == (4, pytest.approx(-0.01), False, False)
    assert info == {
        "hit_wall": False,
        "slip": 3,
        "cells_moved": 4,
        "unsafe": False,
        "goal": False,
        "shaping": 0.0,
    }
    s, r, *_, info = env.step(2)
    assert (s, info["hit_wall"], info["cells_moved"]) == (4, True, 0)
    assert r == pytest.approx(-1.01)
    with pytest.raises(ValueError, match="slip"):
        env.set_slip(4)


def test_hole_is_unsafe_and_terminates():
    env = make(desc=["SFFFFF", "FFFFFF", "FFFFFF", "FFFFHH", "FFFFFF", "FFFFFG"])
    env.reset(seed=0)
    env.set_slip(3)
    env.step(2)  # (0, 4)
    s, r, term, _, info = env.step(1)  # DOWN: (1,4), (2,4), (3,4) hole
    assert (s, term, info["unsafe"], info["cells_moved"]) == (22, True, True, 3)
    assert r == pytest.approx(-100.01)


def test_truncation_after_max_episode_steps():
    # the env's own keyword, and through gym.make (where Gymnasium's TimeLimit takes it)
    for env in (
        make(map="lake12", max_episode_steps=3),
        gym.make(ffrepro.ENV_ID, map="lake12", max_episode_steps=3),
    ):
        env.reset(seed=0)
        flags = [env.step(3)[2:4] for _ in range(3)]  # UP against the wall
        assert flags == [(False, False), (False, False), (False, True)]


def test_slip_prob_zero_equals_slip_zero():
    rng = np.random.default_rng(5)
    actions = rng.integers(0, 4, 200)
    a, b = make(map="lake12", slip=3, slip_prob=0.0), make(map="lake12", slip=0)
    for env in (a, b):
        env.reset(seed=1)
    for action in actions:
        out_a, out_b = a.step(action), b.step(action)
        assert out_a[:4] == out_b[:4]
        assert out_a[4] | {"slip": 0} == out_b[4]
        if out_a[2] or out_a[3]:
            a.reset()
            b.reset()


def test_stochastic_slip_moves_binomially_many_cells():
    env = make(desc=["S" + "F" * 10, "F" * 11, "F" * 10 + "G"], slip=3, slip_prob=0.5)
    env.reset(seed=3)
    moved = []
    for _ in range(2000):
        env.reset()
        moved.append(env.step(2)[4]["cells_moved"])
    counts = np.bincount(moved, minlength=5)[1:]
    expected = 2000 * np.array([1, 3, 3, 1]) / 8  # 1 + Binomial(3, 0.5)
    assert np.all(np.abs(counts - expected) < 5 * np.sqrt(expected))


def test_dense_reward_in_info_and_reward():
    env = make(desc=["SFFF", "FFFF", "FFFF", "FFFG"], dense_reward="eq15")
    env.reset(seed=0)
    _, r, *_, info = env.step(2)  # to (0,1), d = 5
    assert info["shaping"] == pytest.approx(0.2) and r == pytest.approx(0.19)


def test_render_modes():
    env = make(map="lake12", render_mode="ansi")
    env.reset(seed=0)
    env.step(2)
    text = env.render()
    assert "(RIGHT)" in text and text.splitlines()[1].startswith("S@")
    rgb = make(map="lake12", render_mode="rgb_array", cell_pixels=4)
    rgb.reset(seed=0)
    image = rgb.render()
    assert image.shape == (48, 48, 3) and image.dtype == np.uint8
    with pytest.raises(ValueError, match="render_mode"):
        make(map="lake12", render_mode="human")


def test_bad_arguments():
    with pytest.raises(ValueError, match="slip_prob"):
        make(map="lake12", slip_prob=1.5)
    with pytest.raises(ValueError, match="either desc or map"):
        make(desc=["SG"], map="lake12")


@settings(max_examples=15, deadline=None)
@given(
    size=st.integers(6, 12),
    map_seed=st.integers(0, 10_000),
    slip=st.integers(0, 3),
    dense=st.sampled_from(["none", "potential", "eq15"]),
    action_seed=st.integers(0, 10_000),
)
def test_both_faces_agree(size, map_seed, slip, dense, action_seed):
    """The compiled loop and the Gymnasium env give the same states, rewards and episode ends."""
    desc = generate(size, 0.15, map_seed)
    env = make(desc=desc, slip=slip, dense_reward=dense, max_episode_steps=25)
    tables = transition_tables(env.holes, env.goal)
    before, after = dense_reward_table(dense, env.holes, env.goal)
    actions = np.random.default_rng(action_seed).integers(0, 4, (1, 300)).astype(np.int64)
    states, rewards, terminated, truncated = run_lanes(
        tables.next_state,
        tables.reward,
        tables.flags,
        before,
        after,
        np.array([slip]),
        1.0,
        actions,
        25,
        seed_lanes(0, 1),
    )
    env.reset(seed=0)
    for k, action in enumerate(actions[0]):
        s, r, term, trunc, _ = env.step(action)
        assert (s, term, trunc) == (states[0, k], terminated[0, k], truncated[0, k])
        assert r == pytest.approx(rewards[0, k], abs=1e-12)
        if term or trunc:
            env.reset()
