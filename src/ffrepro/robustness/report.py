"""The study's report (``reports/robustness/``): how each claim's verdict holds across maps and
which unpublished choices flip it.

- ``claims.csv``: per claim and group (the replication's defaults, each factor level) on how many
  maps it agrees, partly agrees, disagrees or is not measurable, the 95% Clopper-Pearson intervals
  for the share of maps agreeing and disagreeing (the maps are a sample), and its key number with
  the 95% interval judged on the group's maps pooled; ``claims_by_map.csv``: every map's verdict;
- ``table2.csv``: Table 2 pooled over the replication's maps, with two-level bootstrap intervals
  (maps, then tests: :func:`ffrepro.metrics.bootstrap_two_level`);
- ``claims.png``: claims x factor levels, coloured by the share of maps agreeing;
- ``summary.md``: per claim one sentence, then Table 2; ``README.md`` and ``run.json``: command,
  commit, date, wall time, jobs and maps.
"""

from __future__ import annotations

import json
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
from omegaconf import DictConfig

from ffrepro import metrics as m
from ffrepro.robustness import grid
from ffrepro.robustness.verdicts import (
    DEFAULTS,
    ROW_FIELDS,
    changes,
    count_rows,
    groups,
    judged,
    map_of,
    share_agreeing,
)
from ffrepro.store import folder_replaced, write_text

TABLE2_FIELDS = ("variant", "label", "maps", "tests_off", "tests_on", "wo_cl", "wo_cl_low",
                 "wo_cl_high", "w_cl", "w_cl_low", "w_cl_high", "ratio", "ratio_low",
                 "ratio_high")  # fmt: skip


def pooled_table2(grouped_maps: dict[int, list], boot: dict) -> list[dict]:
    """Table 2 (unsafe states, % of performed steps) over the maps: per variant (every one that
    ran, in the order the jobs ran them), the mean over maps of each map's mean over its tests
    (its master seeds pooled), without and with CL, and their ratio, each with a two-level
    bootstrap interval (maps, then tests). A map counts for a variant when it ran the variant in
    both curricula."""
    from ffrepro.agents.variants import variant_label
    from ffrepro.report.tables import per_test, variant_order

    rows = []
    for name in variant_order([j.summary for jobs in grouped_maps.values() for j in jobs]):
        off, on = [], []
        for jobs in grouped_maps.values():
            summaries = [j.summary for j in jobs]
            a = per_test(summaries, "off", name, "unsafe_pct_steps")
            b = per_test(summaries, "on", name, "unsafe_pct_steps")
            if len(a) and len(b):
                off.append(a)
                on.append(b)
        if not off:
            continue
        row = {"variant": name, "label": variant_label(name), "maps": len(off),
               "tests_off": sum(map(len, off)), "tests_on": sum(map(len, on))}  # fmt: skip
        row |= m.bootstrap_two_level(off, **boot).as_dict("wo_cl")
        row |= m.bootstrap_two_level(on, **boot).as_dict("w_cl")
        row |= m.bootstrap_two_level_ratio(off, on, **boot).as_dict("ratio")
        rows.append(row)
    return rows


def settings_of(factors) -> dict[tuple[str, str], tuple[str, str]]:
    """``(factor name, level)`` -> ``(config key, level)`` as the report shows them."""
    return {(f.name, grid.label(v)): (f.key or f.name, grid.label(v))
            for f in factors for v in f.levels} | {(DEFAULTS, ""): (DEFAULTS, "")}  # fmt: skip


