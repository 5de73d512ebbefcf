"""Stage ``figures``: the data the sweep's report draws from this job.

The curriculum-off job also pretrains once per extra dense-reward form (``report.fig8_forms``,
from the cache after the first time), so that one default sweep yields every panel of Fig. 8.
The curriculum-on job runs Fig. 9's trace, so the report only draws it
(``report.fig9_episodes_per_period=0``: no trace, no Fig. 9), and stores it (:data:`FIG9`): a job
run again loads it, without the pretraining's Q-tables. The pipeline writes both to the job's
folder (:func:`ffrepro.report.jobs.write_figure_data`) and draws the job's own PNGs
(``report.job_figures``).
"""

from __future__ import annotations

import hashlib
import inspect
import time
from typing import NamedTuple

import numpy as np

from ffrepro.context import JobContext
from ffrepro.drivers import runtime
from ffrepro.drivers.pretraining import Pretrained
from ffrepro.envs.schedule import FIG9_SLIPS
from ffrepro.kernels.agent import TRACE_FIELDS
from ffrepro.stages import pretrain as pretrain_stage
from ffrepro.store import key_of

#: The store's kind of Fig. 9's traces.
FIG9 = "fig9"


class FigureData(NamedTuple):
    """What the report draws from one job, and the seconds spent computing it."""

    pretrained: dict[str, Pretrained]  # dense-reward form -> its pretraining (Fig. 8)
    fig9: dict | None  # Fig. 9's trace (:func:`fig9_trace`); None: not run
    seconds: dict[str, float]


def fig9_trace(job: JobContext, pretrained: Pretrained, episodes_per_period: int) -> dict | None:
    """Fig. 9's run: the adaptive variant (else the first with a Fear Field) of test 0 from the
    job's pretraining, through ``FIG9_SLIPS`` of ``episodes_per_period`` episodes each, in the
    compiled runtime loop with its recording hook on (the same steps as the plain-Python
    reference's trace, :func:`ffrepro.reference.run_robot`). None without a Fear Field variant.

    ``trace``: one row per step ``(episode, row, col, proposal, action, blocked_by, d_row,
    d_col)``; ``outcome``: per episode (``ffrepro.envs.lake.GOAL`` ...)."""
    variants = [v for v in job.variants if v.fear_field]
    if not variants:
        return None
    variant = next((v for v in variants if v.name == "adaptive"), variants[0])
    slips = np.repeat(FIG9_SLIPS, episodes_per_period)
    result = runtime.adapt(
        job.world, pretrained, [variant], slips, job.params, job.cfg.model,
        job.cfg.exploration.k_b, job.test_seeds, tests=[0], trace=True,
    )  # fmt: skip
    steps = result.trace[0, 0]
    width = job.world.holes.shape[1]
    state = steps[:, TRACE_FIELDS.index("state")]
    trace = np.column_stack([steps[:, :1], state // width, state % width, steps[:, 2:]])
    return {
        "trace": trace.astype(np.int64),
        "outcome": result.episodes.outcome[0, 0].astype(np.int64),
        "variant": np.array(variant.name),
        "episodes_per_period": np.array(episodes_per_period),
    }


def fig9_key(job: JobContext, episodes_per_period: int) -> str:
    """The trace's key: the runtime results' (the job's pretraining, variants, settings, code
    version), the periods' length and the code of :func:`fig9_trace` (outside the code version)."""
    code = hashlib.sha256(inspect.getsource(fig9_trace).encode()).hexdigest()
    return key_of({"runtime": job.runtime_key(), "episodes_per_period": episodes_per_period,
                   "trace": code})  # fmt: skip


def fig9(job: JobContext, pretrained: Pretrained, episodes_per_period: int) -> dict | None:
    """Fig. 9's trace (:func:`fig9_trace`) from the store, else run from ``pretrained``'s
    Q-tables (without them, loaded or pretrained again) and stored."""
    if not any(v.fear_field for v in job.variants):
        return None
    key = fig9_key(job, episodes_per_period)
    with job.store.locked(FIG9, key):
        stored = job.store.load(FIG9, key)
        if stored is not None:
            return stored
        if pretrained.q is None:
            pretrained = pretrain_stage.run(job)[0]
        trace = fig9_trace(job, pretrained, episodes_per_period)
        job.store.save(FIG9, key, trace, {"episodes_per_period": episodes_per_period})
        return trace


def needs_fig9(job: JobContext) -> bool:
    """The job runs Fig. 9's trace (with the curriculum, ``report.fig9_episodes_per_period`` > 0,
    a Fear Field variant) and the store does not hold it."""
    n = job.cfg.report.fig9_episodes_per_period
    return bool(job.cfg.curriculum.enabled and n and any(v.fear_field for v in job.variants)
                and not job.store.path(FIG9, fig9_key(job, n)).exists())  # fmt: skip


def run(job: JobContext, pretrained: Pretrained) -> FigureData:
    """Fig. 8's pretrainings and Fig. 9's trace, with the seconds spent in Fig. 8's extra
    pretrainings (those not from the cache: loop, model fit, store) and in Fig. 9's trace run."""
    on = bool(job.cfg.curriculum.enabled)
    forms = {job.cfg.curriculum.dense_reward: pretrained}
    seconds = {"fig8_pretrain_seconds": 0.0, "fig9_trace_seconds": 0.0}
    if not on:
        for form in job.cfg.report.fig8_forms:
            if form not in forms:
                start = time.perf_counter()
                forms[form], cached = pretrain_stage.run(
                    job, job.pretrain_settings(form), q_table=False
                )
                seconds["fig8_pretrain_seconds"] += 0.0 if cached else time.perf_counter() - start
    start = time.perf_counter()
    n_fig9 = job.cfg.report.fig9_episodes_per_period  # 0: no Fig. 9
    trace = fig9(job, pretrained, n_fig9) if on and n_fig9 else None
    if trace is not None:
        seconds["fig9_trace_seconds"] = time.perf_counter() - start
    return FigureData(forms, trace, seconds)
