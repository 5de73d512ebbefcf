"""Runtime adaptation: every variant of every test meets the schedule (paper §8.2, Algorithm 1).

One robot per ``(test, variant)`` starts from the test's pretrained Q-table and given model. The
compiled loop (:func:`ffrepro.kernels.agent.runtime_steps`) runs the robots; when a robot's model
is due (``n_dataset`` samples since a mismatch, or with ``model.retrain_rule=timer`` a mismatch
``n_dataset`` steps after the last retraining: Algorithm 1, lines 6-8) it pauses, and all paused
robots' models are retrained together (warm start) before the loop goes on.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numba
import numpy as np

from ffrepro.agents.fear_field import new_width_memory
from ffrepro.agents.shield import predicted_cells
from ffrepro.agents.variants import Variant
from ffrepro.drivers.model_training import fit
from ffrepro.drivers.pretraining import RUNTIME_STREAM, Pretrained
from ffrepro.envs.world import World
from ffrepro.kernels import agent as kernel
from ffrepro.rng import lane_seed


@dataclass
class RuntimeResult:
    """Per-episode records with lanes as ``(variant, test)``: arrays ``(V, T, episodes)``."""

    variants: list[str]
    episodes: kernel.Episodes  # each array reshaped to (V, T, n_episodes[, 2])
    q: np.ndarray | None  # (V, T, S, 4) final Q-tables (not stored unless store.keep_q_tables)
    cells: np.ndarray  # (V, T, 4) cells each action is predicted to move by the final models
    retraining_rounds: int
    loop_call_seconds: np.ndarray  # time in each call of the compiled loop (rounds + 1 calls)
    retraining_seconds: float  # in batched model fits
    trace: np.ndarray | None = None  # (V, T, steps, 7) every step, with adapt(..., trace=True)

    @property
    def loop_seconds(self) -> float:
        return float(self.loop_call_seconds.sum())

    def to_arrays(self, q_tables: bool = False) -> dict[str, np.ndarray]:
        """The arrays the store keeps; the final Q-tables (no stage reads them) with
        ``q_tables``."""
        return {
            "variants": np.array(self.variants),
            **{f"episodes.{k}": v for k, v in self.episodes._asdict().items()},
            "cells": self.cells,
            "timing": np.array([self.retraining_rounds, self.retraining_seconds]),
            "loop_call_seconds": self.loop_call_seconds,
        } | ({"q": self.q} if q_tables else {})

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> RuntimeResult:
        episodes = kernel.Episodes(*(arrays[f"episodes.{k}"] for k in kernel.Episodes._fields))
        rounds, fit_s = arrays["timing"]
        return cls([str(v) for v in arrays["variants"]], episodes, arrays.get("q"), arrays["cells"],
                   int(rounds), arrays["loop_call_seconds"], float(fit_s))


def new_runtime_state(
    tabs,
    q: np.ndarray,
    cells: np.ndarray,
    variants: list[Variant],
    n_tests: int,
    k_b: int,
    buffer_size: int,
    rng: np.ndarray,
    trace_steps: int = 0,
    path_check: bool = True,
) -> kernel.Runtime:
    """The robots' state at the start of runtime; with ``trace_steps`` > 0 each lane records up
    to that many steps (:data:`ffrepro.kernels.agent.TRACE_FIELDS`, Fig. 9). ``path_check``:
    the shield's check (``Params.path_check``)."""
    n_lanes = q.shape[0]
    n_states = q.shape[1]

    def flags(name):
        return np.repeat([getattr(v, name) for v in variants], n_tests).astype(bool)

    def zeros(*shape, dtype=np.int64):
        return np.zeros(shape, dtype)

    state = kernel.Runtime(
        q=q,
        cells=cells,
        shield_mask=zeros(n_lanes, n_states, dtype=np.uint8),
        ff_mask=zeros(n_lanes, n_states, dtype=np.uint8),
        ff_stamp=zeros(n_lanes, n_states),
        ff_version=zeros(n_lanes),
        use_shield=flags("shield"),
        use_ff=flags("fear_field"),
        use_adaptive=flags("adaptive_exploration"),
        pos=zeros(n_lanes),
        t_episode=zeros(n_lanes),
        episode=zeros(n_lanes),
        t_robot=zeros(n_lanes),
        epsilon=zeros(n_lanes, dtype=np.float64),
        widths_seen=new_width_memory(n_lanes),
        widths=zeros(n_lanes, 2),
        sample_u=zeros(n_lanes, buffer_size, 2, dtype=np.int8),
        sample_d=zeros(n_lanes, buffer_size, 2, dtype=np.int16),
        sample_fill=zeros(n_lanes),
        sample_head=zeros(n_lanes),
        armed=zeros(n_lanes, dtype=bool),
        since_mismatch=zeros(n_lanes),
        due=zeros(n_lanes, dtype=bool),
        visit_buffer=zeros(n_lanes, k_b),
        visit_fill=zeros(n_lanes),
        visit_head=zeros(n_lanes),
        visit_counts=zeros(n_lanes, n_states, dtype=np.int32),  # at most k_b
        visit_looping=zeros(n_lanes),
        rng=rng,
        trace=zeros(n_lanes, trace_steps, len(kernel.TRACE_FIELDS)),
        trace_fill=zeros(n_lanes),
    )
    for lane in range(n_lanes):
        kernel.refresh_masks(tabs, state, lane, path_check)
    return state


