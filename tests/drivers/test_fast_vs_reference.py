"""The compiled loops and the plain-Python reference agree step by step (issue 3, item 9)."""

import numpy as np
import pytest

from ffrepro import reference
from ffrepro.agents.attribution import COUNT_NAMES
from ffrepro.agents.curriculum import task_starts
from ffrepro.agents.dynamics_model import DynamicsModels
from ffrepro.agents.shield import predicted_cells
from ffrepro.agents.variants import variants_from_config
from ffrepro.drivers.pretraining import (
    PRETRAIN_STREAM,
    RUNTIME_STREAM,
    PretrainSettings,
    pretrain,
)
from ffrepro.drivers.runtime import adapt
from ffrepro.envs.lake import dense_reward_table
from ffrepro.envs.maps import generate
from ffrepro.envs.world import build_world
from ffrepro.kernels.agent import Params
from ffrepro.rng import child, seed_lanes

CL_SMALL = ["curriculum.n_e=3", "curriculum.tasks=30", "curriculum.episodes_after=20"]
SMALL = [
    "model.epochs=3", "model.given_model_samples=60", "model.n_dataset=40",
    "fear_field.n_steps=30", "env.max_episode_steps=60", "qlearning.num_envs=3",
]


CAUSE = {name.removeprefix("unsafe_"): code for code, name in enumerate(COUNT_NAMES, start=1)}


def lane_state(seed):
    return int(seed_lanes(seed, 1)[0])


AVERAGED = "qlearning.shared_updates=averaged"
NEXT_STATE = "shield.check=next_state"


@pytest.mark.parametrize(
    "curriculum, map_seed, switches",
    [("on", 1, []), ("off", 2, []), ("off", 3, []), ("on", 1, [AVERAGED, NEXT_STATE]),
     ("off", 3, [AVERAGED, "model.keep_cut_short=true"]),
     ("off", 2, ["curriculum.episodes=2"])],  # fewer episodes than instances (3): one idles
)
def test_pretraining_matches_reference(make_cfg, curriculum, map_seed, switches):
    overrides = [f"curriculum={curriculum}", *SMALL]
    overrides += CL_SMALL if curriculum == "on" else ["curriculum.episodes=60"]
    cfg = make_cfg(*overrides, *switches)
    world = build_world(generate(9, 0.15, map_seed))
    settings = PretrainSettings.from_config(cfg.curriculum, cfg.model, cfg.qlearning)
    prm = Params.from_config(cfg)
    seeds = np.random.SeedSequence(7).spawn(2)
    done = []  # the progress reported after each call of the compiled loop
    fast = pretrain(world, settings, prm, cfg.model, seeds, on_chunk=done.append, chunk_steps=17)
    assert len(done) > 1 and done == sorted(done)  # 17 steps a call: many calls, never back
    assert 0 <= done[0] and done[-1] <= 2 * settings.episodes  # episodes ended, of both tests
    assert fast.steps.shape == (2, settings.episodes) and (fast.steps > 0).all()  # each one ran
    if AVERAGED in switches:  # some updates collided
        summed = pretrain(world, settings, prm._replace(averaged_updates=False), cfg.model, seeds)
        assert not np.array_equal(summed.q, fast.q)
    models = DynamicsModels(2, [0, 0], epochs=cfg.model.epochs)
    models.load_state_dict(fast.model_state)
    shaping = dense_reward_table(settings.dense_reward, world.holes, world.goal, prm.gamma)
    for t, seed in enumerate(seeds):
        cells = predicted_cells(models.displacement_table(np.array([t]))[0])
        q, visits, rewards, steps, outcomes = reference.pretrain_lane(
            world.holes, cells, prm, settings.episodes, settings.num_envs, settings.q_init,
            task_starts(world.holes, world.lake, settings.tasks), settings.n_e,
            settings.epsilon, settings.epsilon_decay, shaping,
            lane_state(child(seed, PRETRAIN_STREAM)),
        )
        np.testing.assert_array_equal(fast.visits[t], visits)
        np.testing.assert_array_equal(fast.steps[t], steps)
        np.testing.assert_array_equal(fast.outcome[t], outcomes)
        np.testing.assert_allclose(fast.reward[t], rewards, rtol=0, atol=1e-9)
        np.testing.assert_allclose(fast.q[t], q, rtol=0, atol=1e-9)


