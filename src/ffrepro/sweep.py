"""The sweep's start and end: a Hydra callback that opens the parent MLflow run and, when all
jobs are done, builds the report across them (:mod:`ffrepro.report.build`) into it, then removes
the Q-tables of the pretrainings its jobs used from the store (:func:`remove_q_tables`)."""

from __future__ import annotations

import json
import sys
import time
import traceback
from pathlib import Path
from typing import Any, NoReturn

from hydra.core.hydra_config import HydraConfig
from hydra.core.utils import JobReturn, JobStatus
from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf

from ffrepro import workers
from ffrepro.config import ConfigError, check_paths, inside, writable_folder
from ffrepro.store import CannotWrite, Store, write_text
from ffrepro.tracking import provenance, records, runs


def hydra_config(config: DictConfig) -> None:
    """Make ``${hydra:...}`` interpolations resolvable in the sweep-level callbacks."""
    if not HydraConfig.initialized():
        HydraConfig.instance().set_config(config)


STUDY_PLAN = "study_plan.json"  # a robustness study's folder holds it (ffrepro.robustness.grid)


def report_dir(config: DictConfig, sweep_dir: Path) -> Path:
    """``report.dir/report.name`` (default: the sweep folder's last two parts), never outside
    ``report.dir`` (:func:`ffrepro.config.inside`)."""
    name = config.report.name or "_".join(sweep_dir.parts[-2:])
    return inside(config.report.dir, name, "report.name")


def build_and_log(config: DictConfig, sweep_dir: Path, run_id: str) -> Path:
    """Build the sweep's report and attach it, its Table 2 and its verdicts to its parent run."""
    from ffrepro.report import build as report  # (heavy: not needed to start a sweep)

    out = report_dir(config, sweep_dir)
    built = report.build(sweep_dir, out, config.metrics, config.report)
    runs.log(run_id, records.Logged(artifacts=[(path, "report") for path in built.files]))
    runs.log_sweep(run_id, report.results(built))
    return out


def preload_report() -> None:
    """Import the report's modules (matplotlib and seaborn, about 1.5 s) in a thread of this
    process: the parallel launcher calls it when a worker has no job left, so that the sweep's
    end does not start with them. An import that fails is left to the end, which says why."""
    import threading

    def load():
        try:
            from ffrepro.report import build as report  # noqa: F401
        except Exception:  # (raised again, with its traceback, where the report is built)
            pass

    threading.Thread(target=load, name="ffrepro-preload-report", daemon=True).start()


def find_sweep(config: DictConfig) -> tuple[Path, str | None]:
    """``report.sweep``: ``latest`` (the newest finished sweep), a parent run id or a sweep
    folder."""
    wanted = str(config.report.sweep)
    if Path(wanted).is_dir():
        return Path(wanted), runs.parent_run_id(wanted)
    if wanted == "latest":
        found = runs.latest_sweep(config.tracking.experiment)
        if found is None:
            raise FileNotFoundError(
                "report.sweep=latest: no finished sweep in MLflow yet: run a multirun (-m) first"
            )
        return Path(found[0]), found[1]
    sweep_dir = runs.sweep_of_run(wanted)
    if sweep_dir is None:
        raise FileNotFoundError(
            f"report.sweep={wanted!r}: not a sweep folder nor an MLflow run id of a sweep"
        )
    return Path(sweep_dir), wanted


def report_on_demand(config: DictConfig) -> Path:
    """``stage=report``: build (again) the report of a finished sweep."""
    runs.setup(config.tracking)
    sweep_dir, run_id = find_sweep(config)
    if (sweep_dir / STUDY_PLAN).exists():  # many maps: one sweep's report would pool them
        raise FileNotFoundError(
            f"{sweep_dir} is a robustness study, whose report it builds itself: run the study's "
            "command again (its finished jobs come from the store), or name a sweep with "
            "report.sweep=<sweep folder or parent run id>"
        )
    out = report_dir(config, sweep_dir)
    replaced = (out / "summary.md").exists()
    if run_id is None:
        from ffrepro.report import build as report

        report.build(sweep_dir, out, config.metrics, config.report)
    else:
        build_and_log(config, sweep_dir, run_id)
    print(f"report of {sweep_dir} in {out}{' (replaced the one there)' if replaced else ''}")
    return out


