"""One job: run the chosen stages, hand what each returns to MLflow, print a one-screen summary.

``stage=all`` runs pretrain -> runtime -> metrics -> figures. A stage run alone takes what the
earlier ones stored (:mod:`ffrepro.store`): ``runtime`` pretrains only on a cache miss, ``metrics``
and ``figures`` need the runtime results of the same config. Each step returns its part of the
job's summary.json and what to log (:class:`ffrepro.tracking.records.Logged`, made from the
stages' records by :mod:`ffrepro.tracking.records`); only :mod:`ffrepro.tracking.runs` talks to
MLflow, and only :mod:`ffrepro.report.jobs` writes the files of the job's folder that the report
reads.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig

from ffrepro import source_hash
from ffrepro.context import JobContext
from ffrepro.drivers.pretraining import Pretrained
from ffrepro.drivers.runtime import RuntimeResult
from ffrepro.envs.lake import GOAL
from ffrepro.envs.maps import map_hash
from ffrepro.report import jobs
from ffrepro.stages import figures as figures_stage
from ffrepro.stages import metrics as metrics_stage
from ffrepro.stages import pretrain as pretrain_stage
from ffrepro.stages import runtime as runtime_stage
from ffrepro.store import PRETRAIN
from ffrepro.tracking import provenance, records, runs
from ffrepro.tracking.records import Logged, PretrainingHeadline

PIPELINE = ("pretrain", "runtime", "metrics", "figures")


@dataclass
class Carried:
    """What a step passes on to the later ones."""

    pretrained: Pretrained | None = None
    q_tables: bool = True  # the job reads its pretraining's Q-tables (:func:`needs_q_tables`)
    result: RuntimeResult | None = None
    metrics: metrics_stage.JobMetrics | None = None


#: A step: ``(job, carried) -> (its entries of summary.json, what to log)``.
Step = Callable[[JobContext, Carried], tuple[dict, Logged]]


def setup_step(job: JobContext, _: Carried) -> tuple[dict, Logged]:
    """The job's config, package versions and lake, as files and params."""
    files = jobs.write_setup(job.out_dir, job.cfg, provenance.versions(), job.desc)
    params = records.params_of(job.cfg) | {"map_hash": map_hash(job.desc)}
    return {}, Logged(params=params, artifacts=[(path, None) for path in files])


def pretrain_step(job: JobContext, carried: Carried) -> tuple[dict, Logged]:
    carried.pretrained, cached = pretrain_stage.run(job, q_table=carried.q_tables)
    p = carried.pretrained
    key = job.pretrain_key(job.pretrain_settings())
    summary = {"greedy_success": p.greedy_success, "cached": cached, "loop_seconds": p.loop_seconds,
               "key": key}  # (the sweep's end removes its Q-tables: ffrepro.sweep)
    stored = job.store.path(PRETRAIN, key)
    logged = records.pretraining(PretrainingHeadline(
        greedy_success=p.greedy_success,
        goal_rate_last_100=float((p.outcome[:, -100:] == GOAL).mean()),
    ))  # fmt: skip
    logged.store_entries.append((stored, "pretrain"))  # (not the Q-tables: a cache)
    return {"pretrain": summary}, logged


def _runtime_logged(job: JobContext, result: RuntimeResult, cached: bool) -> tuple[dict, Logged]:
    summary = {
        "cached": cached,  # from the store: the seconds below are then those of the stored run
        "retraining_rounds": result.retraining_rounds,
        "loop_seconds": result.loop_seconds,
        "retraining_seconds": result.retraining_seconds,
        "lane_steps": int(result.episodes.steps.sum()),
    }
    stored = job.store.path("runtime", job.runtime_key())
    return {"runtime": summary}, Logged(store_entries=[(stored, "runtime")])


def runtime_step(job: JobContext, carried: Carried) -> tuple[dict, Logged]:
    carried.result, cached = runtime_stage.run(job, carried.pretrained)
    return _runtime_logged(job, carried.result, cached)


def stored_runtime_step(job: JobContext, carried: Carried) -> tuple[dict, Logged]:
    """The runtime results a metrics or figures stage run alone reads (loaded by :func:`plan`)."""
    return _runtime_logged(job, carried.result, True)


def metrics_step(job: JobContext, carried: Carried) -> tuple[dict, Logged]:
    carried.metrics = metrics_stage.run(job, carried.result)
    logged = metrics_stage.to_log(job, carried.metrics)
    logged.artifacts.append((jobs.write_unsafe_states(job.out_dir, carried.metrics.unsafe_states),
                             None))  # fmt: skip
    return {"variants": carried.metrics.variants}, logged


def figures_step(job: JobContext, carried: Carried) -> tuple[dict, Logged]:
    data = figures_stage.run(job, carried.pretrained)
    curves = carried.metrics.curves
    pretraining = jobs.write_figure_data(job.out_dir, data.pretrained, data.fig9, curves)
    paths = []
    if job.cfg.report.job_figures:  # (false: no plotting imports, matplotlib and seaborn)
        from ffrepro.report import plots

        paths = plots.job_figures(job.out_dir, bool(job.cfg.curriculum.enabled), pretraining,
                                  curves, job.schedule.periods, job.world.holes)  # fmt: skip
    return {"figures": data.seconds}, Logged(artifacts=[(path, "figures") for path in paths])


