"""The robustness study: its grid, its aggregation of verdicts, its progress line, end to end."""

import csv
import json
import os
from pathlib import Path

import numpy as np
import pytest

from ffrepro.claims import Verdict
from ffrepro.results import JobData
from ffrepro.robustness import callback, grid, verdicts
from test_pipeline import ffrepro  # the CLI in a subprocess

# --- the grid ---


def test_the_study_runs_the_replication_then_each_factor_level_once(make_cfg):
    cfg = make_cfg("experiment=robustness")
    jobs = grid.jobs(cfg)
    assert len({tuple(sorted(j)) for j in jobs}) == len(jobs) == 86  # no job twice
    replication = [j for j in jobs if not any(o.startswith("study.factor=") for o in j)]
    maps = {o for j in replication for o in j if o.startswith("env.generator.seed=")}
    seeds = {o for j in replication for o in j if o.startswith("seed=")}
    assert len(replication) == len(maps) * len(seeds) * 2 and len(maps) >= 8 and len(seeds) >= 2
    assert {"env.generator.seed=1", "env.generator.seed=2"} <= maps
    assert jobs[: len(replication)] == replication  # first: the factors' jobs find its caches

    def of(factor):
        return [j for j in jobs if f"study.factor={factor}" in j]

    # the default level is the replication's: never run again
    assert not [j for j in jobs if "study.level=0.12" in j or "curriculum.n_e=100" in j]
    # curriculum.n_e: 2 levels x 3 maps, with CL only; shielded: 1 level x 3 maps x 2 curricula,
    # the adaptive variant alone
    assert len(of("n_e")) == 6 and all("curriculum=on" in j for j in of("n_e"))
    shielded = of("shielded_exploration")
    assert len(shielded) == 6 and all("exploration.checked_by=none" in j and
                                      "~agent.variants.q" in j and
                                      "~agent.variants.adaptive" not in j
                                      for j in shielded)  # fmt: skip
    assert (
        "schedule.periods=[[0,300],[1,300],[0,300],[2,300],[0,300],[3,1000],[0,300]]"
        in of("slip3_episodes")[0]
    )
    assert not of("convergence_window")  # from the stored results


def test_a_study_whose_first_level_is_not_the_default_is_refused(make_cfg):
    cfg = make_cfg("experiment=robustness", "study.factors.num_envs.levels=[1,4]")
    with pytest.raises(grid.StudyError, match=r"^study.factors.num_envs.levels: the first level "
                       r"must be the default 4, not 1$"):  # fmt: skip
        grid.jobs(cfg)


# --- counting verdicts (synthetic) ---


def verdict(level: str, value: float = float("nan")) -> Verdict:
    return Verdict("claim", level, "evidence", level, value, value - 1, value + 1)


def test_verdicts_are_counted_per_claim_and_factor_level():
    per_map = {
        ("defaults", ""): {1: {"H3": verdict("agrees"), "H4": verdict("disagrees")},
                           2: {"H3": verdict("agrees"), "H4": verdict("partly")},
                           3: {"H3": verdict("not measurable")}},
        ("f", "a"): {1: {"H3": verdict("agrees")}, 2: {"H3": verdict("agrees")}},
        ("f", "b"): {1: {"H3": verdict("disagrees")}, 2: {"H3": verdict("agrees")}},
    }  # fmt: skip
    pooled = {("defaults", ""): {"H3": verdict("agrees", 12.0)}}
    rows = verdicts.count_rows(per_map, pooled, ("H1", "H3", "H4"))
    counts = [tuple(r[k] for k in verdicts.ROW_FIELDS[:8]) for r in rows]
    assert counts == [  # H1: no map decided it, no row; H4: two maps decided it
        ("H3", "defaults", "", 3, 2, 0, 0, 1),
        ("H3", "f", "a", 2, 2, 0, 0, 0),
        ("H3", "f", "b", 2, 1, 0, 1, 0),
        ("H4", "defaults", "", 2, 0, 1, 1, 0),
    ]
    assert (rows[0]["value"], rows[0]["low"], rows[0]["high"]) == (12.0, 11.0, 13.0)
    assert np.isnan(rows[1]["value"])  # no pooled verdict given for that group
    assert verdicts.share_agreeing(rows[2]) == 0.5
    factor = grid.Factor("f", "f", ("a", "b"), "f={level}", None, None, True)
    assert verdicts.changes(per_map, factor, "H3") == {"b": [(1, "agrees", "disagrees")]}


def job_data(curriculum, variants, folder="j"):
    summary = {"curriculum": curriculum, "seed": 0, "tests": 1,
               "variants": {n: {"from": folder} for n in variants}}  # fmt: skip
    unsafe = [{"variant": n, "from": folder} for n in variants]
    return JobData(Path(folder), summary, None, {n: folder for n in variants}, {"none": folder},
                   unsafe)  # fmt: skip