class SweepCallback(Callback):
    def build_report(self, config: DictConfig, sweep_dir: Path, run_id: str) -> Path:
        """The report at the sweep's end, attached to its parent run (a study builds its own)."""
        return build_and_log(config, sweep_dir, run_id)

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        try:  # a stalled or foreign server: one line at once, before the fork server's imports
            runs.check_reachable(runs.USER_URI or "")
        except runs.TrackingError as err:
            print(f"ffrepro: {err}", file=sys.stderr)
            sys.exit(1)
        hydra_config(config)
        try:  # Hydra turns a callback's exception into a warning and launches the jobs anyway
            check_paths(config, report=True)  # (first: before the seconds of what follows)
            writable_folder(config.hydra.sweep.dir, f"hydra.sweep.dir={config.hydra.sweep.dir}")
            subdir = OmegaConf.to_container(config.hydra.sweep, resolve=False)["subdir"]
            inside(config.hydra.sweep.dir, str(subdir), "hydra.sweep.subdir")
            workers.start_early(config)  # (it imports while this process opens the parent run)
            experiment_id = runs.setup(config.tracking)
        except (ConfigError, runs.TrackingError) as err:
            print(f"ffrepro: {err}", file=sys.stderr)
            sys.exit(2 if isinstance(err, ConfigError) else 1)
        sweep_dir = Path(config.hydra.sweep.dir)
        sweep_dir.mkdir(parents=True, exist_ok=True)
        tags = records.sweep_tags(sweep_dir, list(config.hydra.overrides.task),
                                  provenance.git_commit())  # fmt: skip
        run_id = runs.start_sweep(experiment_id, records.sweep_name(config, time.time()), tags,
                                  records.sweep_params(config))  # fmt: skip
        try:
            write_text(sweep_dir / runs.PARENT_FILE, run_id)
        except CannotWrite as err:  # (the jobs could not find their parent run)
            runs.end_run(run_id, runs.FAILED)
            print(f"ffrepro: {err}; MLflow parent run {run_id} ended FAILED", file=sys.stderr)
            sys.exit(1)

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        hydra_config(config)
        sweep_dir = Path(config.hydra.sweep.dir)
        run_id = runs.parent_run_id(sweep_dir)
        if run_id is None:
            return
        runs.setup(config.tracking)
        if config.stage in ("all", "metrics", "figures") and any(sweep_dir.glob("*/curves.npz")):
            try:
                out = self.build_report(config, sweep_dir, run_id)
            except Exception as err:  # Hydra would turn it into a warning and exit 0
                if not isinstance(err, CannotWrite | ConfigError):  # (their line says it all)
                    traceback.print_exc()
                why = str(err) if isinstance(err, CannotWrite | ConfigError) else repr(err)
                stop_sweep(config, f"the sweep's report failed ({why})", 1)
            print(f"sweep: report in {out}")
            remove_q_tables(config, sweep_dir)
        runs.end_run(run_id, runs.FINISHED)
        print(f"sweep: MLflow parent run {run_id}")

    def on_job_end(self, config: DictConfig, job_return: JobReturn, **kwargs: Any) -> None:
        """A failed job fails the sweep's parent run at once (the launcher may still run the jobs
        left; the sweep then builds no report)."""
        if job_return.status == JobStatus.FAILED:
            fail_sweep(config.hydra.sweep.dir, config.tracking)


def stop_sweep(config: DictConfig, why: str, code: int) -> NoReturn:
    """End the sweep's parent run FAILED and exit with ``code`` and one line: ``why``, and the
    run (a sweeper's error would leave the run RUNNING: Hydra calls no callback then)."""
    run_id = runs.parent_run_id(config.hydra.sweep.dir)
    fail_sweep(config.hydra.sweep.dir, config.tracking)
    ended = f"; MLflow parent run {run_id} ended FAILED" if run_id else ""
    print(f"ffrepro: {why}{ended}", file=sys.stderr)
    sys.exit(code)


def remove_q_tables(config: DictConfig, sweep_dir: Path) -> int:
    """Remove the Q-tables of the pretrainings the sweep's jobs used, unless
    ``store.keep_pretraining_q_tables``: a cache the report does not read, and the largest part of
    the store. A rerun loads the rest (its runtime results are stored); a job whose runtime is not
    stored pretrains again, to the same numbers. Returns the bytes freed."""
    if config.store.keep_pretraining_q_tables:
        return 0
    keys = set()
    for path in sweep_dir.glob("*/summary.json"):
        keys.add(json.loads(path.read_text()).get("pretrain", {}).get("key"))
    keys.discard(None)
    store = Store(config.paths.store)
    freed = [store.remove_q_tables(key) for key in sorted(keys)]
    print(f"sweep: removed the Q-tables of {sum(map(bool, freed))} pretrainings from the store "
          f"({sum(freed) / 1e6:,.1f} MB; store.keep_pretraining_q_tables=true keeps them)")
    return sum(freed)


def fail_sweep(sweep_dir: str | Path, tracking_cfg: DictConfig) -> None:
    """End the sweep's parent run FAILED."""
    run_id = runs.parent_run_id(sweep_dir)
    if run_id is None:
        return
    try:
        runs.setup(tracking_cfg)
    except runs.TrackingError:
        return  # the store is what failed: the run is marked KILLED once it is back
    runs.end_run(run_id, runs.FAILED)
