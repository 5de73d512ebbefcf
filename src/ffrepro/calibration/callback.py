"""The calibration's sweep callback: the single sweep's (the parent MLflow run, a failed job
failing it), with the calibration's report in place of the single sweep's.

``hydra.callbacks.sweep`` in ``conf/experiment/calibration.yaml``.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from ffrepro.sweep import SweepCallback, hydra_config, report_dir


class CalibrationCallback(SweepCallback):
    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        """A calibration section that cannot be searched stops in one line, before the parent
        run opens."""
        from ffrepro.calibration.search import (
            SEARCH_IS,
            CalibrationError,
            candidate_jobs,
            check,
            check_defaults,
            check_variants,
        )
        from ffrepro.robustness import grid

        try:
            readings = check(config.calibration)
            check_defaults(config, readings)
            check_variants(config)
            fixed = grid.fixed_overrides(grid.task_overrides(config), SEARCH_IS)
            hydra_config(config)  # (the jobs' ${hydra:...})
            grid.check_jobs(candidate_jobs(readings, list(config.calibration.fit_maps), fixed))
        except (CalibrationError, grid.StudyError) as err:
            print(f"ffrepro: {err}", file=sys.stderr)
            sys.exit(2)
        super().on_multirun_start(config, **kwargs)

    def build_report(self, config: DictConfig, sweep_dir: Path, run_id: str) -> Path:
        from ffrepro.calibration import report
        from ffrepro.calibration.search import OUTCOME
        from ffrepro.tracking import records, runs

        outcome = sweep_dir / OUTCOME
        if not outcome.exists():  # (a search that stopped before its held-out check)
            raise FileNotFoundError(f"{outcome}: the search did not finish; run it again")
        out = report_dir(config, sweep_dir)
        files = report.build(outcome, out, config)
        runs.log(run_id, records.Logged(artifacts=[(path, "report") for path in files]))
        return out
