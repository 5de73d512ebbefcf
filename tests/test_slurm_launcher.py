"""hydra/launcher=slurm's wait for a job (the cluster tests run it on a real SLURM): a job SLURM
ended is noticed within ``POLL_S`` seconds, not at submitit's intervals of half the job's age,
on a fake clock and a fake submitit job."""

import math
from types import SimpleNamespace

import pytest

from hydra_plugins.ffrepro_launcher import slurm_launcher
from hydra_plugins.ffrepro_launcher.slurm_launcher import GRACE_S, POLL_S, wait


class Clock:
    def __init__(self):
        self.now = 0.0

    def sleep(self, seconds):
        self.now += seconds
        if self.now > 10_000:
            raise AssertionError("still waiting after 10,000 s")

    def monotonic(self):
        return self.now


class Job:
    """Submitit's job, as its watcher sees it: a result file as soon as it is there; SLURM's state
    (``ends_as`` from ``ends_at`` seconds) only when the check is forced (submitit otherwise asks
    SLURM at intervals of half the job's age, here: never)."""

    def __init__(self, clock, ends_at, ends_as, result_at=math.inf):
        self.clock, self.ends_at, self.ends_as = clock, ends_at, ends_as
        self.paths = SimpleNamespace(result_pickle=SimpleNamespace(
            exists=lambda: clock.now >= result_at))  # fmt: skip
        self.state = "RUNNING"

    def done(self, force_check=False):
        if force_check and self.clock.now >= self.ends_at:
            self.state = self.ends_as
        return self.paths.result_pickle.exists() or self.state != "RUNNING"


@pytest.fixture
def clock(monkeypatch):
    clock = Clock()
    monkeypatch.setattr(slurm_launcher, "time", clock)
    return clock


@pytest.mark.parametrize("how", ["CANCELLED by 0", "TIMEOUT", "NODE_FAIL"])
def test_a_job_slurm_ended_without_a_result_is_noticed_within_a_poll_and_the_grace(clock, how):
    job = Job(clock, ends_at=95, ends_as=how)
    assert wait(job) is False
    assert 95 <= clock.now <= 95 + POLL_S + GRACE_S


def test_a_result_ends_the_wait_at_once(clock):
    job = Job(clock, ends_at=math.inf, ends_as="COMPLETED", result_at=42)
    assert wait(job) is True
    assert 42 <= clock.now <= 43


@pytest.mark.parametrize("how, result_at, has_result", [
    ("COMPLETED", 1e6, True),  # its result is waited for by submitit (a shared filesystem's delay)
    ("FAILED", 1e6, True),
    ("CANCELLED by 0", POLL_S + GRACE_S / 2, True),  # within the grace
    ("TIMEOUT", POLL_S + GRACE_S + 1, False),
])  # fmt: skip
def test_a_job_that_ran_to_its_end_is_waited_for_and_one_slurm_ended_gets_the_grace(
    clock, how, result_at, has_result
):
    job = Job(clock, ends_at=0, ends_as=how, result_at=result_at)  # noticed at POLL_S
    assert wait(job) is has_result
