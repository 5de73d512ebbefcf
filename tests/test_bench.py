"""The benchmark's statistic: repeated runs of the same work, best call by call."""

import numpy as np
import pytest

from ffrepro.bench import _lane_steps_per_s


def test_each_call_counts_at_its_fastest_and_the_best_whole_run_is_reported_too():
    steps = [np.array([10, 20]), np.array([10, 20])]  # 30 lane-steps per run
    calls = [np.array([1.0, 2.0]), np.array([2.0, 1.0])]  # a stall in a different call each run
    out = _lane_steps_per_s("x", steps, calls)
    assert out["x_lane_steps_per_s"] == pytest.approx(30 / (1.0 + 1.0))
    assert out["x_lane_steps_per_s_best_run"] == pytest.approx(30 / 3.0)


@pytest.mark.parametrize(
    "steps, calls",
    [
        ([np.array([10, 20]), np.array([10, 21])], [np.ones(2), np.ones(2)]),
        ([np.array([10, 20]), np.array([10, 20])], [np.ones(2), np.ones(3)]),
    ],
    ids=["different steps", "different calls"],
)
def test_runs_that_did_different_work_are_refused(steps, calls):
    with pytest.raises(RuntimeError, match="not deterministic"):
        _lane_steps_per_s("x", steps, calls)