def figure(rows: list[dict], claims: tuple[str, ...], columns: list[tuple[str, str]],
           path: Path, settings: dict) -> Path:  # fmt: skip
    """Claims (rows) x groups (columns), each cell coloured by the share of maps on which the
    claim agrees, annotated ``agree/partly/disagree`` of the maps."""
    from ffrepro.report import plots
    from ffrepro.report.plots import plt

    share = np.full((len(claims), len(columns)), np.nan)
    text = [["" for _ in columns] for _ in claims]
    for r in rows:
        i, j = claims.index(r["claim"]), columns.index((r["factor"], r["level"]))
        share[i, j] = share_agreeing(r)
        text[i][j] = f"{r['n_agree']}/{r['n_partly']}/{r['n_disagree']}\nof {r['n_maps']}"
    fig, ax = plt.subplots(figsize=(1.0 + 0.62 * len(columns), 1.6 + 0.7 * len(claims)))
    image = ax.imshow(np.ma.masked_invalid(share), cmap="RdYlGn", vmin=0, vmax=1, aspect="auto")
    for i in range(len(claims)):
        for j in range(len(columns)):
            ax.text(j, i, text[i][j] or "—", ha="center", va="center", fontsize=6.5)
    names = ["defaults (all maps)" if c[0] == DEFAULTS else "=".join(settings[c]) for c in columns]
    ax.set_xticks(range(len(columns)), names, rotation=60,
                  ha="right", fontsize=7)  # fmt: skip
    ax.set_yticks(range(len(claims)), claims, fontsize=8)
    fig.colorbar(image, ax=ax, fraction=0.03, pad=0.01, label="share of maps agreeing")
    for j in range(1, len(columns)):  # a line between factors
        if columns[j][0] != columns[j - 1][0]:
            ax.axvline(j - 0.5, color="k", lw=1.2)
    ax.set_title("Each claim per factor level: maps agreeing / partly / disagreeing\n"
                 "of the maps judged (colour: share agreeing)", fontsize=9)  # fmt: skip
    fig.tight_layout()
    plots.save(fig, path, dpi=120)
    plt.close(fig)
    return path


def share_interval(r: dict, side: str = "agree") -> str:
    """``24%-91%``: a row's interval for the share of maps on which its claim agrees (``side``
    ``agree``) or disagrees (``disagree``)."""
    return f"{r[f'{side}_share_low']:.0%}-{r[f'{side}_share_high']:.0%}"


def count(r: dict, confidence: float, long: bool = False) -> str:
    """``holds on 2 of 8 maps (95% CI 3%-65%), partly agrees on 1, disagrees on 5``; ``long``:
    ``(95% CI for the share of maps: 3%-65%, Clopper-Pearson)``. The count is a sample's (of
    maps), the interval is for the share of the generator's maps."""
    interval = (f"{confidence:.0%} CI for the share of maps: {share_interval(r)}, Clopper-Pearson"
                if long else f"{confidence:.0%} CI {share_interval(r)}")  # fmt: skip
    others = (("partly", "partly agrees"), ("disagree", "disagrees"),
              ("not_measurable", "is not measurable"))  # fmt: skip
    extra = [f", {w} on {r[f'n_{k}']}" for k, w in others if r[f"n_{k}"]]
    return f"holds on {r['n_agree']} of {r['n_maps']} maps ({interval})" + "".join(extra)


def claim_sentence(claim: str, title: str, rows: list[dict], per_map: dict, factors,
                   confidence: float) -> str:  # fmt: skip
    """On how many maps the claim holds at the defaults, and which factor levels change its
    verdict on a map (from what to what), with their counts and intervals."""
    default = next((r for r in rows if r["claim"] == claim and r["factor"] == DEFAULTS), None)
    title = title.removeprefix(f"{claim}: ")
    head = (f"**{claim}** ({title}): at the defaults it {count(default, confidence, long=True)}"
            if default else f"**{claim}** ({title}): not decided at the defaults")  # fmt: skip
    flips = []
    for f in factors:
        base = next((r for r in rows if r["claim"] == claim and r["factor"] == f.name
                     and r["level"] == grid.label(f.levels[0])), None)  # fmt: skip
        for level, changed in changes(per_map, f, claim).items():
            if not changed:
                continue
            row = next(r for r in rows if r["claim"] == claim and r["factor"] == f.name
                       and r["level"] == level)  # fmt: skip
            moves = ", ".join(sorted({f"{a} → {b}" for _, a, b in changed}))
            flips.append(f"`{f.key or f.name}={level}`: {count(row, confidence)}, against "
                         f"{base['n_agree'] if base else '—'} at its default ({moves} on "
                         f"{len(changed)} map{'s' if len(changed) > 1 else ''})")  # fmt: skip
    tail = (". It changes with " + "; ".join(flips) if flips
            else "; no factor level changes its verdict on any map")  # fmt: skip
    return head + tail + "."


