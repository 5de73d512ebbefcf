"""The benchmark's statistic: repeated runs of the same work, best call by call; the A/B
script's arguments."""

import subprocess
from pathlib import Path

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


def test_a_jobs_overhead_is_its_wall_time_less_what_its_summary_times(tmp_path):
    import json

    from ffrepro.bench import job_overheads

    runs = {  # job folder: (summary, overhead by hand)
        "0": ({"curriculum": "on", "wall_seconds": 30.0,
               "pretrain": {"cached": False, "loop_seconds": 4.0},
               "runtime": {"loop_seconds": 2.0, "retraining_seconds": 3.5},
               "figures": {"fig8_pretrain_seconds": 0.0, "fig9_trace_seconds": 6.0},
               "step_seconds": {"setup": 0.5, "logging": 1.5}},
              30.0 - 4.0 - 2.0 - 3.5 - 6.0),
        "1": ({"curriculum": "off", "wall_seconds": 20.0,  # pretraining from the cache: not spent
               "pretrain": {"cached": True, "loop_seconds": 4.0},
               "runtime": {"loop_seconds": 2.0, "retraining_seconds": 3.0},
               "figures": {"fig8_pretrain_seconds": 7.0, "fig9_trace_seconds": 0.0}},
              20.0 - 2.0 - 3.0 - 7.0),
    }  # fmt: skip
    for folder, (summary, _) in runs.items():
        (tmp_path / folder).mkdir()
        (tmp_path / folder / "summary.json").write_text(json.dumps(summary))
    out = job_overheads(tmp_path)
    assert out["job0_cl_on_overhead_seconds"] == pytest.approx(runs["0"][1])
    assert out["job1_cl_off_overhead_seconds"] == pytest.approx(runs["1"][1])
    assert out["job1_cl_off_wall_seconds"] == 20.0
    assert out["job0_cl_on_logging_seconds"] == 1.5  # MLflow's part, where the job timed it
    assert "job1_cl_off_logging_seconds" not in out


def test_the_machine_scale_is_gymnasiums_rate_over_the_reference_rate():
    from ffrepro.bench import bench_env
    from ffrepro.envs.maps import load_map
    from ffrepro.envs.world import build_world

    out = bench_env(build_world(load_map("lake12")), lanes=2, steps=50, gym_steps=300)
    # 150,000 steps/s is scale 1: a time of t seconds here is t * scale seconds at that rate
    assert out["machine_scale_to_150k"] * 150_000 == pytest.approx(out["env_gymnasium_steps_per_s"])


@pytest.mark.parametrize("args, says", [
    ([], "usage: bash pipelines/bench-ab.sh <commit> [rounds]"),
    (["HEAD", "0"], "rounds=0: a positive integer"),
    (["HEAD", "two"], "rounds=two: a positive integer"),
])  # fmt: skip
def test_the_ab_script_refuses_bad_arguments_before_it_makes_a_worktree(args, says):
    root = Path(__file__).resolve().parents[1]
    worktrees = ["git", "-C", str(root), "worktree", "list"]
    before = subprocess.run(worktrees, capture_output=True, text=True).stdout
    out = subprocess.run(["bash", str(root / "pipelines" / "bench-ab.sh"), *args],
                         capture_output=True, text=True)  # fmt: skip
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and says in out.stderr
    assert subprocess.run(worktrees, capture_output=True, text=True).stdout == before
