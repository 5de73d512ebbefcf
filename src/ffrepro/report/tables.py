"""Tables across a sweep's jobs (method §10-11): Table 2 (variants x W/o CL, W/ CL, ratio), the
convergence table, where the unsafe states come from, the pretrainings of Fig. 8 and the contrasts
between variants that the claims compare. Rows are plain dicts, one per cell of a table, so that
the claims (:mod:`ffrepro.report.claims`) are functions of rows whatever sweep they come from.

Every variant that ran is in every table, in the order the jobs ran them (:func:`variant_order`:
the config's ``agent.variants``); the paper's numbers stand beside the variants it has them for.
"""

from __future__ import annotations

import csv
from collections import Counter
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from ffrepro import metrics as m
from ffrepro.agents.attribution import GUARDS, SOURCES
from ffrepro.agents.variants import variant_label
from ffrepro.report import paper
from ffrepro.store import write_text, write_via_temporary

if TYPE_CHECKING:
    from ffrepro.report.jobs import JobData

MEASURES = {
    "unsafe_pct_steps": "unsafe states, % of performed steps",
    "unsafe_pct_eq14": "unsafe states, % by Eq. 14 (N_steps = {n_steps})",  # env.max_episode_steps
}


def variant_order(summaries: list[dict]) -> list[str]:
    """The variants of the jobs' ``summaries`` in the order they ran them (each job's config
    order; a variant first met in a later job after those of the earlier ones)."""
    return list(dict.fromkeys(v for s in summaries for v in s.get("variants", {})))


def per_test(summaries: list[dict], curriculum: str, variant: str, measure: str) -> np.ndarray:
    """Per-test values of one cell, pooled over the jobs (seeds) of that curriculum."""
    values = [
        s["variants"][variant]["per_test"][measure]
        for s in summaries
        if s.get("curriculum") == curriculum and variant in s.get("variants", {})
    ]
    return np.concatenate(values) if values else np.array([])


def unsafe_count(summaries: list[dict], curriculum: str, variant: str) -> int:
    """Unsafe states of one cell, summed over the jobs (seeds) of that curriculum."""
    return sum(
        s["variants"][variant]["unsafe_total"]
        for s in summaries
        if s.get("curriculum") == curriculum and variant in s.get("variants", {})
    )


def table2_from_summaries(summaries: list[dict], metrics_cfg) -> list[dict]:
    """One row per (measure, variant): W/o CL, W/ CL and their ratio, each with its interval,
    then the unsafe-state counts behind them (``unsafe_off``, ``unsafe_on``)."""
    boot = m.bootstrap_settings(metrics_cfg)
    names = variant_order(summaries)
    rows = []
    cells, ratios = [], []  # (row, key, sample), (row, off, on): estimated together below
    for measure in MEASURES:
        for name in names:
            off = per_test(summaries, "off", name, measure)
            on = per_test(summaries, "on", name, measure)
            row = {
                "measure": measure,
                "variant": name,
                "label": variant_label(name),
                "tests_off": len(off),
                "tests_on": len(on),
            }
            for key in ("wo_cl", "w_cl", "ratio"):  # the columns, in order; filled in below
                row |= _cells(key, None)
            cells += [(row, key, values) for key, values in (("wo_cl", off), ("w_cl", on))
                      if len(values)]  # fmt: skip
            if len(off) and len(on):
                ratios.append((row, off, on))
            row |= {f"unsafe_{c}": unsafe_count(summaries, c, name) for c in ("off", "on")}
            rows.append(row)
    estimates = m.bootstrap_many([values for *_, values in cells], **boot)
    for (row, key, _), est in zip(cells, estimates, strict=True):
        row |= _cells(key, est)
    estimates = m.bootstrap_ratio_many([(off, on) for _, off, on in ratios], **boot)
    for (row, *_), est in zip(ratios, estimates, strict=True):
        row |= _cells("ratio", est)
    return rows


def _cells(key: str, est: m.Estimate | None) -> dict[str, float]:
    if est is None:
        return {key: float("nan"), f"{key}_low": float("nan"), f"{key}_high": float("nan")}
    return {key: est.value, f"{key}_low": est.low, f"{key}_high": est.high}


def fmt(value: float, low: float, high: float) -> str:
    """``value [low, high]`` with 4 significant digits, ``∞`` for infinity, ``—`` for undefined."""

    def num(x: float) -> str:
        return "∞" if x == float("inf") else f"{x:.4g}"

    if value != value:
        return "—"
    interval = "" if low != low else f" [{num(low)}, {num(high)}]"
    return f"{num(value)}{interval}"