def write_summary(out: Path, rows, per_map, pooled, factors, table2, study, info,
                  confidence: float) -> Path:  # fmt: skip
    from ffrepro.report.claims import CLAIMS
    from ffrepro.report.tables import fmt, paper_cells

    titles = {}
    for verdicts in pooled.values():
        for key, v in verdicts.items():
            titles.setdefault(key, v.claim)
    seeds = f"master seed{'s' if len(study.seeds) > 1 else ''} {', '.join(map(str, study.seeds))}"
    ofat = (f"then one factor at a time on maps {', '.join(map(str, study.factor_maps))} "
            f"(master seed {study.seeds[0]})" if factors else "no factors")  # fmt: skip
    lines = ["# Robustness of the paper's claims", "",
             f"{info['jobs']} jobs: the replication on {len(study.maps)} generated "
             f"map{'s' if len(study.maps) > 1 else ''} "
             f"(`env.generator.seed` {', '.join(map(str, study.maps))}) x {seeds} at the "
             f"defaults, {ofat}. Verdicts by the single sweep's rules (`docs/deviations.md`), one "
             "per map (its master seeds pooled); `claims.csv` counts them, `claims_by_map.csv` "
             "lists them, `claims.png` shows them. The maps are a sample of the generator's: "
             f"each count of maps comes with the {confidence:.0%} Clopper-Pearson (exact "
             "binomial) interval for the share of maps on which the claim holds; another sample "
             "of maps can give another count within it.", "", "## Claims", ""]  # fmt: skip
    for claim in CLAIMS:
        if claim in titles:
            sentence = claim_sentence(claim, titles[claim], rows, per_map, factors, confidence)
            lines.append(f"- {sentence}")
    lines += ["", "## Which choices match the paper", "",
              "Per claim, the settings under which it agrees on most of the maps judged (the "
              "paper's verdict) and those under which it disagrees on most: the replication "
              f"(`defaults`) and each factor's other levels, with the {confidence:.0%} "
              "Clopper-Pearson interval for the share of maps.", "",
              "| claim | agrees on most maps | disagrees on most maps |",
              "|---|---|---|"]  # fmt: skip
    settings = settings_of(factors)
    firsts = {(f.name, grid.label(f.levels[0])) for f in factors}
    for claim in CLAIMS:
        if claim not in titles:
            continue
        side = {"agrees": [], "disagrees": []}
        for r in (
            r for r in rows if r["claim"] == claim and (r["factor"], r["level"]) not in firsts
        ):  # (a factor's default level: the replication's jobs on fewer maps)
            for level, key in (("agrees", "agree"), ("disagrees", "disagree")):
                if 2 * r[f"n_{key}"] > r["n_maps"]:
                    name = "defaults" if r["factor"] == DEFAULTS else \
                        "=".join(settings[(r["factor"], r["level"])])  # fmt: skip
                    side[level].append(f"`{name}` ({r[f'n_{key}']}/{r['n_maps']}, "
                                       f"{share_interval(r, key)})")  # fmt: skip
        lines.append(f"| {claim} | {', '.join(side['agrees']) or '—'} | "
                     f"{', '.join(side['disagrees']) or '—'} |")  # fmt: skip
    pooled_maps = "/".join(str(n) for n in sorted({r["maps"] for r in table2}))  # as the rows say
    lines += ["", "## Table 2 pooled over maps", "",
              f"Unsafe states, % of performed steps: the mean over the {pooled_maps} maps of "
              f"each map's mean over its tests, with {confidence:.0%} two-level bootstrap "
              "intervals (maps, then tests), beside the paper's.", "",
              "| variant | W/o CL | paper | W/ CL | paper | W/o / W/ CL | paper |",
              "|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in table2:
        paper = paper_cells(r["variant"])
        ours = [fmt(r[k], r[f"{k}_low"], r[f"{k}_high"]) for k in ("wo_cl", "w_cl", "ratio")]
        lines.append(f"| {r['label']} | {ours[0]} | {paper[0]} | {ours[1]} | {paper[1]} | "
                     f"{ours[2]} | {paper[2]} |")  # fmt: skip
    lines += ["", f"Command `{info['command']}` at commit {info['commit']}, {info['date']}, "
              f"{info['wall_s']:.0f} s wall."]  # fmt: skip
    path = out / "summary.md"
    write_text(path, "\n".join(lines) + "\n")
    return path


def write_readme(out: Path, info: dict) -> Path:
    lines = ["# The robustness study", "",
             "| | |", "|---|---|",
             f"| command | `{info['command']}` |", f"| commit | {info['commit']} |",
             f"| date | {info['date']} |", f"| wall time | {info['wall_s']:.0f} s |",
             f"| jobs | {info['jobs']} ({info['jobs_runtime_from_store']} with their runtime "
             "results from the store) |",
             f"| maps | replication {info['maps']['replication']}, factors "
             f"{info['maps']['factors']} (`env.generator.seed`) |", "",
             "Files: `summary.md` (per claim: on how many maps it holds, which choices flip it; "
             "Table 2 pooled over maps), `claims.csv`, `claims_by_map.csv`, `table2.csv`, "
             "`claims.png`, `run.json`. The study is `conf/experiment/robustness.yaml`; "
             "`ffrepro.robustness` builds this report."]  # fmt: skip
    path = out / "README.md"
    write_text(path, "\n".join(lines) + "\n")
    return path


def build(sweep_dir: Path, out: Path, config: DictConfig) -> tuple[list[Path], list[dict]]:
    """Every file of the study's report for the sweep in ``sweep_dir``, written into ``out`` whole
    (:func:`~ffrepro.store.folder_replaced`: a file it does not write stays as it was), and
    the rows of ``claims.csv``."""
    from ffrepro.report.claims import CLAIMS
    from ffrepro.report.jobs import load_jobs
    from ffrepro.report.tables import write_csv
    from ffrepro.tracking import provenance

    commit = provenance.git_commit()  # (before this report's own files make the tree dirty)
    study = config.study
    jobs = load_jobs(sweep_dir)
    factors = grid.factors(study)
    grouped = groups(jobs, study, factors)
    per_map, pooled = judged(grouped, config.metrics)
    confidence = float(config.metrics.confidence)
    rows = count_rows(per_map, pooled, CLAIMS, confidence)
    settings = settings_of(factors)
    shown = [r | dict(zip(("factor", "level"), settings[(r["factor"], r["level"])], strict=True))
             for r in rows]  # fmt: skip
    by_map = [{"claim": c, "factor": settings[(f, lv)][0], "level": lv, "map": k,
               "verdict_level": v.level,
               "verdict": v.verdict, "value": v.value, "low": v.low, "high": v.high}
              for (f, lv), maps in per_map.items() for k, verdicts in maps.items()
              for c, v in verdicts.items()]  # fmt: skip
    table2 = pooled_table2(grouped[(DEFAULTS, "")], m.bootstrap_settings(config.metrics))
    columns = [key for key, maps in per_map.items() if maps]
    plan = grid.read_plan(sweep_dir) or {}
    started = plan.get("started", time.time())
    info = {
        "command": "python -m ffrepro " + " ".join(sys.argv[1:]),
        "commit": commit,
        "date": datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "wall_s": time.time() - started,
        "jobs": len(jobs), "jobs_planned": plan.get("jobs"),
        "jobs_runtime_from_store": sum(bool(j.summary.get("runtime", {}).get("cached"))
                                       for j in jobs),
        "maps": {"replication": sorted({map_of(j) for j in jobs}
                                       & set(study.maps)),
                 "factors": list(study.factor_maps) if factors else []},
        "sweep_dir": str(Path(sweep_dir).resolve()),
    }  # fmt: skip
    with folder_replaced(out) as draft:
        files = [write_csv(shown, draft / "claims.csv", ROW_FIELDS),
                 write_csv(by_map, draft / "claims_by_map.csv",
                           tuple(by_map[0]) if by_map else ("claim",)),
                 write_csv(table2, draft / "table2.csv", TABLE2_FIELDS),
                 figure(rows, CLAIMS, columns, draft / "claims.png", settings),
                 write_summary(draft, rows, per_map, pooled, factors, table2, study, info,
                               confidence),
                 write_readme(draft, info),
                 write_text(draft / "run.json", json.dumps(info, indent=1) + "\n")]  # fmt: skip
    return [out / f.relative_to(draft) for f in files], rows