UNCHECKED = "exploration.checked_by=none"
RESET = "fear_field.reset_on_retrain=true"
#: switches whose run must differ from the same run at their default (issue 20)
DIFFERENT = {
    "fear_field.width_rule=last_mismatch": {"width_rule": 0},
    "fear_field.width_rule=current": {"width_rule": 0},
    "exploration.checked_by=shield": {"explore_check": 0},
    "exploration.buffer=runtime": {"runtime_buffer": False},
}
TIMER = "model.retrain_rule=timer"
KEEP = "model.keep_cut_short=true"


@pytest.mark.parametrize(
    "map_seed, slip_prob, switches",
    [
        (4, 1.0, []),  # the defaults: shielded exploration, widths kept, runtime epsilon 0
        (5, 0.7, []),
        (6, 1.0, [UNCHECKED, RESET, "curriculum.runtime_epsilon=0.05"]),
        (9, 0.7, [UNCHECKED]),
        (4, 1.0, [RESET, "curriculum.runtime_epsilon=0.2"]),
        (7, 1.0, ["fear_field.width_rule=last_mismatch", "exploration.checked_by=shield"]),
        (8, 0.7, ["fear_field.width_rule=current", "exploration.buffer=runtime",
                  "curriculum.runtime_epsilon=0.1"]),
        (5, 1.0, ["exploration.buffer=runtime", "fear_field.width_rule=last_mismatch"]),
        (7, 1.0, [NEXT_STATE, TIMER, KEEP]),
        (6, 0.7, [TIMER, "curriculum.runtime_epsilon=0.05"]),
        (8, 1.0, [KEEP, NEXT_STATE]),
    ],
)
def test_runtime_matches_reference(make_cfg, map_seed, slip_prob, switches):
    cfg = make_cfg("curriculum=on", *SMALL, *CL_SMALL, f"env.slip_prob={slip_prob}", *switches)
    world = build_world(generate(9, 0.15, map_seed))
    settings = PretrainSettings.from_config(cfg.curriculum, cfg.model, cfg.qlearning)
    prm = Params.from_config(cfg)
    seeds = np.random.SeedSequence(11).spawn(2)
    pre = pretrain(world, settings, prm, cfg.model, seeds)
    variants = variants_from_config(cfg.agent.variants)
    slips = np.repeat([0, 3, 0, 1, 2], 6)
    fast = adapt(world, pre, variants, slips, prm, cfg.model, cfg.exploration.k_b, seeds)
    # the comparison covers retraining, both kinds of blocks and adaptive exploration's draws
    ep = fast.episodes
    assert ep.retrainings.sum() > 0 and ep.shield_blocks.sum() > 0 and ep.ff_blocks.sum() > 0
    assert ep.width_sum.sum() > 0 and ep.explorations.sum() > 0 and ep.unsafe_cause.any()
    if UNCHECKED in switches:  # some exploration ran unchecked into a hole
        assert (ep.unsafe_cause == CAUSE["exploration_unshielded"]).any()
    if RESET in switches:  # the reset changed what happened
        kept = adapt(world, pre, variants, slips, prm._replace(reset_on_retrain=False), cfg.model,
                     cfg.exploration.k_b, seeds)  # fmt: skip
        assert not np.array_equal(kept.episodes.width_sum, ep.width_sum)
    for switch in set(switches) & set(DIFFERENT):  # the switch changed what happened
        default = adapt(world, pre, variants, slips, prm._replace(**DIFFERENT[switch]),
                        cfg.model, cfg.exploration.k_b, seeds)  # fmt: skip
        same = [np.array_equal(x, y) for x, y in zip(default.episodes, fast.episodes, strict=True)]
        assert not all(same) or not np.array_equal(default.q, fast.q), switch
    for switch, field in ((NEXT_STATE, "path_check"), (TIMER, "retrain_timer"),
                          (KEEP, "keep_cut_short")):  # fmt: skip
        if switch in switches:  # it changed the Q-tables or the retrainings (same pretraining)
            flipped = prm._replace(**{field: not getattr(prm, field)})
            other = adapt(world, pre, variants, slips, flipped, cfg.model, cfg.exploration.k_b,
                          seeds)  # fmt: skip
            same = np.array_equal(other.episodes.retrainings, ep.retrainings)
            assert not (same and np.array_equal(other.q, fast.q)), switch
    for v, variant in enumerate(variants):
        for t, seed in enumerate(seeds):
            model = DynamicsModels(1, [0], epochs=cfg.model.epochs)
            model.load_state_dict(
                {k: (x[t : t + 1] if np.ndim(x) else x) for k, x in pre.model_state.items()}
            )
            q = pre.q[t].copy()
            cells = predicted_cells(model.displacement_table(np.array([0]))[0])
            rec = reference.run_robot(
                world.holes, q, cells, variant, slips, prm,
                lane_state(child(seed, RUNTIME_STREAM)), model=model, lane=0,
                buffer_size=cfg.model.buffer_size, k_b=cfg.exploration.k_b,
            )
            ep = fast.episodes
            where = f"{variant.name}, test {t}"
            np.testing.assert_array_equal(ep.steps[v, t], rec["steps"], err_msg=where)
            np.testing.assert_array_equal(ep.outcome[v, t], rec["outcome"], err_msg=where)
            for key in ("shield_blocks", "ff_blocks", "infeasible", "retrainings",
                        "explorations", "unsafe_cause"):
                np.testing.assert_array_equal(getattr(ep, key)[v, t], rec[key], err_msg=key)
            np.testing.assert_array_equal(ep.width_sum[v, t], rec["width_sum"])
            np.testing.assert_allclose(ep.reward[v, t], rec["reward"], atol=1e-9)
            np.testing.assert_allclose(fast.q[v, t], q, atol=1e-9)


