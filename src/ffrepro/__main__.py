"""``python -m ffrepro``: compose the config (Hydra), validate it, run the job's stages."""

from __future__ import annotations

import os
import sys
import traceback
from pathlib import Path

# MLflow's telemetry stays off, in this process and the launchers' (set before mlflow is imported).
os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
os.environ.setdefault("DO_NOT_TRACK", "1")

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig

from ffrepro import CONF_DIR
from ffrepro.config import ConfigError, check_paths, validate
from ffrepro.store import CannotWrite, Damaged, NotFinite
from ffrepro.tracking import interrupts, runs


def _stop(cfg: DictConfig, code: int, message: str) -> None:
    """Exit with a one-line message; in a multirun the sweep's parent run fails too (Hydra's
    job-end callback does not see an exit)."""
    print(f"ffrepro: {message}", file=sys.stderr)
    hydra_cfg = HydraConfig.get()
    if hydra_cfg.mode == RunMode.MULTIRUN:
        from ffrepro.sweep import fail_sweep

        fail_sweep(hydra_cfg.sweep.dir, cfg.tracking)
    sys.exit(code)


def _draw_map(cfg: DictConfig) -> None:
    """``stage=map``: draw the chosen lake as a PNG and print it as text."""
    import numpy as np

    from ffrepro.envs.maps import holes_of
    from ffrepro.lake_map import GENERATED, lake_map
    from ffrepro.report import plots

    desc = lake_map(cfg)
    generated = cfg.env.map == GENERATED
    title = (f"generated, seed {cfg.env.generator.seed}" if generated
             else Path(cfg.env.map).stem)  # fmt: skip
    path = plots.lake(desc, title, Path(HydraConfig.get().runtime.output_dir) / "map.png")
    print("\n".join(desc))
    holes = np.mean(holes_of(desc))
    print(f"{len(desc)} x {len(desc[0])} lake, {holes:.1%} holes; picture: {path}")


@hydra.main(config_path=CONF_DIR, config_name="config", version_base="1.3")
def _job(cfg: DictConfig) -> None:
    with interrupts.stop_on_signals():  # in launcher processes too
        try:
            validate(cfg)
        except ConfigError as err:
            _stop(cfg, 2, f"invalid config: {err}")
        if cfg.stage == "map":
            _draw_map(cfg)
            return
        try:
            runs.check_reachable(runs.USER_URI or "")  # before the heavy imports
            check_paths(cfg, report=cfg.stage == "report")
        except runs.TrackingError as err:
            _stop(cfg, 1, str(err))
        except ConfigError as err:
            _stop(cfg, 2, f"invalid config: {err}")
        from ffrepro.pipeline import run_job
        from ffrepro.sweep import report_on_demand

        try:
            report_on_demand(cfg) if cfg.stage == "report" else run_job(cfg)
        except (FileNotFoundError, Damaged, NotFinite, CannotWrite, runs.TrackingError) as err:
            # a stage run alone without what it reads; a damaged job file; a result that
            # overflowed; a full disk; an unusable MLflow
            _stop(cfg, 1, str(err))


def _one_line(err: Exception) -> str:
    """Hydra's message of several lines (a syntax error with a link to its grammar, a group's
    options, its search path) as one; a syntax error names its override."""
    from hydra._internal.utils import get_args_parser
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import HydraException, OverrideParseException

    text = str(err).split("Config search path")[0]
    head, *rest = [line.strip() for line in text.splitlines()
                   if line.strip() and not line.startswith("See https://hydra.cc")]  # fmt: skip
    if isinstance(err, OverrideParseException):
        for override in get_args_parser().parse_known_args()[0].overrides:
            try:
                OverridesParser.create().parse_override(override)
            except HydraException:
                return f"invalid override {override!r}: {head}"
    return head + (f" ({' '.join(rest)})" if rest else "")


def main() -> None:
    """The CLI; SIGINT or SIGTERM outside a job (a sweep's start or end) ends its runs too, and
    an error that leaves a sweep's parent run open ends it FAILED. Hydra's own errors (a syntax
    error, a missing option, a sweeper's refusal, a folder it cannot make) end in one line, as
    ffrepro's do."""
    from hydra.errors import HydraException

    full = os.environ.setdefault("HYDRA_FULL_ERROR", "0") == "1"  # (Hydra raises them here)
    os.environ["HYDRA_FULL_ERROR"] = "1"
    with interrupts.stop_on_signals():
        try:
            _job()
        except KeyboardInterrupt:  # (an interrupt's runs end KILLED)
            raise
        except SystemExit:
            runs.fail_left_open()
            raise
        except Exception as err:
            if full:
                runs.fail_left_open()
                raise
            if isinstance(err, HydraException):
                print(f"ffrepro: {_one_line(err)}", file=sys.stderr)
            elif isinstance(err, OSError) and err.filename is not None:
                print(f"ffrepro: {err.filename}: {err.strerror or err}", file=sys.stderr)
            else:  # a bug keeps its traceback, above the line that ends its runs
                traceback.print_exc()
            runs.fail_left_open()
            sys.exit(1)
        runs.fail_left_open()  # (a callback's error, which Hydra turns into a warning)

if __name__ == "__main__":
    main()
