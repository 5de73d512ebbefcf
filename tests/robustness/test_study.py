"""The robustness study: its grid, its aggregation of verdicts, its progress line, end to end."""

import csv
import json
import os
from pathlib import Path

import numpy as np
import pytest
from mlflow.tracking import MlflowClient

from ffrepro.report.claims import Verdict
from ffrepro.report.jobs import JobData
from ffrepro.robustness import callback, grid, verdicts
from ffrepro.robustness.report import claim_sentence, pooled_table2
from test_pipeline import ffrepro  # the CLI in a subprocess

# --- the grid ---


def test_the_study_runs_the_replication_then_each_factor_level_once(make_cfg):
    cfg = make_cfg("experiment=robustness")
    jobs = grid.jobs(cfg)
    assert len({tuple(sorted(j)) for j in jobs}) == len(jobs) == 131  # no job twice
    replication = [j for j in jobs if not any(o.startswith("study.factor=") for o in j)]
    # the replication: 16 maps with one master seed (the 32 jobs of 8 maps x 2 seeds)
    assert len(replication) == 32
    assert {o for j in replication for o in j if o.startswith("env.generator.seed=")} == {
        f"env.generator.seed={k}" for k in range(1, 17)}  # fmt: skip
    assert {o for j in replication for o in j if o.startswith("seed=")} == {"seed=0"}
    assert jobs[: len(replication)] == replication  # first: the factors' jobs find its caches
    # the factors: maps 1-3, master seed 0
    factors = {o for j in jobs[32:] for o in j if o.startswith(("env.generator.seed=", "seed="))}
    assert factors == {"env.generator.seed=1", "env.generator.seed=2", "env.generator.seed=3",
                       "seed=0"}  # fmt: skip

    def of(factor):
        return [j for j in jobs if f"study.factor={factor}" in j]

    # the default level is the replication's: never run again
    assert not [j for j in jobs if "study.level=0.12" in j or "curriculum.n_e=100" in j]
    # curriculum.n_e: 2 levels x 3 maps, with CL only; checked_by: 2 levels x 3 maps x 2
    # curricula, the adaptive variant alone
    assert len(of("n_e")) == 6 and all("curriculum=on" in j for j in of("n_e"))
    checked = of("checked_by")
    assert len(checked) == 12 and all("~agent.variants.q" in j and
                                      "~agent.variants.adaptive" not in j
                                      for j in checked)  # fmt: skip
    assert {o for j in checked for o in j if o.startswith("exploration.")} == {
        "exploration.checked_by=shield", "exploration.checked_by=none"}
    # runtime epsilon: Table 3's 0.1 with CL, for the variants it applies to (not adaptive's)
    epsilon = of("runtime_epsilon")
    assert len(epsilon) == 3 and all("curriculum=on" in j and "~agent.variants.adaptive" in j
                                     for j in epsilon)  # fmt: skip
    # 16 instances only with averaged updates (summed ones diverge): what a level sets "also"
    assert len(of("num_envs")) == 12 and all("qlearning.shared_updates=averaged" in j
                                             for j in of("num_envs"))  # fmt: skip
    # a reading that changes pretraining runs every variant
    assert len(of("shield_check")) == 6 and not [o for j in of("shield_check") for o in j
                                                 if o.startswith("~agent.")]  # fmt: skip
    assert (
        "schedule.periods=[[0,300],[1,300],[0,300],[2,300],[0,300],[3,1000],[0,300]]"
        in of("slip3_episodes")[0]
    )
    assert not of("convergence_window")  # from the stored results


