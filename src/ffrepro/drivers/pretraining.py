"""Pretraining: shielded, vectorised Q-learning on the non-slippery lake (§7, §8.1; method §8).

With curriculum (Eq. 12) the starts move away from the goal task by task, epsilon 0.1; without it
every episode starts at ``(0, 0)`` with epsilon 0.6 decaying by 1.2e-4 per episode and a dense
reward. The shield uses the given model ``M`` (Algorithm 1, line 1), fitted here on nominal data.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numba
import numpy as np

from ffrepro.agents.curriculum import task_starts
from ffrepro.agents.dynamics_model import DynamicsModels
from ffrepro.agents.shield import predicted_cells, shield_masks
from ffrepro.drivers.model_training import fit
from ffrepro.envs.lake import ACTION_DELTAS, GOAL, dense_reward_table
from ffrepro.envs.world import World
from ffrepro.kernels import agent as kernel
from ffrepro.rng import child, lane_seed

# Random streams derived from each test's seed (ffrepro.rng.child).
MODEL_STREAM, DATA_STREAM, PRETRAIN_STREAM, RUNTIME_STREAM, GREEDY_STREAM = range(5)


@dataclass(frozen=True)
class PretrainSettings:
    curriculum: bool
    episodes: int  # in all (curriculum: n_e * tasks + episodes_after)
    n_e: int
    tasks: int
    epsilon: float
    epsilon_decay: float
    dense_reward: str  # none | potential | eq15
    dense_scale: float
    num_envs: int
    q_init: float
    given_model_samples: int

    @classmethod
    def from_config(cls, curriculum, model, qlearning) -> PretrainSettings:
        on = bool(curriculum.enabled)
        return cls(
            curriculum=on,
            episodes=(curriculum.n_e * curriculum.tasks + curriculum.episodes_after)
            if on
            else curriculum.episodes,
            n_e=curriculum.n_e if on else 0,
            tasks=curriculum.tasks if on else 1,
            epsilon=curriculum.epsilon,
            epsilon_decay=curriculum.epsilon_decay,
            dense_reward=curriculum.dense_reward,
            dense_scale=curriculum.get("dense_scale", 0.01),
            num_envs=qlearning.num_envs,
            q_init=qlearning.q_init,
            given_model_samples=model.given_model_samples,
        )


@dataclass
class Pretrained:
    """Per test: Q-table, model weights, visit counts, per-episode records, greedy outcome."""

    q: np.ndarray | None  # (T, S, 4); None: stored without (Fig. 8's extra forms)
    model_state: dict
    visits: np.ndarray  # (T, S)
    reward: np.ndarray  # (T, episodes)
    steps: np.ndarray
    outcome: np.ndarray
    greedy_outcome: np.ndarray  # (T,) TIMEOUT / GOAL / HOLE
    loop_call_seconds: np.ndarray  # time in each call of the compiled loop

    @property
    def loop_seconds(self) -> float:
        return float(self.loop_call_seconds.sum())

    @property
    def greedy_success(self) -> float:
        return float(np.mean(self.greedy_outcome == GOAL))

    def models(self, model_cfg, tests) -> DynamicsModels:
        """The pretrained dynamics models of ``tests`` (test indices, repeats allowed)."""
        tests = np.asarray(tests)
        n_tests = self.visits.shape[0]
        models = DynamicsModels.from_config(np.zeros(len(tests), np.int64), model_cfg)
        models.load_state_dict({k: v[tests] if np.ndim(v) and len(v) == n_tests else v
                                for k, v in self.model_state.items()})  # fmt: skip
        return models

    def to_arrays(self, q_table: bool = True) -> dict[str, np.ndarray]:
        """The arrays the store keeps; without ``q_table`` all but the Q-tables."""
        arrays = {k: getattr(self, k) for k in ARRAYS} | ({"q": self.q} if q_table else {})
        return arrays | {f"model.{k}": np.asarray(v) for k, v in self.model_state.items()}

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> Pretrained:
        model = {k[6:]: v for k, v in arrays.items() if k.startswith("model.")}
        return cls(**{k: arrays[k] for k in ARRAYS}, q=arrays.get("q"), model_state=model)


ARRAYS = ("visits", "reward", "steps", "outcome", "greedy_outcome", "loop_call_seconds")


def nominal_samples(world: World, n: int, rng: np.random.Generator,
                    keep_cut_short: bool = False) -> tuple[np.ndarray, ...]:
    """``n`` model samples of the non-slippery lake: random actions from random frozen cells,
    motions cut short (wall, hole, goal) left out unless ``keep_cut_short`` (method §3). Returns
    the actions' unit vectors and the displacements (rows). Each candidate draws its cell, then
    its action, one number at a time (the stream of the committed results)."""
    frozen = np.flatnonzero(~world.holes.ravel())[:-1]  # the goal is last
    n_frozen, cut_short = len(frozen), world.lake.flags[0]
    picked = []
    while len(picked) < n:
        s, a = int(frozen[rng.integers(n_frozen)]), int(rng.integers(4))
        if keep_cut_short or not cut_short[s, a]:
            picked.append((s, a))
    s, a = np.array(picked, np.int64).reshape(-1, 2).T
    s2, w = world.lake.next_state[0, s, a], world.lake.width
    return ACTION_DELTAS[a], np.stack([s2 // w - s // w, s2 % w - s % w], axis=1)


def fit_given_models(world: World, seeds: list[np.random.SeedSequence], model_cfg, n_samples):
    """One model per test, fitted together on its own nominal data (Algorithm 1, line 1)."""
    n = len(seeds)
    models = DynamicsModels.from_config(
        [int(child(s, MODEL_STREAM).generate_state(1)[0]) for s in seeds], model_cfg
    )
    keep = bool(model_cfg.keep_cut_short)
    data = [
        nominal_samples(world, n_samples, np.random.default_rng(child(s, DATA_STREAM)), keep)
        for s in seeds
    ]
    inputs = np.stack([u for u, _ in data])
    targets = np.stack([d for _, d in data])
    fit(models, np.arange(n), inputs, targets, np.full(n, n_samples))
    return models


def pretrain(
    world: World,
    settings: PretrainSettings,
    prm: kernel.Params,
    model_cfg,
    test_seeds: list[np.random.SeedSequence],
    on_chunk=None,
    chunk_steps: int = 20_000,
) -> Pretrained:
    """Pretrain one Q-table per test.

    ``on_chunk(episodes_done)`` (over all tests) is called after every call of the compiled loop,
    which runs at most ``chunk_steps`` steps per lane (progress reporting; the results do not
    depend on either)."""
    n_tests, n_states, n_envs = len(test_seeds), world.n_states, settings.num_envs
    models = fit_given_models(world, test_seeds, model_cfg, settings.given_model_samples)
    cells = np.stack([predicted_cells(t) for t in models.displacement_table()])
    before, after = dense_reward_table(
        settings.dense_reward, world.holes, world.goal, prm.gamma, settings.dense_scale
    )
    offsets, starts = task_starts(world.holes, world.lake, settings.tasks)
    state = kernel.PretrainingState(
        q=np.full((n_tests, n_states, 4), settings.q_init, np.float64),
        shield_mask=np.zeros((n_tests, n_states), np.uint8),
        pos=np.zeros((n_tests, n_envs), np.int64),
        t_episode=np.zeros((n_tests, n_envs), np.int64),
        episode_of=np.full((n_tests, n_envs), -1, np.int64),
        next_episode=np.zeros(n_tests, np.int64),
        visits=np.zeros((n_tests, n_states), np.int64),
        rng=np.array([lane_seed(s, PRETRAIN_STREAM) for s in test_seeds], np.uint64),
    )
    n_ep = settings.episodes
    reward = np.zeros((n_tests, n_ep))
    steps = np.zeros((n_tests, n_ep), np.int64)
    outcome = np.zeros((n_tests, n_ep), np.int8)
    epsilon = np.zeros((n_tests, n_ep))
    for lane in range(n_tests):
        shield_masks(world.safety, cells[lane], state.shield_mask[lane], prm.path_check)
    lake = world.lake
    call_seconds = []
    while True:
        start = time.perf_counter()
        with numba.parallel_chunksize(1):  # lanes differ in length: one at a time
            unfinished = kernel.pretrain_steps(
                lake.next_state, lake.reward, lake.flags, before, after, prm, n_ep,
                offsets, starts, settings.n_e, settings.epsilon, settings.epsilon_decay,
                state, reward, steps, outcome, epsilon, chunk_steps,
            )  # fmt: skip
        call_seconds.append(time.perf_counter() - start)
        if not unfinished:
            break
        if on_chunk:
            on_chunk(int(np.minimum(state.next_episode - n_envs, n_ep).clip(0).sum()))
    greedy = kernel.greedy_rollouts(
        lake.next_state,
        lake.flags,
        state.q,
        state.shield_mask,
        prm.max_episode_steps,
        np.array([lane_seed(s, GREEDY_STREAM) for s in test_seeds], np.uint64),
    )
    return Pretrained(
        state.q, models.state_dict(), state.visits, reward, steps, outcome, greedy,
        np.array(call_seconds),
    )
