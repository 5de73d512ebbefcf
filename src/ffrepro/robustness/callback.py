"""The study's sweep callback: the single sweep's (the parent MLflow run, a failed job failing
it), with a progress line after each job and the study's report in place of the single sweep's.

``hydra.callbacks.sweep`` in ``conf/experiment/robustness.yaml``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

from hydra.core.utils import JobReturn
from omegaconf import DictConfig

from ffrepro.robustness import grid
from ffrepro.sweep import SweepCallback, hydra_config, report_dir


def duration(seconds: float) -> str:
    """``3 min 05 s``, or ``42 s`` under a minute."""
    minutes, seconds = divmod(int(round(seconds)), 60)
    return f"{minutes} min {seconds:02d} s" if minutes else f"{seconds} s"


def progress_line(done: int, total: int, elapsed: float) -> str:
    """``study: 12 of 86 jobs done in 3 min 05 s, about 19 min 01 s left``."""
    line = f"study: {done} of {total} jobs done in {duration(elapsed)}"
    if 0 < done < total:
        line += f", about {duration(elapsed / done * (total - done))} left"
    return line


def jobs_done(sweep_dir: Path, since: float) -> int:
    """The jobs that have ended since the study's start ``since`` (in any worker): a job writes
    its summary.json last. A study run again in its folder finds the last run's files there;
    they are not counted (their time would make the time left look short)."""
    summaries = Path(sweep_dir).glob("*/summary.json")
    return sum(1 for path in summaries if path.stat().st_mtime >= since)


class StudyCallback(SweepCallback):
    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        """A grid that cannot be laid out stops in one line, before the parent run opens."""
        try:
            fixed = grid.fixed_overrides(grid.task_overrides(config))
            planned = grid.jobs(config)
            hydra_config(config)  # (the jobs' ${hydra:...})
            grid.check_jobs([fixed + job for job in planned])
        except grid.StudyError as err:
            print(f"ffrepro: {err}", file=sys.stderr)
            sys.exit(2)
        super().on_multirun_start(config, **kwargs)

    def on_job_end(self, config: DictConfig, job_return: JobReturn, **kwargs: Any) -> None:
        super().on_job_end(config, job_return, **kwargs)
        sweep_dir = Path(config.hydra.sweep.dir)
        plan = grid.read_plan(sweep_dir)
        if plan is None:
            return
        done = jobs_done(sweep_dir, plan["started"])
        print(progress_line(done, plan["jobs"], time.time() - plan["started"]), flush=True)

    def build_report(self, config: DictConfig, sweep_dir: Path, run_id: str) -> Path:
        """The study's report (:mod:`ffrepro.robustness.report`), attached to the parent run,
        with each claim's counts of maps at the defaults as metrics ``claim/<id>/<count>``, its
        sentence as the tag ``claim/<id>`` and the description."""
        from ffrepro.robustness import report
        from ffrepro.tracking import records, runs

        out = report_dir(config, sweep_dir)
        files, rows = report.build(sweep_dir, out, config)
        runs.log(run_id, records.Logged(artifacts=[(path, "report") for path in files]))
        confidence = float(config.metrics.confidence)
        counts = [
            records.ClaimCount(
                claim=r["claim"], maps=r["n_maps"], agree=r["n_agree"], partly=r["n_partly"],
                disagree=r["n_disagree"], not_measurable=r["n_not_measurable"],
                sentence=report.count(r, confidence, long=True),
            )
            for r in rows if r["factor"] == report.DEFAULTS
        ]  # fmt: skip
        note = "Robustness study, at the defaults:\n\n" + "\n".join(
            f"- {c.claim}: {c.sentence}" for c in counts
        )
        runs.log(run_id, records.study_results(counts, note))
        return out
