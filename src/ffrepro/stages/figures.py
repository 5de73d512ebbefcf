"""Stage ``figures``: this job's pictures, and the data the sweep's report draws from.

The curriculum-off job also pretrains once per extra dense-reward form (``report.fig8_forms``,
from the cache after the first time), so that one default sweep yields every panel of Fig. 8.
The curriculum-on job runs Fig. 9's trace (``fig9.npz``), so the report only draws it
(``report.fig9_episodes_per_period=0``: no trace, no Fig. 9). ``report.job_figures=false`` leaves
out the job's own PNGs, and the plotting imports (the data the report draws is written all the
same).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ffrepro.agents.variants import variant_label
from ffrepro.context import JobContext
from ffrepro.drivers import runtime
from ffrepro.drivers.pretraining import Pretrained
from ffrepro.envs.schedule import FIG9_SLIPS
from ffrepro.kernels.agent import TRACE_FIELDS
from ffrepro.stages import metrics as metrics_stage
from ffrepro.stages import pretrain as pretrain_stage
from ffrepro.stages import runtime as runtime_stage
from ffrepro.store import write_npz


class Pretraining(NamedTuple):
    """One pretraining of the job (Fig. 8): visits per cell summed over tests, greedy success."""

    visits: np.ndarray
    greedy_success: float


def fig8_arrays(pretraining: dict[str, Pretraining]) -> dict[str, np.ndarray]:
    """``fig8.npz``'s arrays: ``visits|<form>`` and ``success|<form>`` per dense-reward form."""
    arrays = {}
    for form, p in pretraining.items():
        arrays[f"visits|{form}"] = p.visits
        arrays[f"success|{form}"] = np.array(p.greedy_success)
    return arrays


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


def run(
    job: JobContext, pretrained: Pretrained, metrics: metrics_stage.JobMetrics
) -> tuple[list[Path], dict[str, float]]:
    """The job's figures, and the seconds spent in Fig. 8's extra pretrainings (those not from
    the cache: loop, model fit, store) and in Fig. 9's trace run."""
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
    pretraining = {form: Pretraining(result.visits.sum(axis=0), result.greedy_success)
                   for form, result in forms.items()}  # fmt: skip
    write_npz(job.out_dir / "fig8.npz", fig8_arrays(pretraining))
    start = time.perf_counter()
    n_fig9 = job.cfg.report.fig9_episodes_per_period  # 0: no Fig. 9
    fig9 = fig9_trace(job, pretrained, n_fig9) if on and n_fig9 else None
    if fig9 is not None:
        write_npz(job.out_dir / "fig9.npz", fig9)
        seconds["fig9_trace_seconds"] = time.perf_counter() - start
    write_npz(job.out_dir / "curves.npz", {
        f"{name}|{metric}": np.asarray(values)
        for name, curves in metrics.curves.items() for metric, values in curves.items()
    })  # fmt: skip
    if not job.cfg.report.job_figures:
        return [], seconds
    from ffrepro import plots  # matplotlib and seaborn (about 0.7 s): only to draw

    heat = plots.heatmaps(
        [(f"{plots.pretraining_label(on, form)}\ngreedy success {p.greedy_success:.0%}",
          plots.visit_heatmap(p.visits, job.world.holes)) for form, p in pretraining.items()],
        job.out_dir / "pretrain_heatmap.png", "Visits during pretraining (Fig. 8)",
    )  # fmt: skip
    curriculum = "with CL" if on else "without CL"
    rewards = plots.reward_curves(
        [(variant_label(name), [(curriculum, curves, "-")])
         for name, curves in metrics.curves.items()],
        job.schedule.periods, job.out_dir / "reward.png",
        f"Runtime adaptation, {curriculum} pretraining (Fig. 10)",
    )  # fmt: skip
    return [heat, rewards], seconds


def rebuild(job: JobContext) -> None:
    """The job folder's ``fig8.npz`` and ``curves.npz`` again (one was damaged), from what the
    store holds for the job, damaged entries computed again. Raises :class:`FileNotFoundError`
    when the store holds no runtime results of this code version for the job."""
    result = runtime_stage.load(job)
    pretrained = pretrain_stage.run(job)[0]
    if result is None:
        result = runtime_stage.run(job, pretrained)[0]
    run(job, pretrained, metrics_stage.run(job, result))
