"""One job: run the chosen stages, log everything to MLflow, print a one-screen summary.

``stage=all`` runs pretrain -> runtime -> metrics -> figures. A stage run alone takes what the
earlier ones stored (:mod:`ffrepro.store`): ``runtime`` pretrains only on a cache miss, ``metrics``
and ``figures`` need the runtime results of the same config.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import mlflow
import numpy as np
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

from ffrepro import source_hash, tracking
from ffrepro.agents.attribution import COUNT_NAMES
from ffrepro.context import JobContext
from ffrepro.envs.lake import GOAL
from ffrepro.envs.maps import map_hash, map_text
from ffrepro.stages import metrics as metrics_stage
from ffrepro.stages import pretrain as pretrain_stage
from ffrepro.stages import runtime as runtime_stage
from ffrepro.store import write_text
from ffrepro.tables import write_csv

PIPELINE = ("pretrain", "runtime", "metrics", "figures")


def run_job(cfg: DictConfig) -> dict:
    hydra_cfg = HydraConfig.get()
    out_dir = Path(hydra_cfg.runtime.output_dir)
    multirun = hydra_cfg.mode == RunMode.MULTIRUN
    job = JobContext(cfg, out_dir)
    stages = PIPELINE if cfg.stage == "all" else (cfg.stage,)
    curriculum = "on" if cfg.curriculum.enabled else "off"
    agent = hydra_cfg.runtime.choices.get("agent", "custom")
    commit = tracking.git_commit()
    tags = {
        "agent": agent, "variants": ",".join(v.name for v in job.variants),
        "curriculum": curriculum, "seed": str(cfg.seed), "tests": str(cfg.tests),
        "stage": cfg.stage, "git_commit": commit,
        "overrides": " ".join(hydra_cfg.overrides.task) or "(none)",
        "code_version": source_hash(),
        tracking.GIT_COMMIT: commit.removesuffix("-dirty"),
    }  # fmt: skip
    experiment_id = tracking.setup(cfg.tracking)
    parent = tracking.parent_run_id(hydra_cfg.sweep.dir) if multirun else None
    name = f"{agent}-cl_{curriculum}-seed{cfg.seed}"
    started = time.perf_counter()
    with tracking.job_run(experiment_id, name, tags, parent) as run:
        tracking.log_params(cfg)
        write_text(out_dir / "config.yaml", OmegaConf.to_yaml(cfg, resolve=True))
        write_text(out_dir / "versions.json", json.dumps(tracking.versions(), indent=1))
        mlflow.log_artifact(str(out_dir / "config.yaml"))
        mlflow.log_artifact(str(out_dir / "versions.json"))
        write_text(out_dir / "map.txt", map_text(job.desc))  # the lake, whichever env.map made it
        mlflow.log_artifact(str(out_dir / "map.txt"))
        mlflow.log_param("map_hash", map_hash(job.desc))
        summary = {
            "run_id": run.info.run_id,
            "curriculum": curriculum,
            "seed": cfg.seed,
            "tests": cfg.tests,
            "agent": agent,
            "stages": list(stages),
            "schedule": [list(p) for p in job.schedule.periods],  # [slip, episodes] per period
        }
        pretrained = result = metrics = None
        if "runtime" not in stages and {"metrics", "figures"} & set(stages):
            result = runtime_stage.load(job)  # first: a missing input stops before any compute
            if result is None:  # damaged, and set aside: computed again
                stages = tuple(s for s in PIPELINE if s in {*stages, "runtime"})
                summary["stages"] = list(stages)
        if {"pretrain", "runtime", "figures"} & set(stages):
            pretrained, cached = pretrain_stage.run(job)
            summary["pretrain"] = {
                "greedy_success": pretrained.greedy_success,
                "cached": cached,
                "loop_seconds": pretrained.loop_seconds,
            }
            mlflow.log_metrics(
                {
                    "pretrain/greedy_success": pretrained.greedy_success,
                    "pretrain/goal_rate_last_100": float(
                        (pretrained.outcome[:, -100:] == GOAL).mean()
                    ),
                }
            )
            mlflow.log_artifact(
                str(job.store.path("pretrain", job.pretrain_key(job.pretrain_settings()))),
                "pretrain",
            )
        runtime_cached = "runtime" not in stages  # (then loaded by the later stages)
        if "runtime" in stages:
            result, runtime_cached = runtime_stage.run(job, pretrained)
        if result is not None:
            summary["runtime"] = {
                "cached": runtime_cached,  # the seconds below are then those of the stored run
                "retraining_rounds": result.retraining_rounds,
                "loop_seconds": result.loop_seconds,
                "retraining_seconds": result.retraining_seconds,
                "lane_steps": int(result.episodes.steps.sum()),
            }
            mlflow.log_artifact(str(job.store.path("runtime", job.runtime_key())), "runtime")
        if {"metrics", "figures"} & set(stages):
            metrics = metrics_stage.run(job, result)
            log_metrics(run.info.run_id, metrics)
            summary["variants"] = metrics["variants"]
            write_episode_table(metrics, out_dir / "episodes_mean.csv")
            mlflow.log_artifact(str(out_dir / "episodes_mean.csv"))
            unsafe_csv = out_dir / "unsafe_states.csv"
            write_csv(metrics["unsafe_states"], unsafe_csv, metrics_stage.UNSAFE_FIELDS)
            mlflow.log_artifact(str(unsafe_csv))
        if "figures" in stages:
            from ffrepro.stages import figures as figures_stage  # matplotlib: only to draw

            paths, summary["figures"] = figures_stage.run(job, pretrained, metrics)
            for path in paths:
                mlflow.log_artifact(str(path), "figures")
        summary["wall_seconds"] = time.perf_counter() - started
        write_text(out_dir / "summary.json", json.dumps(summary, indent=1, default=float))
        mlflow.log_artifact(str(out_dir / "summary.json"))
        mlflow.log_metric("job/wall_seconds", summary["wall_seconds"])
    print_summary(summary, out_dir)
    return summary


SERIES = ("reward_mean", "reward_eq13", "unsafe_count", "shield_blocks", "ff_blocks")
# Per variant, the headline numbers (the rest, intervals and per-period convergence included, is
# in the run's summary.json); a summary named like a series (the job's total blocks) is logged as
# ``<name>_total``.
HEADLINE = ("unsafe_pct_steps", "unsafe_per_1M_steps", "unsafe_total", "goal_rate",
            "converged_share_slippery", "shield_blocks", "ff_blocks",
            "retrainings_mean", *COUNT_NAMES)  # fmt: skip  (COUNT_NAMES: unsafe_<source>_<guard>)


def log_metrics(run_id: str, metrics: dict) -> None:
    """Per variant: the headline summaries, and the per-episode series (``step`` = episode)."""
    scalars = {
        f"{name}/{key}{'_total' if key in SERIES else ''}": float(summary[key])
        for name, summary in metrics["variants"].items()
        for key in HEADLINE
        if summary[key] == summary[key]  # NaN (undefined) left out
    }
    mlflow.log_metrics(scalars)
    tracking.log_series(
        run_id,
        {
            f"{name}/{metric}": values
            for name, curves in metrics["curves"].items()
            for metric, values in curves.items()
            if metric in SERIES
        },
    )


def write_episode_table(metrics: dict, path: Path) -> None:
    """Per-episode means over tests, one column per ``variant/metric``."""
    columns = {
        f"{name}/{metric}": np.asarray(values)
        for name, curves in metrics["curves"].items()
        for metric, values in curves.items()
    }
    n = len(next(iter(columns.values())))
    header = "episode," + ",".join(columns)
    rows = np.column_stack([np.arange(n), *columns.values()])
    np.savetxt(path, rows, delimiter=",", header=header, comments="", fmt="%.6g")


def print_summary(summary: dict, out_dir: Path) -> None:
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
        lines.append(
            f"  {'variant':<12} {'unsafe % per step [95% CI]':<32} {'Eq. 14 %':<10} "
            f"{'goal rate':<9} retrain"
        )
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
    write_text(out_dir / "summary.txt", text + "\n")  # (with launchers, stdout is elsewhere)
    print(text, flush=True)
