"""Stage ``metrics`` (§7.1, method §10): per-episode curves, per-variant summaries and where every
unsafe state comes from."""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ffrepro import metrics as m
from ffrepro.agents.attribution import COUNT_NAMES, GUARDS, SOURCES, decode
from ffrepro.context import JobContext
from ffrepro.drivers.runtime import RuntimeResult
from ffrepro.envs.lake import GOAL, HOLE
from ffrepro.tracking.records import Curves, Headline, Logged, job_results

#: Columns of ``unsafe_states`` (one row per unsafe state; written as unsafe_states.csv).
UNSAFE_FIELDS = (
    "variant", "test", "episode", "period", "slip", "steps_since_change", "source", "guard"
)  # fmt: skip


class JobMetrics(NamedTuple):
    """A job's metrics, per variant name.

    Summaries hold means with bootstrap intervals, counts (``unsafe_<source>_<guard>`` among
    them) and the per-test values (for the sweep's tables: ``summary.json``); curves are the
    per-episode series (``curves.npz``, and MLflow in bins); ``unsafe_states`` has one row
    (:data:`UNSAFE_FIELDS`) per unsafe state (``unsafe_states.csv``)."""

    variants: dict[str, dict]  # variant -> summary
    curves: dict[str, dict[str, np.ndarray]]  # variant -> metric -> per-episode values
    unsafe_states: list[dict]


def run(job: JobContext, result: RuntimeResult) -> JobMetrics:
    """Every variant's summary, curves and unsafe states (:class:`JobMetrics`)."""
    boot = m.bootstrap_settings(job.cfg.metrics)
    episode_steps = job.cfg.env.max_episode_steps  # N_steps of Eq. 13 and 14
    ep = result.episodes
    periods = job.schedule.periods
    slips, period_of = job.schedule.slips(), job.schedule.period_of_episode()
    out = JobMetrics({}, {}, [])
    for v, name in enumerate(result.variants):
        outcome, steps, reward = ep.outcome[v], ep.steps[v], ep.reward[v]
        per_step = m.unsafe_pct_per_step(outcome, steps)
        eq14 = m.unsafe_pct_eq14(outcome, episode_steps)
        first = m.convergence(outcome, periods, job.cfg.metrics.convergence_window)
        goal_rate, return_mean = (outcome == GOAL).mean(axis=1), reward.mean(axis=1)
        est = m.bootstrap_many([per_step, eq14, goal_rate, return_mean], **boot)  # one draw
        summary = {
            **est[0].as_dict("unsafe_pct_steps"),
            **est[1].as_dict("unsafe_pct_eq14"),
            **est[2].as_dict("goal_rate"),
            **est[3].as_dict("return_mean"),
            "unsafe_total": int((outcome == HOLE).sum()),
            "steps_total": int(steps.sum()),
            "shield_blocks": int(ep.shield_blocks[v].sum()),
            "ff_blocks": int(ep.ff_blocks[v].sum()),
            "infeasible": int(ep.infeasible[v].sum()),
            "retrainings_mean": float(ep.retrainings[v].sum(axis=1).mean()),
            "explorations": int(ep.explorations[v].sum()),
        }
        summary["unsafe_per_1M_steps"] = summary["unsafe_pct_steps"] * m.PCT_TO_PER_MILLION
        unsafe = m.unsafe_states(outcome, steps, ep.unsafe_cause[v], slips)
        source, guard = decode(unsafe["cause"])  # (raises on a hole without a cause)
        counts = np.bincount(unsafe["cause"], minlength=len(COUNT_NAMES) + 1)[1:]
        summary |= {key: int(n) for key, n in zip(COUNT_NAMES, counts, strict=True)}
        for i, e in enumerate(unsafe["episode"]):
            out.unsafe_states.append({
                "variant": name, "test": int(unsafe["test"][i]), "episode": int(e),
                "period": int(period_of[e]), "slip": int(slips[e]),
                "steps_since_change": int(unsafe["steps_since_change"][i]),
                "source": SOURCES[source[i]], "guard": GUARDS[guard[i]],
            })  # fmt: skip
        for k, (slip, _) in enumerate(periods):
            summary[f"p{k}_slip"] = slip
            summary[f"p{k}_converged_share"] = float((first[:, k] >= 0).mean())
            summary[f"p{k}_convergence_median"] = m.censored_median(first[:, k])
        slippery = [k for k, (slip, _) in enumerate(periods) if slip > 0]
        summary["converged_share_slippery"] = (  # over slippery periods x tests
            float((first[:, slippery] >= 0).mean()) if slippery else float("nan")
        )
        summary["per_test"] = {
            "unsafe_pct_steps": per_step.tolist(), "unsafe_pct_eq14": eq14.tolist(),
            "convergence": first.tolist(),
        }  # fmt: skip
        out.variants[name] = summary
        mean, low, high = m.curve(reward, **m.bootstrap_settings(job.cfg.metrics, 1000))
        widths = ep.width_sum[v] / np.maximum(steps, 1)[..., None]
        out.curves[name] = {
            "reward_mean": mean, "reward_low": low, "reward_high": high,
            "reward_eq13": m.average_reward_eq13(reward, episode_steps),
            "unsafe_count": (outcome == HOLE).sum(axis=0),
            "shield_blocks": ep.shield_blocks[v].mean(axis=0),
            "ff_blocks": ep.ff_blocks[v].mean(axis=0),
            "ff_width_row": widths[..., 0].mean(axis=0),
            "ff_width_col": widths[..., 1].mean(axis=0),
            "goal_rate": (outcome == GOAL).mean(axis=0),
        }  # fmt: skip
    return out