def write_csv(rows: list[dict], path: Path, fields: tuple[str, ...] | None = None) -> Path:
    """Rows of dicts as a CSV file with a header (``fields``, else the first row's keys)."""

    def write(tmp: Path) -> None:
        with open(tmp, "w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=list(fields or rows[0]))
            writer.writeheader()
            writer.writerows(rows)

    return write_via_temporary(path, write)


def write_table(rows: list[dict], stem: Path, confidence: float, n_steps: int) -> list[Path]:
    """``<stem>.csv`` (every number) and ``<stem>.md`` (one Markdown table per measure;
    ``n_steps``: Eq. 14's N_steps)."""
    csv_path = write_csv(rows, stem.with_suffix(".csv"))
    md_path = stem.with_suffix(".md")
    lines = []
    for measure, title in MEASURES.items():
        lines += [
            f"### {title.format(n_steps=n_steps)}",
            "",
            "| variant | W/o CL | W/ CL | W/o CL / W/ CL |",
            "|---|---|---|---|",
        ]
        for r in (r for r in rows if r["measure"] == measure):
            cells = [fmt(r[k], r[f"{k}_low"], r[f"{k}_high"]) for k in ("wo_cl", "w_cl", "ratio")]
            lines.append(f"| {r['label']} | " + " | ".join(cells) + " |")
        lines.append("")
    lines.append(f"Values are means over tests with {confidence:.0%} bootstrap intervals.")
    write_text(md_path, "\n".join(lines) + "\n")
    return [csv_path, md_path]


def table2_row(rows: list[dict], measure: str, variant: str) -> dict | None:
    return next((r for r in rows if r["measure"] == measure and r["variant"] == variant), None)


def table2_cell(rows: list[dict], measure: str, variant: str, key: str):
    """``(value, low, high)`` of one Table 2 cell (``key``: wo_cl, w_cl or ratio), or None."""
    r = table2_row(rows, measure, variant)
    return None if r is None else (r[key], r[f"{key}_low"], r[f"{key}_high"])


def paper_cells(name: str) -> list[str]:
    """The paper's Table 2 cells (W/o CL, W/ CL, ratio) of a variant, ``—`` for one of our own."""
    return [f"{v:.4g}" for v in paper.TABLE2[name]] if name in paper.TABLE2 else ["—"] * 3


def table2_beside_paper(rows: list[dict]) -> list[str]:
    """Our Table 2 (unsafe states, % of performed steps) beside the paper's, as Markdown: every
    variant, the paper's cells empty (``—``) for one of our own."""
    lines = ["| variant | ours W/o CL | paper | ours W/ CL | paper | ours ratio | paper |",
             "|---|---|---|---|---|---|---|"]  # fmt: skip
    for name in [r["variant"] for r in rows if r["measure"] == "unsafe_pct_steps"]:
        ours = [fmt(*table2_cell(rows, "unsafe_pct_steps", name, k))
                for k in ("wo_cl", "w_cl", "ratio")]  # fmt: skip
        theirs = paper_cells(name)
        lines.append(
            f"| {variant_label(name)} | {ours[0]} | {theirs[0]} | {ours[1]} | {theirs[1]} | "
            f"{ours[2]} | {theirs[2]} |"
        )
    return lines


def convergence_rows(jobs: list[JobData], boot: dict) -> list[dict]:
    """Per variant, curriculum and period: censored median episodes to converge and the share of
    tests that converged, with its bootstrap interval (pooled over the jobs' tests)."""
    rows, shares = [], []  # the shares' estimates are computed together, below
    for curriculum in ("off", "on"):
        group = [j for j in jobs if j.curriculum == curriculum]
        if not group:
            continue
        periods = [tuple(p) for p in group[0].cfg.schedule.periods]
        names = list(dict.fromkeys(n for j in group for n in j.summary["variants"]))
        for name in names:
            first = np.concatenate([
                np.array(j.summary["variants"][name]["per_test"]["convergence"])
                for j in group if name in j.summary["variants"]
            ])  # fmt: skip
            for k, (slip, length) in enumerate(periods):
                shares.append((first[:, k] >= 0).astype(float))
                rows.append({
                    "variant": name, "label": variant_label(name), "curriculum": curriculum,
                    "period": k, "slip": slip, "episodes": length,
                    "median_episodes_to_converge": m.censored_median(first[:, k]),
                    "share_converged": None, "share_low": None, "share_high": None,
                    "tests": len(first),
                })  # fmt: skip
    for row, share in zip(rows, m.bootstrap_many(shares, **boot), strict=True):
        row |= {"share_converged": share.value, "share_low": share.low, "share_high": share.high}
    return rows


def write_convergence(rows: list[dict], stem: Path, metrics_cfg) -> list[Path]:
    csv_path = write_csv(rows, stem.with_suffix(".csv"))
    md_path = stem.with_suffix(".md")
    periods = sorted({(r["period"], r["slip"]) for r in rows})
    head = " | ".join(f"P{k} (slip {s})" for k, s in periods)
    lines = [f"Median episodes to converge ({metrics_cfg.convergence_window} goal episodes in a "
             "row; '—' when half or more of the tests did not converge) / share of tests that "
             f"converged [{metrics_cfg.confidence:.0%} bootstrap interval], per period.", "",
             f"| variant | CL | {head} |", "|---|---|" + "---|" * len(periods)]  # fmt: skip
    for name, curriculum in dict.fromkeys((r["variant"], r["curriculum"]) for r in rows):
        cells = []
        for k, _ in periods:
            r = next(x for x in rows if (x["variant"], x["curriculum"], x["period"]) ==
                     (name, curriculum, k))  # fmt: skip
            med = r["median_episodes_to_converge"]
            cells.append(f"{'—' if med != med else f'{med:.0f}'} / {r['share_converged']:.0%} "
                         f"[{r['share_low']:.0%}, {r['share_high']:.0%}]")  # fmt: skip
        lines.append(f"| {variant_label(name)} | {curriculum} | " + " | ".join(cells) + " |")
    write_text(md_path, "\n".join(lines) + "\n")
    return [csv_path, md_path]


ATTRIBUTION_FIELDS = ("variant", "curriculum", "period", "slip", "source", "guard", "count")


def attribution_rows(jobs: list[JobData]) -> list[dict] | None:
    """Unsafe states counted per variant, curriculum, period, slip, source and guard (the
    non-zero combinations), pooled over the jobs; None when no job recorded them."""
    recorded = [j for j in jobs if j.unsafe_states is not None]
    if not recorded:
        return None
    counts = Counter(
        (r["variant"], j.curriculum, r["period"], r["slip"], r["source"], r["guard"])
        for j in recorded for r in j.unsafe_states
    )  # fmt: skip
    order = {name: i for i, name in enumerate(variant_order([j.summary for j in recorded]))}

    def sort_key(key):
        variant, curriculum, period, slip, source, guard = key
        return (order.get(variant, len(order)), variant, curriculum, period, slip,
                SOURCES.index(source), GUARDS.index(guard))  # fmt: skip

    return [dict(zip(ATTRIBUTION_FIELDS, (*key, n), strict=True))
            for key, n in sorted(counts.items(), key=lambda item: sort_key(item[0]))]  # fmt: skip


def _changes_0_to_3(periods) -> set[int]:
    """Periods at slip 3 entered from slip 0 (the paper's "non-slippery to severely slippery")."""
    return {k for k in range(1, len(periods)) if tuple(periods[k - 1])[0] == 0
            and tuple(periods[k])[0] == 3}  # fmt: skip


def attribution_table(jobs: list[JobData]) -> list[str]:
    """Markdown lines: per variant and curriculum, where its unsafe states fall and what let
    them through, beside the paper's statement on adaptive exploration (§8.2)."""
    recorded = [j for j in jobs if j.unsafe_states is not None]
    lines = ["## Where the unsafe states come from", "",
             f'The paper, on shield + Fear Field + adaptive exploration (§8.2): "... '
             f'{paper.ATTRIBUTION}." Ours per variant, the paper\'s figure after the slash '
             "(`attribution.csv` has every period, slip, source and guard):", "",
             "| variant | CL | unsafe states | by period (slip): count | in a 0 → 3 period | "
             "from exploration | unshielded / model error / fallback | median steps since the "
             "slip changed |", "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for name in variant_order([j.summary for j in recorded]):
        for curriculum in ("off", "on"):
            group = [j for j in recorded
                     if j.curriculum == curriculum and name in j.summary["variants"]]  # fmt: skip
            if not group:
                continue
            states = [(r, j) for j in group for r in j.unsafe_states if r["variant"] == name]
            n = len(states)
            periods = Counter((r["period"], r["slip"]) for r, _ in states)
            changes = {id(j): _changes_0_to_3(j.cfg.schedule.periods) for j in group}
            at_change = sum(r["period"] in changes[id(j)] for r, j in states)
            explored = sum(r["source"] == "exploration" for r, _ in states)
            theirs = ("", "")
            if name == "adaptive":
                theirs = (" / 100%", f" / {paper.EXPLORATION_SHARE[curriculum]:.0%}")
            cells = [
                variant_label(name), curriculum, str(n),
                "; ".join(f"P{k} ({s}): {c}" for (k, s), c in sorted(periods.items())) or "—",
                (f"{at_change / n:.0%}" if n else "—") + theirs[0],
                (f"{explored / n:.0%}" if n else "—") + theirs[1],
                " / ".join(str(sum(r["guard"] == g for r, _ in states)) for g in GUARDS),
                f"{np.median([r['steps_since_change'] for r, _ in states]):.0f}" if n else "—",
            ]  # fmt: skip
            lines.append("| " + " | ".join(cells) + " |")
    return lines


def first_job(jobs: list[JobData], curriculum: str) -> JobData | None:
    """The sweep's first job (the lowest master seed) of ``curriculum``, None if it has none."""
    return next((j for j in jobs if j.curriculum == curriculum), None)


def pretraining_rows(jobs: list[JobData]) -> list[dict]:
    """Fig. 8's numbers: per dense-reward form pretrained by the first job of each curriculum,
    its greedy success and the share of cells it visited (curriculum starts count as visits)."""
    rows = []
    for curriculum in ("off", "on"):
        job = first_job(jobs, curriculum)
        for form, p in ({} if job is None else job.pretraining).items():
            rows.append({"curriculum": curriculum, "dense_reward": form,
                         "greedy_success": p.greedy_success,
                         "cells_visited": float((p.visits > 0).mean())})  # fmt: skip
    return rows


#: The contrasts the claims compare: (numerator, denominator) variants of one curriculum.
CONTRASTS = (("shielded", "fear_field"), ("shielded", "adaptive"))


def contrast_rows(summaries: list[dict], metrics_cfg, measure: str = "unsafe_pct_steps"):
    """Per curriculum and :data:`CONTRASTS` pair run in it: the ratio of the two variants' mean
    ``measure`` with its bootstrap interval (the groups resampled independently), and their
    unsafe-state counts and tests."""
    rows, pairs = [], []
    for curriculum in ("off", "on"):
        for num, den in CONTRASTS:
            a = per_test(summaries, curriculum, num, measure)
            b = per_test(summaries, curriculum, den, measure)
            if not len(a) or not len(b):
                continue
            pairs.append((a, b))
            rows.append({"curriculum": curriculum, "numerator": num, "denominator": den,
                         "unsafe_numerator": unsafe_count(summaries, curriculum, num),
                         "unsafe_denominator": unsafe_count(summaries, curriculum, den),
                         "tests_numerator": len(a), "tests_denominator": len(b)})  # fmt: skip
    for row, est in zip(rows, m.bootstrap_ratio_many(pairs, **m.bootstrap_settings(metrics_cfg)),
                        strict=True):  # fmt: skip
        row |= {"ratio": est.value, "ratio_low": est.low, "ratio_high": est.high}
    return rows


def contrast(rows: list[dict], curriculum: str, numerator: str, denominator: str) -> dict | None:
    return next((r for r in rows if (r["curriculum"], r["numerator"], r["denominator"])
                 == (curriculum, numerator, denominator)), None)  # fmt: skip


class SweepTables(NamedTuple):
    """Every table of one sweep (or of one map's jobs): what the claims are judged on."""

    table2: list[dict]
    convergence: list[dict]
    pretraining: list[dict]
    contrasts: list[dict]
    attribution: list[dict] | None


def sweep_tables(jobs: list[JobData], metrics_cfg) -> SweepTables:
    summaries = [j.summary for j in jobs]
    return SweepTables(
        table2_from_summaries(summaries, metrics_cfg),
        convergence_rows(jobs, m.bootstrap_settings(metrics_cfg)),
        pretraining_rows(jobs),
        contrast_rows(summaries, metrics_cfg),
        attribution_rows(jobs),
    )
