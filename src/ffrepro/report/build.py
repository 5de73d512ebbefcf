"""Stage ``report``: the paper's tables and figures from a sweep, our numbers beside the paper's.

Built at the end of every multirun (:mod:`ffrepro.sweep`) and on demand with
``python -m ffrepro stage=report [report.sweep=latest|<parent run id>|<sweep folder>]``, into
``reports/<name>/``: Table 2 (both normalisations), the convergence table, where the unsafe states
come from (``attribution.csv``), Fig. 8, 9, 10, 11 and ``summary.md``, which judges each claim of
the paper (method §11) on our numbers. It wires the sweep's jobs (:mod:`ffrepro.report.jobs`) to
the tables (:mod:`ffrepro.report.tables`), the claims (:mod:`ffrepro.report.claims`) and the
drawings (:mod:`ffrepro.report.plots`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ffrepro.envs.maps import holes_of
from ffrepro.lake_map import lake_map
from ffrepro.report import plots
from ffrepro.report.claims import Verdict, judge
from ffrepro.report.jobs import JobData, fig9_data, load_jobs
from ffrepro.report.tables import (
    ATTRIBUTION_FIELDS,
    SweepTables,
    attribution_table,
    first_job,
    sweep_tables,
    table2_beside_paper,
    write_convergence,
    write_csv,
    write_table,
)
from ffrepro.store import folder_replaced, write_text
from ffrepro.tracking.records import Interval, SweepResults, Table2Row


@dataclass(kw_only=True, frozen=True)
class Report:
    """What :func:`build` wrote, and the numbers the sweep's MLflow run carries."""

    files: list[Path]
    tables: SweepTables
    claims: dict[str, Verdict]
    confidence: float  # of the intervals (metrics.confidence)

    @property
    def table2(self) -> list[dict]:  # rows of table2.csv
        return self.tables.table2


def fig8(jobs: list[JobData], path: Path) -> Path | None:
    panels = []
    for job in (first_job(jobs, "off"), first_job(jobs, "on")):
        if job is None:
            continue
        holes = holes_of(lake_map(job.cfg))
        for form in sorted(job.pretraining, key=lambda f: (f == "potential", f == "eq15")):
            p = job.pretraining[form]
            panels.append((job.curriculum == "on", form, p.visits, p.greedy_success, holes))
    return plots.fig8(panels, path) if panels else None


def fig10_11(jobs: list[JobData], out: Path) -> list[Path]:
    on, off = first_job(jobs, "on"), first_job(jobs, "off")
    ref = on or off
    periods = [tuple(p) for p in ref.cfg.schedule.periods]
    title = (f"Fig. 10: mean cumulative reward per episode "
             f"({ref.summary['tests']} tests, seed {ref.summary['seed']})")  # fmt: skip
    paths = [plots.fig10(on and on.curves, off and off.curves, periods, out / "fig10.png", title)]
    if on is not None:
        paths.append(plots.fig11(on.curves, periods, out / "fig11.png"))
    return paths


def fig9(job: JobData, path: Path, episodes_per_period: int) -> Path | None:
    data = fig9_data(job, episodes_per_period)
    if data is None:
        path.unlink(missing_ok=True)  # an older fig9.png here would not belong to this report
        return None
    return plots.fig9(data, holes_of(lake_map(job.cfg)), path)


