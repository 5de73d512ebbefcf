"""Stage ``metrics`` on hand-made runtime results: the convergence window from the command line,
and the unsafe states counted by source and guard (issue 10)."""

import numpy as np

from ffrepro.drivers.runtime import RuntimeResult
from ffrepro.envs.lake import GOAL, HOLE, TIMEOUT
from ffrepro.kernels import agent as kernel
from ffrepro.stages import metrics as metrics_stage


def test_convergence_window_from_the_command_line_changes_the_metrics(job_of):
    """One test goes through periods of 5 and 7 episodes and reaches the goal in every episode
    but the second one: with a window of 3 it converges in both periods (at episodes 2 and 0),
    with the default 10 in neither (a period is shorter than the window)."""
    ep = kernel.Episodes.zeros(1, 12)
    ep.outcome[:] = GOAL
    ep.outcome[0, 1] = TIMEOUT
    ep.steps[:] = 1
    result = RuntimeResult(["shielded"], kernel.Episodes(*(a[None] for a in ep)), None, None, 0,
                           np.zeros(1), 0.0)  # fmt: skip
    converged = {}
    for window in (3, 10):
        job = job_of("schedule.periods=[[0,5],[3,7]]", f"metrics.convergence_window={window}",
                     "metrics.bootstrap_resamples=10")
        summary = metrics_stage.run(job, result).variants["shielded"]
        converged[window] = summary["per_test"]["convergence"]
    assert converged == {3: [[2, 0]], 10: [[-1, -1]]}


def test_the_metrics_count_unsafe_states_by_source_and_guard(job_of):
    """Two tests through periods of 5 (slip 0) and 7 (slip 3) episodes of 4 steps. Test 0 falls
    in episode 6 (cause 2, greedy model error) at the 4th step of the slip-3 level's 2nd episode:
    4 + 3 = 7 steps since the change; test 1 in episodes 0 (cause 4, exploration unshielded) and
    11 (cause 6, exploration fallback: 6 * 4 + 3 = 27 steps since the change)."""
    ep = kernel.Episodes.zeros(2, 12)
    ep.steps[:] = 4
    for test, episode, cause in ((0, 6, 2), (1, 0, 4), (1, 11, 6)):
        ep.outcome[test, episode] = HOLE
        ep.unsafe_cause[test, episode] = cause
    result = RuntimeResult(["adaptive"], kernel.Episodes(*(a[None] for a in ep)), None, None, 0,
                           np.zeros(1), 0.0)  # fmt: skip
    job = job_of("schedule.periods=[[0,5],[3,7]]", "metrics.bootstrap_resamples=10")
    out = metrics_stage.run(job, result)
    summary = out.variants["adaptive"]
    counts = {k: v for k, v in summary.items() if k.startswith("unsafe_") and "_p" not in k}
    assert counts == {
        "unsafe_total": 3, "unsafe_greedy_unshielded": 0, "unsafe_greedy_model_error": 1,
        "unsafe_greedy_fallback": 0, "unsafe_exploration_unshielded": 1,
        "unsafe_exploration_model_error": 0, "unsafe_exploration_fallback": 1,
    }  # fmt: skip
    assert [tuple(r.values()) for r in out.unsafe_states] == [
        ("adaptive", 0, 6, 1, 3, 7, "greedy", "model_error"),
        ("adaptive", 1, 0, 0, 0, 3, "exploration", "unshielded"),
        ("adaptive", 1, 11, 1, 3, 27, "exploration", "fallback"),
    ]
    assert tuple(out.unsafe_states[0]) == metrics_stage.UNSAFE_FIELDS