def test_a_level_that_ran_some_variants_is_completed_with_the_defaults_others():
    default = [job_data("on", ["q", "adaptive"], "default-on"),
               job_data("off", ["q", "adaptive"], "default-off")]  # fmt: skip
    level = [job_data("on", ["adaptive"], "level-on")]  # e.g. a factor with curricula: [on]
    on, off = verdicts.completed(level, default)
    assert off is default[1]  # the curriculum the level did not run: the default's job
    assert on.folder == Path("level-on") and on.pretraining == {"none": "level-on"}
    assert on.summary["variants"] == {"q": {"from": "default-on"}, "adaptive": {"from": "level-on"}}
    assert on.curves == {"q": "default-on", "adaptive": "level-on"}
    assert sorted((r["variant"], r["from"]) for r in on.unsafe_states) == [
        ("adaptive", "level-on"), ("q", "default-on")]  # fmt: skip


# --- the study end to end ---


@pytest.mark.slow
def test_the_smoke_study_end_to_end_then_again_from_the_store(tmp_path):
    out = ffrepro("-m", "experiment=robustness_smoke", cwd=tmp_path)
    assert "study: 10 of 10 jobs done" in out.stdout
    report = tmp_path / "reports" / "robustness_smoke"
    for name in ("claims.csv", "claims_by_map.csv", "table2.csv", "claims.png", "summary.md",
                 "README.md", "run.json"):  # fmt: skip
        assert (report / name).is_file(), name
    (sweep,) = tmp_path.glob("multirun/*/*")
    assert not list(sweep.glob("*/*.png")) and not list(sweep.glob("*/fig9.npz"))  # switched off
    with open(report / "claims.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    groups = {(r["factor"], r["level"]) for r in rows}
    assert groups == {("defaults", ""), ("exploration.checked_by", "shield_and_fear_field"),
                      ("exploration.checked_by", "none"), ("curriculum.n_e", "20"),
                      ("curriculum.n_e", "10"), ("metrics.convergence_window", "10"),
                      ("metrics.convergence_window", "3")}  # fmt: skip
    for r in rows:  # each group judged on both maps; the levels add up
        counts = [int(r[k]) for k in ("n_agree", "n_partly", "n_disagree", "n_not_measurable")]
        assert int(r["n_maps"]) == 2 == sum(counts), r
    # the default level of a factor is the replication's jobs on the factor maps (one seed here)
    for claim in {r["claim"] for r in rows}:
        same = [tuple(r[k] for k in ("n_agree", "n_partly", "n_disagree")) for r in rows
                if r["claim"] == claim and (r["factor"], r["level"]) in
                (("defaults", ""), ("exploration.checked_by", "shield_and_fear_field"),
                 ("metrics.convergence_window", "10"))]  # fmt: skip
        assert len(set(same)) == 1, claim
    table2 = (report / "summary.md").read_text()
    assert "## Table 2 pooled over maps" in table2 and "two-level bootstrap" in table2
    run = json.loads((report / "run.json").read_text())
    assert run["jobs"] == 10 and run["maps"] == {"replication": [1, 2], "factors": [1, 2]}
    assert run["command"] == "python -m ffrepro -m experiment=robustness_smoke"
    assert run["jobs_runtime_from_store"] == 0
    # again: every job's runtime results come from the store, and the report is the same
    first = (report / "claims.csv").read_text()
    ffrepro("-m", "experiment=robustness_smoke", cwd=tmp_path)
    run = json.loads((report / "run.json").read_text())
    assert run["jobs_runtime_from_store"] == 10
    assert (report / "claims.csv").read_text() == first


def test_the_progress_line_counts_jobs_and_extrapolates_the_time_left():
    # 12 jobs in 185 s: 74 left at 185 / 12 s each, 1140.8 s
    assert callback.progress_line(12, 86, 185.0) == (
        "study: 12 of 86 jobs done in 3 min 05 s, about 19 min 01 s left"
    )
    assert callback.progress_line(86, 86, 59.6) == "study: 86 of 86 jobs done in 1 min 00 s"


def test_a_study_run_again_in_its_folder_counts_only_its_own_jobs(tmp_path):
    """The last run's summaries (older than this run's start) are not this run's progress."""
    started = 1_000_000.0
    for job, written in ((0, started - 50), (1, started - 1), (2, started), (3, started + 9)):
        (tmp_path / str(job)).mkdir()
        (tmp_path / str(job) / "summary.json").write_text("{}")
        os.utime(tmp_path / str(job) / "summary.json", (written, written))
    (tmp_path / "4").mkdir()  # a job still running: no summary yet
    assert callback.jobs_done(tmp_path, started) == 2


@pytest.mark.slow
def test_a_sweep_on_the_command_line_of_a_study_is_refused(tmp_path):
    out = ffrepro("-m", "experiment=robustness_smoke", "seed=0,1", cwd=tmp_path, check=False)
    assert out.returncode == 2
    assert out.stderr.strip().splitlines()[-1] == (
        "ffrepro: seed=0,1: the study's grid is its config's study section (study.maps, "
        "study.seeds, study.factors); give single values on the command line"
    )
    assert not (tmp_path / "mlflow").exists()  # before the parent run: no run left RUNNING