@pytest.mark.parametrize("switch", ["study.factors=null", "~study.factors"])
def test_the_replication_alone_on_other_maps(make_cfg, switch):
    cfg = make_cfg("experiment=robustness", "study.maps=[9,10,11,12,13,14,15,16]", switch)
    jobs = grid.jobs(cfg)  # (factor_maps 1-3 are not among the maps: no factor, no matter)
    assert sorted(jobs) == sorted([f"env.generator.seed={k}", "seed=0", f"curriculum={c}"]
                                  for k in range(9, 17) for c in ("on", "off"))  # fmt: skip
    # {} is merged into the factors by Hydra (a dict override merges): all of them still run
    cfg = make_cfg("experiment=robustness", "study.factors={}")
    assert len(grid.jobs(cfg)) == 131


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
    rows = verdicts.count_rows(per_map, pooled, ("H1", "H3", "H4"), 0.95)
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
    # Clopper-Pearson on 2 maps: 2 of 2 from p^2 = 0.025, 0 of 2 from (1 - p)^2 = 0.025, 1 of 2
    # from 1 - (1 - p)^2 = 0.025 and 1 - p^2 = 0.025
    shares = [tuple(r[k] for k in ("agree_share_low", "agree_share_high", "disagree_share_low",
                                   "disagree_share_high")) for r in rows[1:3]]  # fmt: skip
    assert shares == [
        pytest.approx((0.025**0.5, 1.0, 0.0, 1 - 0.025**0.5)),
        pytest.approx((1 - 0.975**0.5, 0.975**0.5, 1 - 0.975**0.5, 0.975**0.5)),
    ]
    factor = grid.Factor("f", "f", ("a", "b"), "f={level}", None, None, True)
    assert verdicts.changes(per_map, factor, "H3") == {"b": [(1, "agrees", "disagrees")]}


def test_a_claims_sentence_gives_its_count_of_maps_with_an_interval():
    levels = ["agrees"] * 5 + ["partly"] + ["disagrees"] * 2  # 8 maps at the defaults
    per_map = {("defaults", ""): {k: {"H4": verdict(v)} for k, v in enumerate(levels, 1)},
               ("f", "a"): {k: {"H4": verdict("agrees")} for k in (1, 2, 3)},
               ("f", "b"): {k: {"H4": verdict("disagrees")} for k in (1, 2, 3)}}  # fmt: skip
    rows = verdicts.count_rows(per_map, {}, ("H4",), 0.95)
    factor = grid.Factor("f", "f.key", ("a", "b"), "f.key={level}", None, None, True)
    # 5 of 8: 24.5%-91.5% (the tables' Clopper-Pearson bounds); 0 of 3: 1 - 0.025^(1/3) = 70.8%
    assert claim_sentence("H4", "H4: it", rows, per_map, [factor], 0.95) == (
        "**H4** (it): at the defaults it holds on 5 of 8 maps (95% CI for the share of maps: "
        "24%-91%, Clopper-Pearson), partly agrees on 1, disagrees on 2. It changes with "
        "`f.key=b`: holds on 0 of 3 maps (95% CI 0%-71%), disagrees on 3, against 3 at its "
        "default (agrees → disagrees on 3 maps)."
    )


def job_data(curriculum, variants, folder="j"):
    summary = {"curriculum": curriculum, "seed": 0, "tests": 1,
               "variants": {n: {"from": folder} for n in variants}}  # fmt: skip
    unsafe = [{"variant": n, "from": folder} for n in variants]
    return JobData(folder=Path(folder), summary=summary, cfg=None,
                   curves={n: folder for n in variants}, pretraining={"none": folder},
                   unsafe_states=unsafe)  # fmt: skip