#: The fields of :class:`Headline` and :class:`Curves`, taken from a summary and the curves.
HEADLINE = [f.name for f in fields(Headline) if f.name != "unsafe_by_cause"]
SERIES = [f.name for f in fields(Curves)]


def binned(
    values: np.ndarray, periods: list[tuple[int, int]], per_point: int
) -> tuple[list[int], list[float]]:
    """A per-episode curve as means over bins of ``per_point`` episodes, restarting at each
    period's start (a bin never spans a change of slip level; a period's last bin may be
    shorter). Returns each bin's first episode and its mean (NaNs left out; NaN if all are)."""
    steps, means = [], []
    start = 0
    for _, length in periods:
        for first in range(start, start + length, per_point):
            chunk = np.asarray(values[first : min(first + per_point, start + length)], float)
            defined = chunk[~np.isnan(chunk)]
            steps.append(first)
            means.append(float(defined.mean()) if defined.size else float("nan"))
        start += length
    return steps, means


def to_log(job: JobContext, metrics: JobMetrics) -> Logged:
    """What the metrics stage logs: per variant the headline numbers and the per-episode series
    (in bins of ``tracking.episodes_per_point`` episodes), and as a file the per-episode table
    (episodes_mean.csv, every curve at every episode), written to the job's folder."""
    headlines = {
        name: Headline(**{k: s[k] for k in HEADLINE},
                       unsafe_by_cause={k: s[k] for k in COUNT_NAMES})  # fmt: skip
        for name, s in metrics.variants.items()
    }
    per_point = job.cfg.tracking.episodes_per_point
    curves = {
        name: Curves(**{k: binned(c[k], job.schedule.periods, per_point) for k in SERIES})
        for name, c in metrics.curves.items()
    }
    table = job.out_dir / "episodes_mean.csv"
    write_episode_table(metrics, table)
    logged = job_results(headlines, curves)
    logged.artifacts.append((table, None))
    return logged


def write_episode_table(metrics: JobMetrics, path: Path) -> None:
    """Per-episode means over tests, one column per ``variant/metric``."""
    columns = {
        f"{name}/{metric}": np.asarray(values)
        for name, curves in metrics.curves.items()
        for metric, values in curves.items()
    }
    n = len(next(iter(columns.values())))
    header = "episode," + ",".join(columns)
    rows = np.column_stack([np.arange(n), *columns.values()])
    np.savetxt(path, rows, delimiter=",", header=header, comments="", fmt="%.6g")
