"""``hydra/sweeper=study``: the robustness study's grid as one multirun (:mod:`ffrepro.robustness`).

Hydra instantiates sweepers only from the ``hydra_plugins`` package; the grid itself is built by
:func:`ffrepro.robustness.grid.jobs` from the config's ``study`` section.
"""

from __future__ import annotations

from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
from hydra.errors import HydraException


class StudySweeper(BasicSweeper):
    """Hydra's basic sweeper, launching the jobs of the config's ``study`` section (a replication
    over maps and seeds, then one factor at a time) in place of a cartesian product. Overrides on
    the command line apply to every job; sweeping one of them there (``a=1,2``) is refused."""

    def split_arguments(self, overrides, max_batch_size):  # (an instance method here)
        from ffrepro.robustness import grid

        try:
            fixed = grid.fixed_overrides(overrides)
            planned = [fixed + job for job in grid.jobs(self.config)]
        except grid.StudyError as err:
            raise HydraException(str(err)) from None
        grid.write_plan(self.config, len(planned))
        return list(self.split_overrides_to_chunks(planned, max_batch_size))