def needs_q_tables(job: JobContext, stages: tuple[str, ...]) -> bool:
    """The job reads its pretraining's Q-tables: it runs the runtime (or pretrains for a later
    one) and its runtime results are not stored, or it runs Fig. 9's trace and that is not."""
    runtime = "runtime" in stages or stages == ("pretrain",)
    return (runtime and not job.store.path("runtime", job.runtime_key()).exists()) or (
        "figures" in stages and figures_stage.needs_fig9(job))


def plan(
    job: JobContext, stages: tuple[str, ...], carried: Carried
) -> tuple[tuple[str, ...], list[Step]]:
    """The stages to run and their steps in order. A metrics or figures stage alone first loads
    the stored runtime results (a missing input stops before any compute); damaged ones (set
    aside) are computed again, so the runtime stage joins the plan."""
    stored = []
    if "runtime" not in stages and {"metrics", "figures"} & set(stages):
        carried.result = runtime_stage.load(job)
        if carried.result is None:
            stages = tuple(s for s in PIPELINE if s in {*stages, "runtime"})
        else:
            stored = [stored_runtime_step]
    steps: list[Step] = [setup_step]
    if {"pretrain", "runtime", "figures"} & set(stages):
        carried.q_tables = needs_q_tables(job, stages)
        steps.append(pretrain_step)
    steps += [runtime_step] if "runtime" in stages else stored
    if {"metrics", "figures"} & set(stages):
        steps.append(metrics_step)
    if "figures" in stages:
        steps.append(figures_step)
    return stages, steps


def run_job(cfg: DictConfig) -> dict:
    started = time.perf_counter()
    hydra_cfg = HydraConfig.get()
    out_dir = Path(hydra_cfg.runtime.output_dir)
    multirun = hydra_cfg.mode == RunMode.MULTIRUN
    job = JobContext(cfg, out_dir)
    stages = PIPELINE if cfg.stage == "all" else (cfg.stage,)
    curriculum = "on" if cfg.curriculum.enabled else "off"
    agent = hydra_cfg.runtime.choices.get("agent", "custom")
    names = [v.name for v in job.variants]
    tags = records.job_tags(cfg, agent, names, list(hydra_cfg.overrides.task), source_hash(),
                            provenance.git_commit())  # fmt: skip
    experiment_id = runs.setup(cfg.tracking)
    parent = runs.parent_run_id(hydra_cfg.sweep.dir) if multirun else None
    name = records.job_name(cfg, agent)
    with runs.job_run(experiment_id, name, tags, parent) as run_id:
        summary = {
            "run_id": run_id,
            "curriculum": curriculum,
            "seed": cfg.seed,
            "tests": cfg.tests,
            "agent": agent,
        }
        carried = Carried()
        stages, steps = plan(job, stages, carried)
        summary["stages"] = list(stages)
        summary["schedule"] = [list(p) for p in job.schedule.periods]  # [slip, episodes] a period
        seconds = {"logging": 0.0}  # each step's wall time, and MLflow's part of the job's
        for step in steps:
            start = time.perf_counter()
            entries, logged = step(job, carried)
            summary |= entries
            logging = time.perf_counter()
            runs.log(run_id, logged)
            seconds[step.__name__.removesuffix("_step")] = logging - start
            seconds["logging"] += time.perf_counter() - logging
        summary["step_seconds"] = seconds
        summary["wall_seconds"] = time.perf_counter() - started
        path = jobs.write_summary(out_dir, summary)
        runs.log(run_id, Logged(metrics={records.WALL_SECONDS: summary["wall_seconds"]},
                                artifacts=[(path, None)]))  # fmt: skip
    print_summary(summary, out_dir, cfg.metrics.confidence)
    return summary


def print_summary(summary: dict, out_dir: Path, confidence: float) -> None:
    """The job's one screen (also ``summary.txt``), its intervals at ``metrics.confidence``."""
    lines = [
        f"ffrepro job: curriculum {summary['curriculum']}, seed {summary['seed']}, "
        f"{summary['tests']} tests, stages {'/'.join(summary['stages'])}"
    ]
    if "pretrain" in summary:
        p = summary["pretrain"]
        lines.append(
            f"  pretraining: greedy success {p['greedy_success']:.0%}"
            f"{' (from cache)' if p['cached'] else ''}"
        )
    if summary.get("runtime", {}).get("cached"):
        lines.append("  runtime: from the store (computed by an earlier job with this config)")
    if "variants" in summary:
        interval = f"unsafe % per step [{confidence:.0%} CI]"
        lines.append(f"  {'variant':<12} {interval:<32} {'Eq. 14 %':<10} {'goal rate':<9} retrain")
        for name, s in summary["variants"].items():
            ci = (
                f"{s['unsafe_pct_steps']:.4f} [{s['unsafe_pct_steps_low']:.4f}, "
                f"{s['unsafe_pct_steps_high']:.4f}]"
            )
            lines.append(
                f"  {name:<12} {ci:<32} {s['unsafe_pct_eq14']:<10.4f} "
                f"{s['goal_rate']:<9.2f} {s['retrainings_mean']:.1f}"
            )
    lines.append(f"  wall time {summary['wall_seconds']:.1f} s; MLflow run {summary['run_id']}")
    lines.append(f"  files: {out_dir}")
    text = "\n".join(lines)
    jobs.write_summary_text(out_dir, text)  # (with launchers, stdout is elsewhere)
    print(text, flush=True)
