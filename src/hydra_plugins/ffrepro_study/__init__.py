"""``hydra/sweeper=study``: the robustness study's grid as one multirun (:mod:`ffrepro.robustness`).

Hydra instantiates sweepers only from the ``hydra_plugins`` package; the grid itself is built by
:func:`ffrepro.robustness.grid.jobs` from the config's ``study`` section.
"""

from __future__ import annotations

from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
from hydra.errors import ConfigCompositionException


class StudySweeper(BasicSweeper):
    """Hydra's basic sweeper, launching the jobs of the config's ``study`` section (a replication
    over maps and seeds, then one factor at a time) in place of a cartesian product. Overrides on
    the command line apply to every job; sweeping one of them there (``a=1,2``) is refused. A job
    that does not compose, or a plan that cannot be written, fails the study's parent run in one
    line (any other error fails it too: :func:`ffrepro.tracking.runs.fail_left_open`)."""

    def sweep(self, arguments):
        from ffrepro.config import ConfigError
        from ffrepro.robustness.grid import StudyError
        from ffrepro.store import CannotWrite
        from ffrepro.sweep import stop_sweep

        try:
            return super().sweep(arguments)
        except (StudyError, ConfigError, CannotWrite) as err:
            stop_sweep(self.config, str(err), 1 if isinstance(err, CannotWrite) else 2)

    def split_arguments(self, overrides, max_batch_size):  # (an instance method here)
        from ffrepro.robustness import grid

        planned = [grid.fixed_overrides(overrides) + job for job in grid.jobs(self.config)]
        grid.write_plan(self.config, len(planned))
        return list(self.split_overrides_to_chunks(planned, max_batch_size))

    def validate_batch_is_legal(self, batch):
        """Each job composes (one at a time: the line names the one that does not)."""
        from ffrepro.robustness.grid import StudyError

        for overrides in batch:
            try:
                super().validate_batch_is_legal([overrides])
            except ConfigCompositionException as err:
                why = str(err).splitlines()[0]
                if err.__cause__ is not None:
                    why += f" ({str(err.__cause__).splitlines()[0]})"
                raise StudyError(f"a job of the study does not compose ({' '.join(overrides)}): "
                                 f"{why}") from None  # fmt: skip
