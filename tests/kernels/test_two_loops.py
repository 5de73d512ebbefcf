"""The runtime loop is compiled twice from one source (kernels.agent._compile_runtime_lane): with
the switches of LOOP_SWITCHES at their defaults as constants, and with them read from Params.
A reading off its default must run the second, and at the defaults the two must agree."""

import inspect
import re

import numpy as np
import pytest

from ffrepro.agents import adaptive_exploration as ae
from ffrepro.agents.variants import variants_from_config
from ffrepro.drivers.pretraining import PretrainSettings, pretrain
from ffrepro.drivers.runtime import adapt
from ffrepro.envs.maps import generate
from ffrepro.envs.world import build_world
from ffrepro.kernels import agent as kernel

PRM = kernel.Params(
    alpha=0.4, gamma=0.999, feedback_shield=-10.0, feedback_fear_field=-2.0, window=30,
    lambda_bar=0.0, safety_factor=1.0, n_loop=3, epsilon_adapt=0.1, n_dataset=40,
    slip_prob=0.7, shield_aware=True, max_episode_steps=60,
)  # fmt: skip


@pytest.mark.parametrize(
    "change, switched",
    [
        ({}, False),
        ({"runtime_epsilon": 0.0}, False),
        ({"runtime_epsilon": 0.05}, True),
        ({"explore_check": ae.CHECK_SHIELD}, True),
        ({"explore_check": ae.CHECK_NONE}, True),
        ({"width_rule": 1}, True),
        ({"width_rule": 2}, True),
        ({"runtime_buffer": True}, True),
        ({"retrain_timer": True}, True),
        ({"keep_cut_short": True}, True),
        # read outside the loop (drivers.runtime, refresh_masks, pretraining): the default loop
        ({"reset_on_retrain": True, "path_check": False, "averaged_updates": True}, False),
    ],
)
def test_a_reading_off_its_default_runs_the_switched_loop(change, switched):
    assert kernel.reads_switches(PRM._replace(**change)) is switched


def test_every_switch_the_loop_reads_is_one_of_the_loop_switches():
    """A switch read in the loop but missing from LOOP_SWITCHES would be ignored: the default loop
    would run with its default compiled in."""
    read = set(re.findall(r"\bprm\.(\w+)", inspect.getsource(kernel._compile_runtime_lane)))
    switches = read & set(kernel.Params._field_defaults)
    assert switches == set(kernel.LOOP_SWITCHES)


def test_the_two_loops_are_filed_apart_in_numbas_cache():
    """Filed together, two processes compiling both at once could leave one loop's key on the
    other's machine code (kernels.agent._named)."""
    pairs = [(kernel.runtime_steps_defaults, kernel.runtime_steps_switched),
             (kernel._runtime_lane_defaults, kernel._runtime_lane_switched)]  # fmt: skip
    for defaults, switched in pairs:
        assert defaults._cache._cache_file._index_path != switched._cache._cache_file._index_path


def test_at_the_defaults_both_loops_give_the_same_numbers(make_cfg, monkeypatch):
    """The switched loop run at the defaults gives every record and Q-table of the default loop
    (every variant, retrainings, slips that change)."""
    cfg = make_cfg(
        "curriculum=on", "curriculum.n_e=3", "curriculum.tasks=30", "curriculum.episodes_after=20",
        "model.epochs=3", "model.given_model_samples=60", "model.n_dataset=40",
        "fear_field.n_steps=30", "env.max_episode_steps=60", "qlearning.num_envs=3",
        "env.slip_prob=0.7",
    )  # fmt: skip
    prm = kernel.Params.from_config(cfg)
    assert not kernel.reads_switches(prm)
    world = build_world(generate(9, 0.15, 5))
    settings = PretrainSettings.from_config(cfg.curriculum, cfg.model, cfg.qlearning)
    seeds = np.random.SeedSequence(11).spawn(2)
    pre = pretrain(world, settings, prm, cfg.model, seeds)
    variants = variants_from_config(cfg.agent.variants)
    slips = np.repeat([0, 3, 0, 1, 2], 6)

    def run():
        return adapt(world, pre, variants, slips, prm, cfg.model, cfg.exploration.k_b, seeds)

    default = run()
    calls = []

    def switched_loop(*args):
        calls.append(1)
        return kernel.runtime_steps_switched(*args)

    monkeypatch.setattr(kernel, "runtime_steps_defaults", switched_loop)
    switched = run()
    assert calls  # (it ran)
    ep = default.episodes
    assert ep.retrainings.sum() > 0 and ep.ff_blocks.sum() > 0 and ep.explorations.sum() > 0
    for name, x, y in zip(ep._fields, ep, switched.episodes, strict=True):
        np.testing.assert_array_equal(x, y, err_msg=name)
    np.testing.assert_array_equal(default.q, switched.q)