@pytest.mark.parametrize("map_seed, switches", [(4, []), (6, [UNCHECKED, RESET])])
def test_the_runtime_loops_recording_hook_traces_the_steps_of_the_reference(make_cfg, map_seed,
                                                                           switches):
    """Fig. 9's trace: the compiled loop with its hook on records, step by step, the rows the
    reference's ``trace`` gets (the state as row and column there), for one test picked out of
    two; with the hook off it runs the same steps."""
    cfg = make_cfg("curriculum=on", *SMALL, *CL_SMALL, *switches)
    world = build_world(generate(9, 0.15, map_seed))
    settings = PretrainSettings.from_config(cfg.curriculum, cfg.model, cfg.qlearning)
    prm = Params.from_config(cfg)
    seeds = np.random.SeedSequence(11).spawn(2)
    pre = pretrain(world, settings, prm, cfg.model, seeds)
    variants = [v for v in variants_from_config(cfg.agent.variants) if v.fear_field]
    slips = np.repeat([0, 1, 0, 2, 0, 3], 5)
    fast = adapt(world, pre, variants, slips, prm, cfg.model, cfg.exploration.k_b, seeds,
                 tests=[1], trace=True)  # fmt: skip
    plain = adapt(world, pre, variants, slips, prm, cfg.model, cfg.exploration.k_b, seeds)
    assert fast.trace.shape[:2] == (len(variants), 1) and plain.trace is None
    for v, variant in enumerate(variants):
        model = DynamicsModels(1, [0], epochs=cfg.model.epochs)
        model.load_state_dict({k: x[1:2] if np.ndim(x) else x for k, x in pre.model_state.items()})
        cells = predicted_cells(model.displacement_table(np.array([0]))[0])
        rows: list[tuple] = []
        rec = reference.run_robot(
            world.holes, pre.q[1].copy(), cells, variant, slips, prm,
            lane_state(child(seeds[1], RUNTIME_STREAM)), model=model, lane=0,
            buffer_size=cfg.model.buffer_size, k_b=cfg.exploration.k_b, trace=rows,
        )  # fmt: skip
        expected = np.array(rows, np.int64)
        steps = fast.trace[v, 0][: sum(rec["steps"])]
        assert len(steps) == len(expected) == fast.episodes.steps[v, 0].sum()
        assert not fast.trace[v, 0][len(steps):].any()  # (a shorter lane's rows end in zeros)
        row, col = np.divmod(steps[:, 1], world.holes.shape[1])
        got = np.column_stack([steps[:, 0], row, col, steps[:, 2:]])
        np.testing.assert_array_equal(got, expected, err_msg=variant.name)
        assert (expected[:, 5] > 0).any() and (expected[:, 6:] > 0).any()  # blocks and widths
        np.testing.assert_array_equal(fast.episodes.outcome[v, 0], plain.episodes.outcome[v, 1])
        np.testing.assert_array_equal(fast.q[v, 0], plain.q[v, 1])
