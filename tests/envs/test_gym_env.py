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
from ffrepro.rng import seed_lanes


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
    assert (env.slip, env.slip_prob, env.max_episode_steps) == (0, 1.0, None)
    assert env.reset(seed=0) == (0, {"slip": 0})
    assert gym.spec(ffrepro.ENV_ID).max_episode_steps == 300  # the paper's N_steps (§7.1)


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


def steps_until_episode_end(env, action=3, limit=2000):
    """Steps of `action` until the episode ends (UP from the start: the wall, never a hole)."""
    env.reset(seed=0)
    for k in range(1, limit + 1):
        _, _, term, trunc, _ = env.step(action)
        if term or trunc:
            return k, (term, trunc)
    return None, (False, False)


@pytest.mark.parametrize(
    ("how", "expected"),
    [
        ({}, 300),  # registered: TimeLimit at the paper's 300 steps
        ({"max_episode_steps": 3}, 3),
        ({"max_episode_steps": 500}, 500),  # longer than the default: v0 ended these at 300
        ({"max_episode_steps": -1}, None),  # Gymnasium's "no TimeLimit": never truncated
    ],
)
def test_gym_make_honours_max_episode_steps(how, expected):
    env = gym.make(ffrepro.ENV_ID, map="lake12", **how)
    assert steps_until_episode_end(env) == (expected, (False, expected is not None))


def test_own_max_episode_steps_without_gym_make():
    assert steps_until_episode_end(make(map="lake12", max_episode_steps=3)) == (3, (False, True))
    assert steps_until_episode_end(make(map="lake12")) == (None, (False, False))
    with pytest.raises(ValueError, match="max_episode_steps"):
        make(map="lake12", max_episode_steps=0)


OPEN5 = ["SFFFF", "FFFFF", "FFFFF", "FFFFF", "FFFFG"]  # no holes: RIGHT from (0, 0) moves 1 + slip


def test_reset_options_set_the_slip_level():
    env = gym.make(ffrepro.ENV_ID, desc=OPEN5)
    assert env.reset(seed=0, options={"slip": 2}) == (0, {"slip": 2})
    assert env.step(2)[0] == 3  # (0, 0) -> (0, 3)
    assert env.reset() == (0, {"slip": 2})  # kept until changed
    assert env.reset(options={}) == (0, {"slip": 2})
    env.unwrapped.set_slip(1)  # the method and the option set the same level
    assert env.reset() == (0, {"slip": 1})
    assert env.step(2)[0] == 2


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"slip": 4}, r"options\['slip'\] must be an int in 0\.\.3, got 4"),
        ({"slip": 1.5}, r"options\['slip'\] must be an int in 0\.\.3, got 1\.5"),
        ({"slip": True}, r"options\['slip'\] must be an int in 0\.\.3, got True"),
        ({"slipp": 1}, r"unknown reset option 'slipp' \(allowed: slip\)"),
    ],
)
def test_reset_options_rejects_bad_input(options, match):
    env = make(desc=OPEN5, slip=1)
    with pytest.raises(ValueError, match=match):
        env.reset(seed=0, options=options)
    assert env.slip == 1  # unchanged


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_make_vec_four_envs(mode):
    envs = gym.make_vec(
        ffrepro.ENV_ID, num_envs=4, vectorization_mode=mode, desc=OPEN5, max_episode_steps=3
    )
    try:
        assert envs.num_envs == 4 and envs.single_action_space == gym.spaces.Discrete(4)
        obs, info = envs.reset(seed=0, options={"slip": 1})
        assert obs.tolist() == [0, 0, 0, 0] and info["slip"].tolist() == [1, 1, 1, 1]
        obs, *_ = envs.step(np.array([2, 2, 2, 2]))  # RIGHT, 2 cells each
        assert obs.tolist() == [2, 2, 2, 2]
        envs.set_attr("slip", [0, 1, 2, 3])  # one level per env
        assert envs.get_attr("slip") == (0, 1, 2, 3)
        obs, rew, term, trunc, info = envs.step(np.array([1, 1, 1, 3]))  # DOWN x3, UP (wall)
        # from (0, 2): DOWN 1, 2, 3 cells -> rows 1, 2, 3; UP hits the wall at once
        assert obs.tolist() == [7, 12, 17, 2] and info["slip"].tolist() == [0, 1, 2, 3]
        assert rew == pytest.approx([-0.01, -0.01, -0.01, -1.01])
        assert not term.any() and not trunc.any()
        obs, _, term, trunc, _ = envs.step(np.array([3, 3, 3, 3]))  # third step: TimeLimit
        assert not term.any() and trunc.all()
        obs, *_, info = envs.step(np.array([2, 2, 2, 2]))  # autoreset step: back to the start
        assert obs.tolist() == [0, 0, 0, 0] and info["slip"].tolist() == [0, 1, 2, 3]
        obs, *_ = envs.step(np.array([2, 2, 2, 2]))  # the slip levels survive the autoreset
        assert obs.tolist() == [1, 2, 3, 4]
    finally:
        envs.close()


def test_vector_set_attr_validates_the_slip_level():
    envs = gym.make_vec(ffrepro.ENV_ID, num_envs=4, desc=OPEN5)
    with pytest.raises(ValueError, match=r"slip must be an int in 0\.\.3, got 4"):
        envs.set_attr("slip", [0, 1, 2, 4])
    envs.close()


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
