"""``hydra/sweeper=calibration``: the calibration search as one multirun
(:mod:`ffrepro.calibration.search`: Optuna's ask/tell, each trial's jobs through the configured
launcher).

Hydra's Optuna sweeper (``hydra-optuna-sweeper`` 1.3.0, the newest) needs ``optuna<3``, whose
SQLite storage fails with today's SQLAlchemy; this one drives Optuna 5 itself.
"""

from __future__ import annotations

from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.errors import ConfigCompositionException


class CalibrationSweeper(BasicSweeper):
    """Runs the search of the config's ``calibration`` section in place of a cartesian product.
    Overrides on the command line apply to every job; sweeping one of them (``a=1,2``) is
    refused. A search that cannot go on (a study of another space, a job that does not compose, a
    full disk) fails the sweep's parent run in one line (any other error fails it too:
    :func:`ffrepro.tracking.runs.fail_left_open`)."""

    def sweep(self, arguments):
        from ffrepro.calibration.search import SEARCH_IS, CalibrationError, Search
        from ffrepro.config import ConfigError
        from ffrepro.robustness.grid import StudyError, fixed_overrides
        from ffrepro.store import CannotWrite
        from ffrepro.sweep import stop_sweep

        parser = OverridesParser.create(config_loader=self.hydra_context.config_loader)
        try:
            fixed = fixed_overrides(parser.parse_overrides(arguments), SEARCH_IS)
            return Search(self.config, self.launcher, fixed).run()
        except (CalibrationError, StudyError, ConfigError, ConfigCompositionException) as err:
            stop_sweep(self.config, str(err).splitlines()[0], 2)
        except CannotWrite as err:
            stop_sweep(self.config, str(err), 1)