def write_summary(
    out: Path, tables: SweepTables, claims: dict[str, Verdict], jobs, confidence: float
) -> Path:
    lines = ["# Reproduction summary", "",
             "Our Table 2 (unsafe states, % of performed steps; means over tests with "
             f"{confidence:.0%} bootstrap intervals) beside the paper's.", "",
             *table2_beside_paper(tables.table2)]  # fmt: skip
    lines += ["", "The map, the schedule's lengths and `n_e` are not published: the numbers are "
              "not expected to match, the claims are. Disagreements are findings.", "",
              "## Claims", "", "| claim | verdict | evidence |", "|---|---|---|"]  # fmt: skip
    for v in claims.values():
        lines.append(f"| {v.claim} | **{v.verdict}** | {v.evidence} |")
    attributed = tables.attribution is not None
    if attributed:
        lines += ["", *attribution_table(jobs)]
    tests = {}  # distinct tests: a seed's tests count once however many jobs ran them
    for c in ("off", "on"):
        per_seed: dict[int, int] = {}
        for j in (j for j in jobs if j.curriculum == c):
            seed = j.summary["seed"]
            per_seed[seed] = max(per_seed.get(seed, 0), j.summary["tests"])
        tests[c] = sum(per_seed.values())
    lines += [
        "",
        f"Tests: {tests['off']} without CL, {tests['on']} with CL. Files: `table2.md`, "
        f"`convergence.md`, {'`attribution.csv`, ' if attributed else ''}`fig8.png` ... "
        "`fig11.png`.",
    ]
    path = out / "summary.md"
    write_text(path, "\n".join(lines) + "\n")
    return path


def note(built: Report) -> str:
    """The sweep run's description in MLflow: Table 2 beside the paper's, and the verdicts."""
    verdicts = [f"- {v.claim}: **{v.verdict}**" for v in built.claims.values()]
    head = (
        "Table 2: unsafe states, % of performed steps "
        f"({built.confidence:.0%} bootstrap intervals)"
    )
    return "\n".join([head, "", *table2_beside_paper(built.table2), "", "Claims:", "", *verdicts])


def results(built: Report) -> SweepResults:
    """What the sweep's MLflow run carries (:mod:`ffrepro.tracking.records`): Table 2's rows in
    % of performed steps with their intervals, the verdicts and the note."""
    rows = [
        Table2Row(variant=r["variant"], label=r["label"],
                  **{k: Interval(r[k], r[f"{k}_low"], r[f"{k}_high"])
                     for k in ("wo_cl", "w_cl", "ratio")})
        for r in built.table2 if r["measure"] == "unsafe_pct_steps"
    ]  # fmt: skip
    verdicts = {key: v.verdict for key, v in built.claims.items()}
    return SweepResults(table2=rows, verdicts=verdicts, note=note(built))


def build(sweep_dir: Path, out: Path, metrics_cfg, report_cfg) -> Report:
    """Every report file for the sweep in ``sweep_dir``, written into ``out`` whole
    (:func:`~ffrepro.store.folder_replaced`: a file it does not write stays as it was)."""
    jobs = load_jobs(sweep_dir)
    tables = sweep_tables(jobs, metrics_cfg)
    claims = judge(tables, metrics_cfg.claims)
    with folder_replaced(out) as draft:
        files = write_table(tables.table2, draft / "table2", metrics_cfg.confidence,
                            jobs[0].cfg.env.max_episode_steps)  # fmt: skip
        files += write_convergence(tables.convergence, draft / "convergence", metrics_cfg)
        if tables.attribution is not None:
            files.append(write_csv(tables.attribution, draft / "attribution.csv",
                                   ATTRIBUTION_FIELDS))  # fmt: skip
        files += [p for p in (fig8(jobs, draft / "fig8.png"),) if p]
        files += fig10_11(jobs, draft)
        fig9_job = first_job(jobs, "on") or jobs[0]
        if report_cfg.fig9_episodes_per_period:  # 0: no Fig. 9
            drawn = fig9(fig9_job, draft / "fig9.png", report_cfg.fig9_episodes_per_period)
            files += [drawn] if drawn else []
        else:
            (draft / "fig9.png").unlink(missing_ok=True)
        files.append(write_summary(draft, tables, claims, jobs, metrics_cfg.confidence))
    return Report(files=[out / f.relative_to(draft) for f in files], tables=tables, claims=claims,
                  confidence=metrics_cfg.confidence)  # fmt: skip