def test_the_pooled_table2_has_every_variant_in_the_order_the_jobs_ran_them(sweep_job):
    """A variant of one's own (agent=[all,shielded_adaptive]) after the paper's four; a variant
    that one map ran in one curriculum only is counted on the other map alone."""
    five = ["q", "shielded", "fear_field", "adaptive", "shielded_adaptive"]
    grouped = {k: [sweep_job(f"{k}{c}", five, curriculum=c, unsafe={"shielded_adaptive": k})
                   for c in ("off", "on")] for k in (1, 2)}  # fmt: skip
    del grouped[2][1].summary["variants"]["q"]
    rows = pooled_table2(grouped, {"resamples": 50, "confidence": 0.95, "seed": 0})
    assert [(r["variant"], r["label"], r["maps"]) for r in rows] == [
        ("q", "Q-Learning", 1), ("shielded", "Shielded Q-Learning", 2),
        ("fear_field", "+ Fear Field", 2), ("adaptive", "+ Fear Field + Adaptive exploration", 2),
        ("shielded_adaptive", "shielded_adaptive", 2)]  # fmt: skip
    ours = rows[-1]  # map k: k of 1000 steps in test 0 of 2, in both curricula
    assert ours["wo_cl"] == pytest.approx((0.0005 + 0.001) / 2) and ours["ratio"] == 1.0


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
def test_the_smoke_study_end_to_end_then_again_from_the_store(robustness_smoke_study):
    cwd, report = robustness_smoke_study.folder, robustness_smoke_study.report
    assert "study: 10 of 10 jobs done" in robustness_smoke_study.stdout
    assert report == cwd / "reports" / "robustness_smoke"
    for name in ("claims.csv", "claims_by_map.csv", "table2.csv", "claims.png", "summary.md",
                 "README.md", "run.json"):  # fmt: skip
        assert (report / name).is_file(), name
    (sweep,) = cwd.glob("multirun/*/*")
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
        for side in ("agree", "disagree"):  # 0, 1 or 2 of 2 maps: Clopper-Pearson's closed forms
            expected = {0: (0, 1 - 0.025**0.5), 1: (1 - 0.975**0.5, 0.975**0.5),
                        2: (0.025**0.5, 1)}[int(r[f"n_{side}"])]  # fmt: skip
            interval = (float(r[f"{side}_share_low"]), float(r[f"{side}_share_high"]))
            assert interval == pytest.approx(expected, abs=1e-4), r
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
    # in MLflow: each job named by its map and factor level, the claim counts on the parent
    client = MlflowClient(f"sqlite:///{cwd / 'mlflow' / 'mlflow.db'}")
    found = client.search_runs([client.get_experiment_by_name("ffrepro").experiment_id])
    (parent,) = [r for r in found if r.data.tags.get("kind") == "sweep"]
    names = {r.info.run_name for r in found if r is not parent}
    assert {"generated 1 · defaults · all-cl_on-seed0", "generated 2 · defaults · all-cl_off-seed0",
            "generated 2 · n_e=10 · all-cl_on-seed0",
            "generated 1 · shielded_exploration=none · all-cl_off-seed0"} <= names  # fmt: skip
    assert len(names) == 10
    for claim in {r["claim"] for r in rows if r["factor"] == "defaults"}:
        counts = [parent.data.metrics[f"claim/{claim}/{k}"]
                  for k in ("agree", "partly", "disagree", "not_measurable")]  # fmt: skip
        assert sum(counts) == parent.data.metrics[f"claim/{claim}/maps"] == 2
        assert parent.data.tags[f"claim/{claim}"].startswith("holds on ")
    assert run["command"] == "python -m ffrepro -m experiment=robustness_smoke"
    assert run["jobs_runtime_from_store"] == 0
    summary = (report / "summary.md").read_text()
    assert "holds on" in summary and "Clopper-Pearson" in summary
    # again: every job's runtime results come from the store, and the report is the same
    first = (report / "claims.csv").read_text()
    ffrepro("-m", "experiment=robustness_smoke", cwd=cwd)
    run = json.loads((report / "run.json").read_text())
    assert run["jobs_runtime_from_store"] == 10
    assert (report / "claims.csv").read_text() == first
    # the replication alone, on map 2 (from the store): no factor's job, no factor in the report
    out = ffrepro("-m", "experiment=robustness_smoke", "study.maps=[2]", "study.factors=null",
                  "report.name=replication", cwd=cwd)  # fmt: skip
    assert "study: 2 of 2 jobs done" in out.stdout
    alone = cwd / "reports" / "replication"
    with open(alone / "claims.csv", newline="") as handle:
        assert {(r["factor"], r["level"]) for r in csv.DictReader(handle)} == {("defaults", "")}
    run = json.loads((alone / "run.json").read_text())
    assert run["jobs"] == 2 and run["maps"] == {"replication": [2], "factors": []}
    assert "x master seed 0 at the defaults, no factors." in (alone / "summary.md").read_text()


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