def retrained(tabs, state: kernel.Runtime, lanes: np.ndarray, cells: np.ndarray,
              reset_widths: bool, path_check: bool = True) -> None:
    """The paused ``lanes`` got new models predicting ``cells`` (one row per lane): they go on
    from the next step. With ``reset_widths`` (``fear_field.reset_on_retrain``) both Fear Field
    widths drop to 0 and the window forgets its past errors, so they regrow only from new
    mismatches (the text around Eq. 8: "null (as happens when the model is being updated)")."""
    state.cells[lanes] = cells
    if reset_widths:
        state.widths[lanes] = 0
        state.widths_seen[lanes] = new_width_memory(len(lanes))
    for lane in lanes:
        kernel.refresh_masks(tabs, state, lane, path_check)  # new predictions: new checks
    state.due[lanes] = False
    state.armed[lanes] = False
    state.since_mismatch[lanes] = 0


def adapt(
    world: World,
    pretrained: Pretrained,
    variants: list[Variant],
    slips: np.ndarray,
    prm: kernel.Params,
    model_cfg,
    k_b: int,
    test_seeds: list[np.random.SeedSequence],
    on_round=None,
    tests: list[int] | None = None,
    trace: bool = False,
) -> RuntimeResult:
    """Run all ``variants`` x tests through the per-episode slip levels ``slips``.

    Every variant of a test uses the same random stream (common random numbers), so differences
    between variants come from the method, not from luck. ``on_round(episodes_done)`` is called
    after every retraining round (progress reporting). ``tests``: the test indices to run (into
    ``pretrained`` and ``test_seeds``; default all). With ``trace``, every step is recorded
    (``RuntimeResult.trace``, rows of :data:`ffrepro.kernels.agent.TRACE_FIELDS`).
    """
    tests = np.arange(pretrained.q.shape[0]) if tests is None else np.asarray(tests)
    n_tests = len(tests)
    n_var = len(variants)
    n_lanes = n_var * n_tests
    test_of_lane = np.tile(tests, n_var)
    models = pretrained.models(model_cfg, test_of_lane)
    cells = np.stack([predicted_cells(t) for t in models.displacement_table()])
    runtime_rng = [lane_seed(s, RUNTIME_STREAM) for s in test_seeds]
    state = new_runtime_state(
        world.safety,
        pretrained.q[test_of_lane].copy(),
        cells,
        variants,
        n_tests,
        k_b,
        model_cfg.buffer_size,
        np.array(runtime_rng, np.uint64)[test_of_lane],
        len(slips) * prm.max_episode_steps if trace else 0,
        prm.path_check,
    )
    ep = kernel.Episodes.zeros(n_lanes, len(slips))
    lake = world.lake
    slips = slips.astype(np.int64)
    rounds, call_seconds, fit_seconds = 0, [], 0.0
    while True:
        start = time.perf_counter()
        with numba.parallel_chunksize(1):  # lanes differ in length: one at a time
            paused = kernel.runtime_steps(
                lake.next_state, lake.reward, lake.flags, lake.cells_moved, world.safety, slips,
                prm, state, ep,
            )  # fmt: skip
        call_seconds.append(time.perf_counter() - start)
        if not paused:
            break
        start = time.perf_counter()
        due = np.flatnonzero(state.due)
        # the FIFO in chronological order (the ring starts at head once it is full)
        size = state.sample_u.shape[1]
        order = (state.sample_head[due, None] + np.arange(size)) % size
        order = np.where(state.sample_fill[due, None] < size, np.arange(size), order)
        rows = due[:, None]
        fit(
            models, due, state.sample_u[rows, order], state.sample_d[rows, order],
            state.sample_fill[due],
        )  # fmt: skip
        cells = np.stack([predicted_cells(t) for t in models.displacement_table(due)])
        retrained(world.safety, state, due, cells, prm.reset_on_retrain, prm.path_check)
        fit_seconds += time.perf_counter() - start
        rounds += 1
        if on_round:
            on_round(int(state.episode.sum()))

    def by_variant(a):
        return a.reshape(n_var, n_tests, *a.shape[1:])

    return RuntimeResult(
        [v.name for v in variants],
        kernel.Episodes(*(by_variant(a) for a in ep)),
        by_variant(state.q),
        by_variant(state.cells),
        rounds,
        np.array(call_seconds),
        fit_seconds,
        by_variant(state.trace[:, : state.trace_fill.max()]) if trace else None,
    )
