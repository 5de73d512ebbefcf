"""Progress bars: quiet off a terminal; in a parallel sweep each job's bars on a line of their own,
saying which job they are."""

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode

from ffrepro import CONF_DIR, progress


@pytest.fixture
def in_sweep():
    """``in_sweep(n_jobs, num)``: this process as job ``num`` of a sweep run by the parallel
    launcher with ``n_jobs`` workers (Hydra's config of that job); left as it was after."""
    before = HydraConfig.instance().cfg

    def enter(n_jobs: int, num: int) -> None:
        with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
            cfg = compose("config", overrides=["hydra/launcher=parallel",
                                               f"hydra.launcher.n_jobs={n_jobs}"],
                          return_hydra_config=True)  # fmt: skip
        cfg.hydra.mode, cfg.hydra.job.num = RunMode.MULTIRUN, num
        HydraConfig.instance().set_config(cfg)

    yield enter
    HydraConfig.instance().cfg = before


def test_outside_a_sweep_the_bars_take_the_first_line_and_no_label(in_sweep):
    HydraConfig.instance().cfg = None  # (no Hydra job: a test or a script; restored after)
    assert progress._job_line() == (0, "")


@pytest.mark.parametrize("n_jobs, num, line", [
    (2, 0, (0, "job 0: ")), (2, 3, (1, "job 3: ")), (3, 5, (2, "job 5: ")), (1, 3, (0, "")),
])  # fmt: skip
def test_a_jobs_bars_take_its_number_modulo_the_workers(in_sweep, n_jobs, num, line):
    in_sweep(n_jobs, num)
    assert progress._job_line() == line


def test_off_a_terminal_a_bar_is_disabled(capsys):
    with progress.progress(10, "episodes") as bar:
        bar.update(10)
    assert bar.disable and capsys.readouterr() == ("", "")
