"""The sweep's end (issue 4, item 5): a Hydra callback that opens the parent MLflow run and, when
all jobs are done, builds the comparison across them (the paper's Table 2 layout) into it."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from hydra.core.hydra_config import HydraConfig
from hydra.core.utils import JobReturn, JobStatus
from hydra.experimental.callback import Callback
from mlflow.tracking import MlflowClient
from omegaconf import DictConfig

from ffrepro import tracking
from ffrepro.tables import table2_from_summaries, write_table


def _hydra_config(config: DictConfig) -> None:
    """Make ``${hydra:...}`` interpolations resolvable in the sweep-level callbacks."""
    if not HydraConfig.initialized():
        HydraConfig.instance().set_config(config)


class SweepCallback(Callback):
    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        _hydra_config(config)
        sweep_dir = Path(config.hydra.sweep.dir)
        sweep_dir.mkdir(parents=True, exist_ok=True)
        experiment_id = tracking.setup(config.tracking)
        overrides = " ".join(config.hydra.overrides.task) or "(none)"
        run = MlflowClient().create_run(
            experiment_id, run_name=f"sweep {sweep_dir.name}",
            tags={"sweep_dir": str(sweep_dir.resolve()), "overrides": overrides,
                  "git_commit": tracking.git_commit(), "kind": "sweep"},
        )  # fmt: skip
        (sweep_dir / tracking.PARENT_FILE).write_text(run.info.run_id)

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        _hydra_config(config)
        sweep_dir = Path(config.hydra.sweep.dir)
        run_id = tracking.parent_run_id(sweep_dir)
        if run_id is None:
            return
        tracking.setup(config.tracking)
        summaries = [json.loads(p.read_text()) for p in sorted(sweep_dir.glob("*/summary.json"))]
        client = MlflowClient()
        if any("variants" in s for s in summaries):
            table = table2_from_summaries(summaries, config.metrics)
            for path in write_table(table, sweep_dir / "table2"):
                client.log_artifact(run_id, str(path))
            print(f"sweep: Table 2 in {sweep_dir / 'table2.md'}")
        client.set_terminated(run_id, "FINISHED" if summaries else "FAILED")
        print(f"sweep: {len(summaries)} jobs, MLflow parent run {run_id}")

    def on_job_end(self, config: DictConfig, job_return: JobReturn, **kwargs: Any) -> None:
        """A failed job fails the sweep's parent run at once (the sweep stops there)."""
        if job_return.status != JobStatus.FAILED:
            return
        run_id = tracking.parent_run_id(config.hydra.sweep.dir)
        if run_id is not None:
            tracking.setup(config.tracking)
            MlflowClient().set_terminated(run_id, "FAILED")
